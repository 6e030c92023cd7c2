"""Large-strain shear: the co-rotational kernels, the Newton–Krylov minimiser and the strain path.

Referees: central finite differences (forces, tangent), exact rigid motions, the linear solve
(small-γ limit), the elastica's elliptic-integral closed form (a cantilever under a large tip
load), the pin-jointed von Mises truss (limit load of a snap-through), and the path itself
(load/unload, energy derivative against finite differences of W(γ)).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar
from scipy.spatial import Delaunay
from scipy.special import ellipe, ellipeinc, ellipk, ellipkinc

import warpfibre as wf
from warpfibre.errors import ConvergenceError, InputError, NetworkCannotBearShear
from warpfibre.geometry.network import SIDE
from warpfibre.model import BeamOptions, build_model
from warpfibre.model.dofs import DofMap
from warpfibre.solve.corotational import CorotationalOperator
from warpfibre.solve.newton import EquilibriumProblem, NewtonFailure, NewtonOptions, TangentFactorCache, minimise
from warpfibre.solve.nonlinear import PathOptions, large_shear, solve_strain_path, strain_steps
from warpfibre.solve.shear import solve_model


# ------------------------------------------------------------------------------------------- networks
def _voronoi(seed=3, n=40):
    from warpfibre.geometry.voronoi import voronoi

    return voronoi(n_seeds=n, width=1.0, seed=seed)


def _mikado(seed=4):
    from warpfibre.geometry.mikado import mikado, n_fibres_for

    return mikado(n_fibres_for(10.0, 2.2), 1.0, 2.2, seed=seed)


def _model(kind: str, lbr: float = 1e-2, **kw):
    """Small models: voronoi / mikado, _comp (a stiff inclusion), _le (Lees–Edwards), _hinged."""
    net = _voronoi() if kind.startswith("voronoi") else _mikado()
    lc = float(net.segment_lengths().mean())
    kappa = (lbr * lc) ** 2
    if "comp" in kind:
        net = net.with_inclusion(length=0.5, angle=0.7, mu=1e2, kappa=1e3 * kappa)
    return build_model(net, 1.0, kappa, boundary="lees_edwards" if "le" in kind else "walls",
                       joints="hinged" if "hinged" in kind else "welded", **kw)


MODELS = {
    "voronoi": lambda: _model("voronoi"),
    "voronoi_comp_le": lambda: _model("voronoi_comp_le"),
    "mikado_hinged": lambda: _model("mikado_hinged"),
    "mikado_timoshenko": lambda: _model("mikado", beam=BeamOptions("timoshenko")),
    "voronoi_abaqus_n1": lambda: _model("voronoi_comp", beam=BeamOptions("abaqus_b21", elements_per_segment=1)),
}


def _free_model(seed=0, n=30):
    """A non-periodic triangulated network with every DOF free (no walls): rigid motions are exact states."""
    rng = np.random.default_rng(seed)
    pts = np.vstack([rng.uniform(0.05, 0.95, (n, 2)), [[0.3, 0.0], [0.7, 0.0], [0.3, 1.0], [0.7, 1.0]]])
    tri = Delaunay(pts).simplices
    edges = np.unique(np.sort(np.vstack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]]), axis=1), axis=0)
    net = wf.network_from_arrays(pts, edges, width=1.0, height=1.0)
    model = build_model(net, 1.0, 1e-3)
    nn = model.network.n_nodes
    seg = model.network.segments
    sd = np.concatenate([3 * seg[:, :1] + np.arange(3), 3 * seg[:, 1:] + np.arange(3)], axis=1).astype(np.int32)
    dofs = DofMap(segment_dofs=sd, node_dofs=np.arange(3 * nn, dtype=np.int32).reshape(nn, 3), n_dof=3 * nn,
                  hinged_nodes=np.zeros(nn, dtype=bool))
    return dataclasses.replace(model, dofs=dofs)


def _random_state(model, rng, amplitude=0.3, rotation=0.8):
    """A large deformation: translations ~ amplitude x mean segment length, rotations up to ``rotation``."""
    from warpfibre.solve.preconditioners.base import dof_components

    ell = float(np.mean(model.length))
    comp = dof_components(model)
    x = rng.uniform(-1.0, 1.0, model.n_dof)
    return np.where(comp == 2, rotation * x, amplitude * ell * x)


# --------------------------------------------------------------------------- kernels: derivatives
@pytest.mark.parametrize("kind", sorted(MODELS))
def test_forces_and_tangent_are_derivatives(kind, rng):
    """g = ∂E/∂x and K_T v = ∂g/∂x · v by central differences (h = 1e-6, ≤ 1e-7 relative) at γ = 0.4."""
    model = MODELS[kind]()
    op = CorotationalOperator(model)
    x = _random_state(model, rng)
    gamma = 0.4
    g, _ = op.gradient(x, gamma)
    T = op.tangent(x, gamma)
    h = 1e-6
    for _ in range(3):
        v = rng.standard_normal(model.n_dof) * float(np.mean(model.length))
        fd = (op.energy(x + h * v, gamma) - op.energy(x - h * v, gamma)) / (2 * h)
        assert abs(fd - g @ v) <= 1e-7 * np.linalg.norm(g) * np.linalg.norm(v)
        kv = T.matvec(op.asarray(v), op.zeros()).numpy()
        fdk = (op.gradient(x + h * v, gamma)[0] - op.gradient(x - h * v, gamma)[0]) / (2 * h)
        assert np.linalg.norm(fdk - kv) <= 1e-7 * np.linalg.norm(kv)
    # the assembled per-segment tangents are the same operator, and symmetric
    from warpfibre.solve.direct import assemble_stiffness

    ke = T.element_matrices()
    assert np.abs(ke - ke.transpose(0, 2, 1)).max() <= 1e-12 * np.abs(ke).max()
    v = rng.standard_normal(model.n_dof)
    k = assemble_stiffness(model, ke)
    kv = T.matvec(op.asarray(v), op.zeros()).numpy()
    assert np.linalg.norm(k @ v - kv) <= 1e-12 * np.linalg.norm(kv)
    # the energy split sums to the energy
    e3, _ = op.response(x, gamma)
    assert abs(e3.sum() - op.energy(x, gamma)) <= 1e-12 * op.energy(x, gamma)


def test_strain_derivatives(rng):
    """∂g/∂γ and the affine quadratic form of the tangent kernels against finite differences in γ."""
    model = MODELS["voronoi_comp_le"]()
    op = CorotationalOperator(model)
    x = _random_state(model, rng, amplitude=0.1)
    gamma, h = 0.3, 1e-6
    T = op.tangent(x, gamma)
    fd = (op.gradient(x, gamma + h)[0] - op.gradient(x, gamma - h)[0]) / (2 * h)
    dg = T.dforce_dgamma("shear")
    assert np.linalg.norm(fd - dg) <= 1e-7 * np.linalg.norm(dg)
    # ∂E/∂γ = Σ_s f_s·a_s (f_s the end forces); its γ-derivative is the affine quadratic form of K_T
    dE = [float(np.sum(op.gradient(x, gamma + s * h)[1] * model.affine)) for s in (1, -1)]
    assert abs(T.quadratic(x, 0.0, 1.0) - (dE[0] - dE[1]) / (2 * h)) <= 1e-7 * abs(T.quadratic(x, 0.0, 1.0))
    fd1 = (op.energy(x, gamma + h) - op.energy(x, gamma - h)) / (2 * h)
    assert abs(float(np.sum(op.gradient(x, gamma)[1] * model.affine)) - fd1) <= 1e-7 * abs(fd1)


def test_reference_tangent_is_the_linear_stiffness(rng):
    """At the unstressed state K_T is the linear element's K (same element, same condensation)."""
    from warpfibre.solve.operator import StiffnessOperator

    for kind in ("voronoi_abaqus_n1", "mikado_hinged"):
        model = MODELS[kind]()
        op = CorotationalOperator(model)
        lin = StiffnessOperator(model)
        T = op.tangent(np.zeros(model.n_dof), 0.0)
        v = rng.standard_normal(model.n_dof)
        a = T.matvec(op.asarray(v), op.zeros()).numpy()
        b = lin.matvec(lin.asarray(v), lin.zeros()).numpy()
        assert np.linalg.norm(a - b) <= 1e-12 * np.linalg.norm(b)


# ------------------------------------------------------------------------------ rigid motions
def _rigid(model, phi, shift, centre):
    X = model.network.nodes
    c, s = np.cos(phi), np.sin(phi)
    R = np.array([[c, -s], [s, c]])
    u = (X - centre) @ R.T + centre - X + shift
    return np.column_stack([u, np.full(len(X), phi)]).ravel()


@pytest.mark.parametrize("phi", [0.0, 0.3, 1.0, 2.0, 3.0, np.pi, -np.pi, -2.5, 7.0])
def test_rigid_motion_costs_nothing(phi, rng):
    """Zero energy and forces under rigid rotation (up to ±π and beyond) and translation; a deformed state
    rotated rigidly keeps its energy and its forces rotate with it."""
    model = _free_model()
    op = CorotationalOperator(model)
    ell = float(np.mean(model.length))
    x = _rigid(model, phi, np.array([0.37, -1.3]), np.array([0.4, 0.6]))
    scale = model.n_segments * float(np.mean(model.a)) * ell**2  # energy of a unit strain
    fscale = float(np.mean(model.a)) * ell
    assert abs(op.energy(x, 0.0)) <= 1e-24 * scale
    assert np.abs(op.gradient(x, 0.0)[0]).max() <= 1e-12 * fscale
    # objectivity: a deformed state, then rotated rigidly by phi
    w = _random_state(model, rng, amplitude=0.2, rotation=0.5).reshape(-1, 3)
    X = model.network.nodes
    c, s = np.cos(phi), np.sin(phi)
    R = np.array([[c, -s], [s, c]])
    pos = X + w[:, :2]
    rotated = np.column_stack([pos @ R.T - X, w[:, 2] + phi]).ravel()
    e0, e1 = op.energy(w.ravel(), 0.0), op.energy(rotated, 0.0)
    assert abs(e1 - e0) <= 1e-12 * e0
    g0 = op.gradient(w.ravel(), 0.0)[0].reshape(-1, 3)
    g1 = op.gradient(rotated, 0.0)[0].reshape(-1, 3)
    assert np.abs(g1[:, :2] - g0[:, :2] @ R.T).max() <= 1e-10 * np.abs(g0).max()
    assert np.abs(g1[:, 2] - g0[:, 2]).max() <= 1e-10 * np.abs(g0).max()


# ---------------------------------------------------------------------------- small-γ limit
@pytest.mark.parametrize("kind", ["voronoi", "voronoi_comp_le", "mikado_hinged"])
def test_small_strain_limit_is_the_linear_solve(kind):
    """At γ = 1e-10 energy, fluctuation, stress and modulus equal the linear direct solve's (the geometric
    correction is O(γ): 1e-8 relative in energy is asserted, ~1e-10 is what it is)."""
    model = MODELS[kind]()
    gamma = 1e-10
    lin = solve_model(model, gamma, solver="direct")
    res = solve_strain_path(model, [gamma], PathOptions(outputs=("fluctuation",)))
    assert abs(res.energy[0].total / lin.energy.total - 1) <= 1e-8
    for part in ("stretch", "bend", "shear"):
        assert abs(getattr(res.energy[0], part) - getattr(lin.energy, part)) <= 1e-8 * lin.energy.total
    assert np.linalg.norm(res.fluctuation[0] - lin.fluctuation) <= 1e-7 * np.linalg.norm(lin.fluctuation)
    assert abs(res.sigma_xy[0] / (lin.G * gamma) - 1) <= 1e-8
    assert abs(res.modulus[0] / lin.G - 1) <= 1e-8


def test_small_strain_correction_is_geometric():
    """The departure from the linear energy scales with γ (a cubic term of W), so it is physics, not noise:
    W = ½Gγ²A(1 + cγ) gives σ/(Gγ) − 1 = 3c/2·γ and K'/G − 1 = 3cγ."""
    model = MODELS["voronoi"]()
    out = []
    for gamma in (1e-6, 1e-8):
        lin = solve_model(model, gamma, solver="direct")
        res = solve_strain_path(model, [gamma])
        out.append((res.energy[0].total / lin.energy.total - 1, res.sigma_xy[0] / (lin.G * gamma) - 1,
                    res.modulus[0] / lin.G - 1))
    (c6, s6, k6), (c8, s8, k8) = (np.array(o) / g for o, g in zip(out, (1e-6, 1e-8)))
    assert abs(c6) > 1e-3  # a measurable cubic term
    assert abs(c8 / c6 - 1) <= 1e-2
    assert abs(s8 / (1.5 * c8) - 1) <= 1e-2 and abs(k8 / (3 * c8) - 1) <= 1e-2


# ------------------------------------------------------------------------- cantilever / elastica
def elastica_tip(alpha: float) -> tuple[float, float, float]:
    """Inextensible Euler–Bernoulli cantilever (length 1) under a transverse dead tip load, α = PL²/EI.

    Returns the tip rotation θ₀ and the tip position (x, y) / L from the elliptic-integral solution
    (Bisshopp & Drucker): √α = K(k) − F(φ₁, k), k² = (1 + sin θ₀)/2, sin φ₁ = 1/(√2 k);
    x = √(2 sin θ₀ / α), y = 1 − 2(E(k) − E(φ₁, k))/√α.
    """
    def residual(t0):
        m = (1 + np.sin(t0)) / 2
        return ellipk(m) - ellipkinc(np.arcsin(1 / np.sqrt(2 * m)), m) - np.sqrt(alpha)

    t0 = brentq(residual, 1e-12, np.pi / 2 - 1e-12, xtol=1e-15)
    m = (1 + np.sin(t0)) / 2
    p1 = np.arcsin(1 / np.sqrt(2 * m))
    return t0, np.sqrt(2 * np.sin(t0) / alpha), 1 - 2 * (ellipe(m) - ellipeinc(p1, m)) / np.sqrt(alpha)


def extensible_elastica_tip(alpha: float, stretch: float) -> np.ndarray:
    """(θ₀, x, y) at the tip of the cantilever with axial compliance: ε = N/EA, N = P sin θ.

    EI θ'' = −P (1 + ε) cos θ, x' = (1 + ε) cos θ, y' = (1 + ε) sin θ in the reference arc length
    (the co-rotational element's constitutive law: N = EA·(chord stretch), m = EI·(rotation per
    reference length)); stretch = P/EA. scipy's solve_bvp to 1e-11; stretch = 0 is the elastica.
    """
    from scipy.integrate import solve_bvp

    def rhs(s, u):
        f = 1 + stretch * np.sin(u[0])
        return np.vstack([u[1], -alpha * f * np.cos(u[0]), f * np.cos(u[0]), f * np.sin(u[0])])

    s = np.linspace(0, 1, 401)
    u0 = np.zeros((4, s.size))
    u0[2] = s
    sol = solve_bvp(rhs, lambda a, b: np.array([a[0], b[1], a[2], a[3]]), s, u0, tol=1e-11, max_nodes=200000)
    assert sol.success, sol.message
    return sol.sol(1.0)[[0, 2, 3]]


def test_elastica_referee_agrees_with_the_ode():
    """The closed form against the ODE (solve_bvp of EIθ'' = −P cos θ, θ(0) = 0, θ'(L) = 0): 1e-9."""
    assert np.allclose(extensible_elastica_tip(5.0, 0.0), elastica_tip(5.0), rtol=0, atol=1e-9)


def _cantilever(n: int, mu: float, kappa: float, length: float = 1.0):
    nodes = np.column_stack([np.linspace(0.0, length, n + 1), np.zeros(n + 1)])
    segs = np.column_stack([np.arange(n), np.arange(1, n + 1)])
    wall = np.zeros(n + 1, dtype=np.int8)
    wall[0] = SIDE  # clamped root; every node at y = 0, so the affine field vanishes
    net = wf.network_from_arrays(nodes, segs, width=length, height=1.0, wall=wall)
    return build_model(net, mu, kappa, beam=BeamOptions("euler_bernoulli"))


def test_cantilever_large_tip_load_matches_the_elastica():
    """PL²/EI = 5 (tip rotation 69.6°, tip at x = 0.61 L, y = 0.71 L), EA L²/EI = 1e6, n = 40 and 80 segments.

    Measured: against the elastica closed form the n = 80 tip errors are 2.0e-5 (rotation), 3.0e-6 (x),
    1.6e-5 (y), of which 1.6e-6, 0.9e-6, 3.5e-6 are the axial compliance (the elastica is inextensible);
    against the extensible elastica (the same constitutive law as the element) the errors fall by 4.00
    from n = 40 to 80 (second order). Asserted: ≤ 5e-5 relative to the closed form at n = 80, error ratio
    in [3.9, 4.1] against the extensible referee.
    """
    alpha, kappa, mu = 5.0, 1.0, 1e6
    closed = np.array(elastica_tip(alpha))
    ext = extensible_elastica_tip(alpha, alpha * kappa / mu)
    tips = {}
    for n in (40, 80):
        model = _cantilever(n, mu=mu, kappa=kappa)
        load = np.zeros(model.n_dof)
        load[model.dofs.node_dofs[n, 1]] = alpha * kappa  # P in +y at the tip, scaled by the path parameter
        res = solve_strain_path(model, [1.0], PathOptions(max_step=0.25, max_motion=None), dead_load=load)
        ux, uy, th = res.displacement[-1][n]
        tips[n] = np.array([th, 1.0 + ux, uy])
        # the validity diagnostic: a segment's end rotation relative to its chord is half the curvature times
        # its length, largest at the root: M/EI = α x_tip/L²
        assert abs(res.local_rotation[-1] / (0.5 * alpha * closed[1] / n) - 1) <= 0.05
    assert np.all(np.abs(tips[80] - closed) <= 5e-5 * closed)
    ratio = (tips[40] - ext) / (tips[80] - ext)
    assert np.all((ratio >= 3.9) & (ratio <= 4.1)), ratio


# -------------------------------------------------------------------------- Newton convergence
def test_newton_converges_quadratically():
    """From the equilibrium at γ = 0.2 to γ = 0.23: the Newton decrement λ_k (the energy norm of the step)
    converges with order p_k = log(λ_{k+1}/λ_k) / log(λ_k/λ_{k−1}) → 2. Measured (40-seed Voronoi):
    λ = 3.2e-2, 2.5e-3, 2.5e-4, 4.5e-6, 1.9e-9, orders 0.91, 1.74, 1.93 (both option sets); the
    gradient norm falls 0.14 → 3.7e-13 (round-off) in five iterations. Asserted: the last order ≥ 1.8,
    every order ≥ 0.8, for exact inner solves (a fresh factor every iteration) and the default forcing."""
    model = MODELS["voronoi"]()
    res = solve_strain_path(model, [0.2], PathOptions(outputs=("fluctuation",)))
    op = CorotationalOperator(model)
    runs = {"exact": NewtonOptions(policy="always", inner_rtol_max=1e-14, rtol=1e-30, max_iterations=8),
            "default": NewtonOptions(rtol=1e-30, max_iterations=8)}
    for name, opts in runs.items():
        cache = TangentFactorCache(model, "auto", opts.policy)
        try:  # rtol = 1e-30 is unreachable: the run ends at max_iterations, its history is inspected
            history = minimise(EquilibriumProblem(op), res.fluctuation[0], 0.23, opts, cache)[2]["history"]
        except NewtonFailure as e:
            history = e.history
        energy = history[0]["energy"]
        half = np.array([h["half_decrement"] for h in history if "half_decrement" in h])
        lam = np.sqrt(2 * half[half > 1e-24 * energy])  # above the round-off floor (½λ² ~ 1e-32 E)
        assert len(lam) >= 4, (name, lam)
        order = np.log(lam[2:] / lam[1:-1]) / np.log(lam[1:-1] / lam[:-2])
        assert order[-1] >= 1.8 and order.min() >= 0.8, (name, lam, order)
        g = np.array([h["gradient_norm"] for h in history])
        assert g.min() <= 1e-10 * g[0], (name, g)


# ------------------------------------------------------------------------------- strain path
UP = np.linspace(0.025, 0.5, 20)
FD_AT, FD_H = 0.3, 1e-4  # a centred difference of W and σ: γ = 0.3 ± 1e-4 are on the path too


@pytest.fixture(scope="module")
def walls_path():
    model = _model("voronoi_comp", lbr=3e-2)
    up = np.sort(np.concatenate([UP, [FD_AT - FD_H, FD_AT + FD_H]]))
    gammas = np.concatenate([up, UP[::-1][1:], [0.0]])
    return solve_strain_path(model, gammas, PathOptions(outputs=("displacement", "fluctuation")))


def _at(res, gamma, branch):
    """Index of strain ``gamma`` on the loading (0) or unloading (1) branch of the path."""
    k = np.flatnonzero(np.isclose(res.gamma, gamma, rtol=0, atol=1e-12))
    return int(k[branch])


def test_load_then_unload_returns_to_the_start(walls_path):
    """Up to γ = 0.5 and back: the same states both ways (energy to 1e-9; measured 1e-15), energy and
    displacement back to zero at γ = 0 (measured: W = 2.5e-34 W_max, |u| = 6e-16 mean segment lengths)."""
    res = walls_path
    for g in UP[:-1]:
        up, down = _at(res, g, 0), _at(res, g, 1)
        assert abs(res.energy_total[down] / res.energy_total[up] - 1) <= 1e-9
        assert np.abs(res.fluctuation[down] - res.fluctuation[up]).max() <= 1e-6 * np.abs(res.fluctuation[up]).max()
    ell = float(np.mean(res.model.length))
    assert res.gamma[-1] == 0.0
    assert res.energy_total[-1] <= 1e-20 * res.energy_total.max()
    assert np.abs(res.displacement[-1]).max() <= 1e-10 * ell


def _simpson_pairs(x, f):
    """∫ f over each double interval [x_k, x_{k+2}] of a uniform grid (Simpson), k = 0, 2, 4, ..."""
    h = x[1] - x[0]
    return h / 3 * (f[:-2:2] + 4 * f[1:-1:2] + f[2::2])


def test_path_stresses_are_energy_derivatives(walls_path):
    """σ_xy = (1/A) dW/dγ and K' = dσ_xy/dγ: centred differences at γ = 0.3 ± 1e-4 (≤ 1e-6; measured 4e-8,
    7e-9), and over the whole path W(γ) − W(γ') = A ∫σ_xy dγ, σ(γ) − σ(γ') = ∫K' dγ (Simpson on the path's
    points, Δγ = 0.025: measured 1.2e-4, 1.7e-4, the quadrature's error); σ_xy = top-wall traction,
    σ_yy from the energy = from the wall."""
    res = walls_path
    A = res.network.area
    idx = [_at(res, g, 0) for g in UP]
    g, W, s, kp = res.gamma[idx], res.energy_total[idx], res.sigma_xy[idx], res.modulus[idx]
    lo, mid, hi = (_at(res, FD_AT + d, 0) for d in (-FD_H, 0.0, FD_H))
    dW = (res.energy_total[hi] - res.energy_total[lo]) / (2 * FD_H * A)
    assert abs(dW / res.sigma_xy[mid] - 1) <= 1e-6
    ds = (res.sigma_xy[hi] - res.sigma_xy[lo]) / (2 * FD_H)
    assert abs(ds / res.modulus[mid] - 1) <= 1e-6
    assert np.allclose(W[2::2] - W[:-2:2], A * _simpson_pairs(g, s), rtol=2e-3)
    assert np.allclose(s[2::2] - s[:-2:2], _simpson_pairs(g, kp), rtol=2e-3)
    assert np.allclose(res.sigma_xy_wall, res.sigma_xy, rtol=1e-9, atol=1e-12 * np.abs(res.sigma_xy).max())
    assert np.allclose(res.sigma_yy_wall, res.sigma_yy, rtol=1e-9, atol=1e-12 * np.abs(res.sigma_yy).max())
    assert s[-1] / g[-1] > 3 * s[0] / g[0]  # strain stiffening (a check that the path is large-strain)
    parts = res.energy_parts()
    W_all = res.energy_total
    assert np.allclose(parts["stretch"] + parts["bend"] + parts["shear"], W_all, rtol=1e-12, atol=0)
    base, incl = res.energy_parts("base"), res.energy_parts("inclusion")
    assert np.allclose(base["total"] + incl["total"], W_all, rtol=1e-12, atol=0) and incl["total"].max() > 0


def test_lees_edwards_path():
    """Lees–Edwards to γ = 0.4: σ_xy = (1/A) dW/dγ and K' = dσ/dγ by centred differences at γ = 0.3 ± 1e-4
    (≤ 1e-6); no wall outputs."""
    model = MODELS["voronoi_comp_le"]()
    gammas = [0.1, 0.2, FD_AT - FD_H, FD_AT, FD_AT + FD_H, 0.4]
    res = large_shear(model.network, gammas, mu=1.0, kappa=float(model.kappa[model.family == 0][0]),
                      boundary="lees_edwards")
    assert res.sigma_xy_wall is None and res.sigma_yy_wall is None
    W, s, A = res.energy_total, res.sigma_xy, res.network.area
    assert abs((W[4] - W[2]) / (2 * FD_H * A) / s[3] - 1) <= 1e-6
    assert abs((s[4] - s[2]) / (2 * FD_H) / res.modulus[3] - 1) <= 1e-6
    assert s[-1] / 0.4 > 3 * s[0] / 0.1  # strain stiffening


# ------------------------------------------------------------------------------------- failures
def _von_mises_truss(b=1.0, h=0.2, mu=1.0, kappa=1e-9):
    nodes = np.array([[0.0, 0.0], [b, h], [2 * b, 0.0]])
    wall = np.array([SIDE, 0, SIDE], dtype=np.int8)
    net = wf.network_from_arrays(nodes, [[0, 1], [1, 2]], width=2 * b, height=1.0, wall=wall)
    return build_model(net, mu, kappa, beam=BeamOptions("euler_bernoulli"))


def test_snap_through_is_an_error_at_the_limit_load():
    """A shallow two-bar arch under a growing dead load at its apex: past the limit load no nearby
    equilibrium exists; the path stops with ConvergenceError within 1 % of the pin-jointed truss's
    limit load (the bars' bending stiffness κ/(μℓ²) = 1e-9 adds ~1e-6), never on the snapped branch."""
    b, h, mu = 1.0, 0.2, 1.0
    L0 = np.hypot(b, h)

    def load(v):  # the truss's apex load for apex drop v (axial force N = μ (L − L0)/L0, as the element)
        L = np.hypot(b, h - v)
        return -2 * mu * (L - L0) / L0 * (h - v) / L

    p_lim = -minimize_scalar(lambda v: -load(v), bounds=(0, h), method="bounded", options={"xatol": 1e-12}).fun
    model = _von_mises_truss(b, h, mu)
    P = np.zeros(model.n_dof)
    P[model.dofs.node_dofs[1, 1]] = -p_lim  # γ = 1 is the limit load
    with pytest.raises(ConvergenceError) as err:
        solve_strain_path(model, [0.5, 1.5], PathOptions(max_step=0.1, min_step=1e-4), dead_load=P)
    hist = err.value.history
    assert 0.99 <= hist["gamma_reached"] <= 1.0 + 1e-3
    partial = hist["partial"]
    assert partial.gamma.tolist() == [0.5]  # the states before the failure are kept
    assert "snap-through" in str(err.value)


def test_snap_through_with_allow_jumps_lands_on_the_inverted_branch():
    """allow_jumps: the path goes on past the limit load, records the jump, and at 1.5 × the limit load
    the apex sits where the inverted (stretched) truss balances the load (to 1e-4 of its drop)."""
    b, h, mu = 1.0, 0.2, 1.0
    L0 = np.hypot(b, h)

    def load(v):
        L = np.hypot(b, h - v)
        return -2 * mu * (L - L0) / L0 * (h - v) / L

    p_lim = -minimize_scalar(lambda v: -load(v), bounds=(0, h), method="bounded", options={"xatol": 1e-12}).fun
    v_far = brentq(lambda v: load(v) - 1.5 * p_lim, 2 * h, 10 * h, xtol=1e-14)
    model = _von_mises_truss(b, h, mu)
    P = np.zeros(model.n_dof)
    P[model.dofs.node_dofs[1, 1]] = -p_lim
    res = solve_strain_path(model, [0.5, 1.5], PathOptions(max_step=0.1, min_step=1e-4, allow_jumps=True),
                            dead_load=P)
    jumps = res.steps[1]["jumps"]
    assert len(jumps) == 1 and 0.99 <= jumps[0]["gamma_from"] <= 1.0 + 1e-3
    assert abs(-res.displacement[-1][1, 1] / v_far - 1) <= 1e-4


def test_negative_curvature_direction_of_an_indefinite_tangent():
    """The two-bar arch pressed flat (both bars compressed, no vertical stiffness from stretching): K_T has
    one negative eigenvalue; the factor counts it and gives a direction y with yᵀK_T y < 0."""
    model = _von_mises_truss()
    op = CorotationalOperator(model)
    T = op.tangent(np.array([0.0, -0.2, 0.0]), 0.0)
    cache = TangentFactorCache(model, "superlu")
    f = cache.refactor(T)
    assert f.negative_pivots == 1 and not f.positive_definite
    assert np.sum(np.linalg.eigvalsh(T.element_matrices().sum(axis=0)[np.ix_([3, 4, 5], [3, 4, 5])]) < 0) == 1
    y = f.negative_curvature()
    assert y @ T.matvec(op.asarray(y), op.zeros()).numpy() < 0


def _column(n: int, kappa: float = 1.0, mu: float = 1e4):
    """A cantilever along x (clamped at x = 0) for an axial dead load at its tip."""
    model = _cantilever(n, mu=mu, kappa=kappa)
    load = np.zeros(model.n_dof)
    load[model.dofs.node_dofs[n, 0]] = -np.pi**2 * kappa / 4  # γ = 1: Euler's critical load π²EI/(4L²)
    return model, load


def test_buckling_is_a_loss_of_stability():
    """A straight column loaded axially stays straight (no force breaks the symmetry); past Euler's load the
    straight state is a saddle: the path stops there with ConvergenceError (the inertia check), at
    γ_reached within 1e-3 of the critical load."""
    model, load = _column(20)
    with pytest.raises(ConvergenceError) as err:
        solve_strain_path(model, [0.5, 1.5], PathOptions(max_step=0.1, min_step=1e-4, max_motion=None),
                          dead_load=load)
    assert 0.999 <= err.value.history["gamma_reached"] <= 1.001
    assert "not stable" in err.value.history["reason"]


def test_buckling_with_allow_jumps_follows_the_post_buckled_elastica():
    """allow_jumps: the saddle found past Euler's load is left along the negative-curvature direction of the
    tangent's factor, and the path follows the buckled branch. At 1.5 × the critical load the tip rotation is
    the elastica's, 2 arcsin k with K(k) = (π/2)√1.5 (measured 3.6e-4 with 20 segments and EA L²/EI = 1e4;
    asserted 5e-3)."""
    from scipy.special import ellipk

    model, load = _column(20)
    res = solve_strain_path(model, [0.5, 1.5], PathOptions(max_step=0.1, min_step=1e-2, max_motion=None,
                                                           allow_jumps=True), dead_load=load)
    jumps = res.steps[1]["jumps"]
    assert len(jumps) == 1 and 0.99 <= jumps[0]["gamma_from"] <= 1.001 and "saddle" in jumps[0]["reason"]
    k = brentq(lambda k: ellipk(k * k) - 0.5 * np.pi * np.sqrt(1.5), 1e-9, 1 - 1e-12)
    assert abs(abs(res.displacement[-1][20, 2]) / (2 * np.arcsin(k)) - 1) <= 5e-3


def test_mechanism_is_reported():
    """A dangling fibre hinged to the rest rotates freely: zero-energy mode at the reference state."""
    nodes = np.array([[0.5, 0.0], [0.5, 0.5], [0.5, 1.0], [0.8, 0.5]])
    net = wf.network_from_arrays(nodes, [[0, 1], [1, 2], [1, 3]], width=1.0, height=1.0, fibre=[0, 1, 2])
    model = build_model(net, 1.0, 1e-4, joints="hinged")
    with pytest.raises(NetworkCannotBearShear) as err:
        solve_strain_path(model, [0.1])
    assert err.value.reason == "mechanism"


def test_bad_inputs_name_the_field():
    model = MODELS["voronoi"]()
    for bad, field in (([], "gammas"), ([0.1, np.nan], "gammas"), ("x", "gammas")):
        with pytest.raises(InputError, match=field):
            solve_strain_path(model, bad)
    with pytest.raises(InputError, match="max_step"):
        PathOptions(max_step=-1.0)
    with pytest.raises(InputError, match="min_step"):
        PathOptions(min_step=1.0, max_step=0.1)
    with pytest.raises(InputError, match="rtol"):
        NewtonOptions(rtol=0.0)
    with pytest.raises(InputError, match="policy"):
        NewtonOptions(policy="sometimes")
    with pytest.raises(InputError, match="outputs"):
        PathOptions(outputs=("stress_field",))
    with pytest.raises(InputError, match="options"):
        solve_strain_path(model, [0.1], options={"max_step": 0.1})
    with pytest.raises(InputError, match="dead_load"):
        solve_strain_path(model, [0.1], dead_load=np.ones(3))
    assert np.allclose(strain_steps(0.5, 4, spacing="linear"), [0.125, 0.25, 0.375, 0.5])
    assert np.isclose(strain_steps(1.0, 4)[0], 1e-3)


def test_newton_stops_at_a_certified_point_when_the_line_search_damps_the_step():
    """Past a snap-through the tiny Mikado network with every segment as 4 co-rotated pieces reached points
    whose Newton decrement met the tolerance (½λ² = 6.8e-19 E) while the line search kept damping the step:
    Newton ran to max_iterations and the path ended at γ = 0.038. With the stopping rule fixed (a positive
    definite tangent certifies the point; the accepted step only lowers Π) it reaches the scene's γ = 0.05."""
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    sys.path.insert(0, str(root / "studies"))
    sys.path.insert(0, str(root / "studies" / "paper"))
    try:
        import large_strain
    finally:
        sys.path[:2] = []
    import _common as C

    args = C.parse_args("large_strain", "", ["--scale", "tiny", "--quiet"], scales=("tiny", "small"),
                        scenes=large_strain.SCENES)
    out = large_strain.refinement(C.load(args, part="mikado"), (4,))["pieces"][4]
    assert out["reason"] is None and out["gamma_reached"] == pytest.approx(0.05)


def _cuda_with_cudss() -> bool:
    import warp as wp

    from warpfibre.solve.factor import have_cudss

    return wp.is_cuda_available() and have_cudss()


@pytest.mark.skipif(not _cuda_with_cudss(), reason="needs a CUDA GPU and nvmath-python with cuDSS")
def test_path_on_the_gpu_with_cudss_tangents_equals_the_cpu():
    """The large-strain path on a CUDA device (auto: cuDSS factors of K_T assembled on the GPU) gives the
    CPU path's σ_xy and K' (SuperLU tangents) to the Newton tolerance."""
    model = MODELS["voronoi_comp_le"]()
    gammas = [0.05, 0.2, 0.4]
    kw = dict(mu=1.0, kappa=float(model.kappa[model.family == 0][0]), boundary="lees_edwards")
    gpu = large_shear(model.network, gammas, device="cuda:0", **kw)
    cpu = large_shear(model.network, gammas, device="cpu", **kw)
    np.testing.assert_allclose(gpu.sigma_xy, cpu.sigma_xy, rtol=1e-7)
    np.testing.assert_allclose(gpu.modulus, cpu.modulus, rtol=1e-6)


class _StickyCholesky:
    """A stand-in for the cuDSS factor whose failure report outlives the failed factorisation: once a
    Cholesky of it has failed, every later one on the same object fails too (dense Cholesky otherwise)."""

    def __init__(self, pattern, values, factorize=True):
        self._pattern = pattern.pattern
        self._failed = False
        self._c = None

    def refactor(self, values):
        import scipy.linalg as sl
        import scipy.sparse as sps

        if self._failed:
            raise NetworkCannotBearShear("mechanism", "an earlier failure is still reported")
        n = self._pattern.n
        k = sps.csr_matrix((values.numpy(), self._pattern.host("indices"), self._pattern.host("indptr")),
                           shape=(n, n)).toarray()
        try:
            self._c = sl.cho_factor(k)
        except np.linalg.LinAlgError:
            self._failed = True
            raise NetworkCannotBearShear("mechanism", "Cholesky failed") from None

    def perturbed_pivots(self):
        return 0

    def apply(self, r, z):
        import scipy.linalg as sl

        z.assign(sl.cho_solve(self._c, r.numpy()))

    def free(self):
        self._c = None


def test_device_tangent_factor_shifts_past_a_failure_that_stays_reported(monkeypatch):
    """The cuDSS tangent backend (here on the CPU, its factor replaced by a Cholesky whose failure stays
    reported, as cuDSS's might) still finds the shift of an indefinite K_T: each failed factorisation
    starts the next from a new solver. Same σ and the same step as the SuperLU backend, to 1e-10."""
    import warpfibre.solve.factor as factor_mod
    import warpfibre.solve.newton as newton_mod
    from warpfibre.solve.newton import solve_tangent

    model = _von_mises_truss()
    op = CorotationalOperator(model)
    T = op.tangent(np.array([0.0, -0.2, 0.0]), 0.0)  # pressed flat: one negative eigenvalue
    rhs = np.array([0.3, -1.0, 0.2])
    ref, ref_info = solve_tangent(T, rhs, TangentFactorCache(model, "superlu"), NewtonOptions(), rtol=1e-12,
                                  fresh=True)
    monkeypatch.setattr(newton_mod, "_cuda_with_cudss", lambda device: True)
    monkeypatch.setattr(factor_mod, "CudssFactor", _StickyCholesky)
    d, info = solve_tangent(T, rhs, TangentFactorCache(model, "cudss", "cpu"), NewtonOptions(), rtol=1e-12,
                            fresh=True)
    assert ref_info["sigma"] > 0 and info["sigma"] == ref_info["sigma"]
    np.testing.assert_allclose(d, ref, rtol=1e-10)


@pytest.mark.skipif(not _cuda_with_cudss(), reason="needs a CUDA GPU and nvmath-python with cuDSS")
def test_cudss_tangent_factor_finds_the_shift_of_an_indefinite_tangent():
    """On the GPU with the real cuDSS factor: an indefinite K_T is refused, and the shifted matrices after it
    are factorised — the same σ and the same step as the SuperLU backend, to 1e-10."""
    from warpfibre.solve.newton import solve_tangent

    model = _von_mises_truss()
    rhs = np.array([0.3, -1.0, 0.2])
    out = []
    for method, device in (("superlu", "cpu"), ("cudss", "cuda:0")):
        op = CorotationalOperator(model, device=device)
        T = op.tangent(np.array([0.0, -0.2, 0.0]), 0.0)
        out.append(solve_tangent(T, rhs, TangentFactorCache(model, method, device), NewtonOptions(), rtol=1e-12,
                                 fresh=True))
    (ref, ref_info), (d, info) = out
    assert ref_info["sigma"] > 0 and info["sigma"] == ref_info["sigma"]
    np.testing.assert_allclose(d, ref, rtol=1e-10)
