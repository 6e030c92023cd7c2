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
from scipy.spatial import Delaunay

import warpfibre as wf
from warpfibre.model import BeamOptions, build_model
from warpfibre.model.dofs import DofMap
from warpfibre.solve.corotational import CorotationalOperator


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
