"""Network-level mechanics against closed forms and exact identities."""

from __future__ import annotations

import numpy as np
import pytest

import warpfibre as wf
from warpfibre.geometry.mikado import mikado
from warpfibre.geometry.voronoi import triangular_lattice_seeds, voronoi
from warpfibre.model import BeamOptions, build_model
from warpfibre.model.interior import explicit_interior_network
from warpfibre.solve.direct import assemble_stiffness
from warpfibre.solve.operator import StiffnessOperator

SQ3 = np.sqrt(3.0)


def honeycomb(n_cols: int, n_rows: int):
    seeds, w, h = triangular_lattice_seeds(n_cols, n_rows, 1.0)
    return voronoi(seeds=seeds, width=w, height=h)


def honeycomb_G(kappa, mu, ell, phi_eff):
    """docs/model.md §7.2: G* = 4√3 (κ/ℓ³) / (1 + Φ + 12κ/(μℓ²)), Φ the segment's effective Φ."""
    return 4 * SQ3 * kappa / ell**3 / (1 + phi_eff + 12 * kappa / (mu * ell**2))


def effective_phi(element, n, kappa, mu, ell):
    phi = 24 * kappa / (mu * ell**2)
    return {"b21": phi - 1 / n**2, "abaqus_b21": phi - 0.5 / n**2, "timoshenko": phi, "euler_bernoulli": 0.0}[element]


@pytest.mark.parametrize(
    "element,n", [("b21", 1), ("b21", 2), ("b21", 4), ("b21", 8), ("timoshenko", 4), ("euler_bernoulli", 4), ("abaqus_b21", 4)]
)
@pytest.mark.parametrize("kappa", [1e-2, 1e-6])
def test_honeycomb_lees_edwards_closed_form(element, n, kappa):
    net = honeycomb(6, 6)
    ell, mu = 1 / SQ3, 1.0
    res = wf.shear(net, gamma=1e-3, mu=mu, kappa=kappa, boundary="lees_edwards", element=element,
                   elements_per_segment=n, solver="direct")
    expect = honeycomb_G(kappa, mu, ell, effective_phi(element, n, kappa, mu, ell))
    assert res.G == pytest.approx(expect, rel=1e-8)
    assert res.G_stress == pytest.approx(res.G, rel=1e-8)


def test_honeycomb_clamped_walls_converge_to_closed_form():
    ell, mu, kappa = 1 / SQ3, 1.0, 1e-4
    expect = honeycomb_G(kappa, mu, ell, effective_phi("b21", 4, kappa, mu, ell))
    errors = []
    for rows in (4, 8, 16):
        res = wf.shear(honeycomb(rows, rows), gamma=1e-4, mu=mu, kappa=kappa, solver="direct")
        errors.append(abs(res.G / expect - 1))
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 0.5 * errors[0]


@pytest.fixture(scope="module")
def composite():
    base = voronoi(n_seeds=150, width=12.0, seed=3)
    return base.with_inclusion(length=6.0, angle=0.6, mu=1e3, kappa=1e-1)


def test_wall_reaction_equals_energy_modulus(composite):
    res = wf.shear(composite, gamma=1e-5, mu=1.0, kappa=1e-5, solver="direct")
    assert res.G_wall == pytest.approx(res.G, rel=1e-8)
    assert res.G_stress == pytest.approx(res.G, rel=1e-8)
    # the split adds up, per family too
    e = res.energy
    assert e.total == pytest.approx(e.base.total + e.inclusion.total, rel=1e-14)
    assert e.inclusion.total > 0


def _random_networks():
    base_v = voronoi(n_seeds=60, width=8.0, seed=1)
    base_m = mikado(n_fibres=120, length=3.0, width=10.0, seed=2)
    return {
        "voronoi": (base_v, "welded"),
        "mikado": (base_m, "welded"),
        "composite": (base_m.with_inclusion(length=5.0, angle=0.3, mu=1e3, kappa=1e2), "welded"),
        "hinged": (base_m, "hinged"),
    }


@pytest.mark.parametrize("name", ["voronoi", "mikado", "composite", "hinged"])
@pytest.mark.parametrize("boundary", ["walls", "lees_edwards"])
def test_matrix_free_equals_assembled(name, boundary, rng):
    net, joints = _random_networks()[name]
    model = build_model(net, 1.0, 1e-4, boundary=boundary, joints=joints)
    op = StiffnessOperator(model)
    K = assemble_stiffness(model, op.element_matrices())
    u = rng.standard_normal(model.n_dof)
    ku = op.matvec(op.asarray(u), op.zeros()).numpy()
    ref = K @ u
    assert np.linalg.norm(ku - ref) <= 1e-12 * np.linalg.norm(ref)
    # ½ uᵀKu equals the sum of segment energies (γ = 0: u is the whole displacement)
    _, e = op.response(op.asarray(u), 0.0)
    assert e.sum() == pytest.approx(0.5 * u @ ref, rel=1e-11)
    assert np.all(e >= -1e-14 * e.sum())


def test_rigid_body_modes_cost_no_energy(rng):
    """Translations and a rotation of every segment (unwrapped) give zero end forces."""
    net = mikado(n_fibres=120, length=3.0, width=10.0, seed=5)
    model = build_model(net, 1.0, 1e-3, boundary="lees_edwards")
    ke = StiffnessOperator(model).element_matrices()
    p1 = net.nodes[net.segments[:, 0]]
    p2 = p1 + net.segment_vectors()
    scale = np.abs(ke).max(axis=(1, 2))
    for mode in ("tx", "ty", "rot"):
        d = np.zeros((net.n_segments, 6))
        if mode == "tx":
            d[:, [0, 3]] = 1.0
        elif mode == "ty":
            d[:, [1, 4]] = 1.0
        else:
            d[:, 0], d[:, 1], d[:, 2] = -p1[:, 1], p1[:, 0], 1.0
            d[:, 3], d[:, 4], d[:, 5] = -p2[:, 1], p2[:, 0], 1.0
        f = np.einsum("sij,sj->si", ke, d)
        size = np.abs(d).max(axis=1)
        assert np.all(np.abs(f).max(axis=1) <= 1e-12 * scale * size)


@pytest.mark.parametrize("element", ["b21", "abaqus_b21"])
@pytest.mark.parametrize("n", [2, 4])
def test_condensed_equals_explicit_interior_nodes(composite, element, n):
    kw = dict(gamma=1e-5, mu=1.0, kappa=1e-4, solver="direct", element=element)
    walled = composite.cut_walls()  # cut first, so both meshes share the same segments
    cond = wf.shear(walled, elements_per_segment=n, **kw)
    expl = wf.shear(explicit_interior_network(walled, n), elements_per_segment=1, **kw)
    assert expl.model.n_dof > cond.model.n_dof
    for part in ("total", "stretch", "bend", "shear"):
        assert getattr(expl.energy, part) == pytest.approx(getattr(cond.energy, part), rel=1e-9, abs=1e-12 * cond.energy.total)
    for fam in ("base", "inclusion"):
        assert getattr(expl.energy, fam).total == pytest.approx(getattr(cond.energy, fam).total, rel=1e-9)
    # interior displacements recovered from the condensed solution equal the explicit nodes'
    interior = cond.interior_displacements()  # (m, n-1, 3)
    n0 = cond.network.n_nodes
    explicit = expl.displacement[n0:].reshape(cond.network.n_segments, n - 1, 3)
    scale = np.abs(explicit).max()
    np.testing.assert_allclose(interior, explicit, atol=1e-8 * scale)


def test_abaqus_scaling_effect_is_reported_size():
    """abaqus_b21 vs b21 at n = 4: stiffer in bending by ~3 % vs ~6.7 % (guided single beam)."""
    seeds, w, h = triangular_lattice_seeds(6, 6, 1.0)
    net = voronoi(seeds=seeds, width=w, height=h)
    kw = dict(gamma=1e-3, mu=1.0, kappa=1e-8, boundary="lees_edwards", solver="direct")
    exact = wf.shear(net, element="euler_bernoulli", **kw).G
    b21 = wf.shear(net, element="b21", **kw).G
    abq = wf.shear(net, element="abaqus_b21", **kw).G
    assert b21 / exact - 1 == pytest.approx(1 / 15, rel=1e-4)  # 1/(1 − 1/16) − 1
    assert abq / exact - 1 == pytest.approx(1 / 31, rel=1e-4)  # 1/(1 − 1/32) − 1


def test_mirror_symmetry_exact():
    base = mikado(n_fibres=150, length=3.0, width=10.0, seed=11)
    theta = 0.4
    a = wf.shear(base.with_inclusion(length=4.0, angle=theta, mu=1e3, kappa=1e1), gamma=1e-5, mu=1.0, kappa=1e-4, solver="direct")
    b = wf.shear(base.mirrored().with_inclusion(length=4.0, angle=np.pi - theta, mu=1e3, kappa=1e1), gamma=1e-5,
                 mu=1.0, kappa=1e-4, solver="direct")
    for part in ("total", "stretch", "bend", "shear"):
        assert getattr(b.energy, part) == pytest.approx(getattr(a.energy, part), rel=1e-10)
    assert b.energy.inclusion.total == pytest.approx(a.energy.inclusion.total, rel=1e-10)


def test_hinged_mikado_affine_limit():
    """Hinged cross-links: G ≤ G_aff always, and G/G_aff rises towards 1 with l_b/l_c."""
    net = mikado(n_fibres=260, length=4.0, width=12.0, seed=21)
    ratios = []
    for kappa in (1e-6, 1e-4, 1e-2):
        res = wf.shear(net, gamma=1e-5, mu=1.0, kappa=kappa, joints="hinged", boundary="lees_edwards", solver="direct",
                       element="euler_bernoulli")
        ratios.append(res.G / res.G_affine)
    ratios = np.array(ratios)
    assert np.all(np.diff(ratios) > 0)
    assert np.all(ratios <= 1.0 + 1e-9)
    assert ratios[-1] > 0.5


def test_geometric_affine_modulus_matches_finite_fibre_formula():
    """G_aff from the geometry vs (ρμ/8)(ν − 2 + (ν + 2)e^{−ν})/ν (docs/model.md §7.4), over realisations."""
    n_fibres, length, width, mu = 300, 3.0, 12.0, 1.0
    rho = n_fibres * length / width**2
    nu = 2 * rho * length / np.pi
    expect = rho * mu / 8 * (nu - 2 + (nu + 2) * np.exp(-nu)) / nu
    values = []
    for seed in range(8):
        net = mikado(n_fibres=n_fibres, length=length, width=width, seed=100 + seed)
        model = build_model(net, mu, 1e-4, boundary="lees_edwards")
        from warpfibre.solve.results import affine_modulus

        values.append(affine_modulus(model))
    values = np.array(values)
    stderr = values.std(ddof=1) / np.sqrt(len(values))
    assert abs(values.mean() - expect) < 4 * stderr + 1e-3 * expect


def test_hinged_mechanism_is_detected():
    """A pin-jointed honeycomb (every edge its own fibre, coordination 3) is floppy."""
    from warpfibre.errors import NetworkCannotBearShear

    net = honeycomb(6, 6)
    with pytest.raises(NetworkCannotBearShear) as err:
        wf.shear(net, gamma=1e-4, mu=1.0, kappa=1e-4, joints="hinged", boundary="lees_edwards", solver="direct")
    assert err.value.reason == "mechanism"
    # welded, the same honeycomb is rigid
    assert wf.shear(net, gamma=1e-4, mu=1.0, kappa=1e-4, boundary="lees_edwards", solver="direct").G > 0


def test_random_voronoi_at_extreme_bending_length_is_not_called_floppy():
    net = voronoi(n_seeds=400, width=20.0, seed=4)
    res = wf.shear(net, gamma=1e-5, mu=1.0, kappa=1e-10, solver="direct")  # l_b/l_c ~ 1e-5
    assert np.isfinite(res.G) and res.G > 0 and res.G_wall == pytest.approx(res.G, rel=1e-6)


@pytest.mark.parametrize("boundary", ["walls", "lees_edwards"])
def test_superlu_nested_dissection_equals_plain_superlu(composite, boundary):
    """The geometric nested-dissection ordering changes speed, not the answer."""
    from warpfibre.solve.direct import assemble_load, factorize, solve_direct
    from warpfibre.solve.ordering import nested_dissection

    model = build_model(composite, 1.0, 1e-5, boundary=boundary)
    op = StiffnessOperator(model)
    ke = op.element_matrices()
    k, f = assemble_stiffness(model, ke), assemble_load(model, ke, 1e-5)
    perm = nested_dissection(model.dof_coordinates(), k, leaf=16)
    assert np.array_equal(np.sort(perm), np.arange(model.n_dof))
    x_nd, info = solve_direct(k, f, factor=factorize(k, "superlu", coords=model.dof_coordinates()))
    x_pl, _ = solve_direct(k, f, factor=factorize(k, "superlu"))
    assert info["method"] == "direct-superlu-nd"
    scale = np.abs(x_pl).max()
    np.testing.assert_allclose(x_nd, x_pl, atol=1e-8 * scale)


def test_user_network_free_and_clamped_sides():
    """A non-periodic user network (e.g. from a segmented image): free sides or clamped sides."""
    from warpfibre.geometry import network_from_arrays

    base = voronoi(n_seeds=120, width=10.0, seed=8).cut_walls()
    keep = ~np.any(base.image[:, :1] != 0, axis=1)  # drop the x-periodic segments: a non-periodic patch
    kw = dict(nodes=base.nodes, segments=base.segments[keep], width=base.width, height=base.height)
    free = network_from_arrays(**kw, wall=base.wall, sides="free")
    # the user says which nodes are clamped: here those within 0.5 of the left/right edges
    wall = base.wall.copy()
    near_side = (base.nodes[:, 0] < 0.5) | (base.nodes[:, 0] > base.width - 0.5)
    wall[near_side & (wall == wf.INTERIOR)] = wf.SIDE
    clamped = network_from_arrays(**kw, wall=wall)
    assert np.sum(clamped.wall == wf.SIDE) > 0
    assert free.periodic == (False, False)
    r_free = wf.shear(free, gamma=1e-5, mu=1.0, kappa=1e-4, solver="direct")
    r_clamped = wf.shear(clamped, gamma=1e-5, mu=1.0, kappa=1e-4, solver="direct")
    assert r_clamped.G > r_free.G > 0  # clamping the sides can only stiffen
    assert r_free.G_wall == pytest.approx(r_free.G, rel=1e-8)


@pytest.mark.parametrize("method", ["superlu", "cholmod"])
def test_symbolic_cache_reuses_analysis_across_a_stiffness_sweep(composite, method):
    """A μ_i sweep keeps K's pattern: one analysis, same answers as fresh factorisations; a new pattern misses."""
    from warpfibre.solve.direct import HAVE_CHOLMOD, SymbolicCache, assemble_load, factorize, solve_direct

    if method == "cholmod" and not HAVE_CHOLMOD:
        pytest.skip("CHOLMOD (scikit-sparse) not installed")
    import dataclasses

    cache = SymbolicCache(max_entries=2)
    for mu_i in (1e-3, 1.0, 1e3):  # the inclusion's stretching stiffness changes, its pattern does not
        net = dataclasses.replace(composite, mu=np.where(composite.family == 1, mu_i, np.nan))
        model = build_model(net, 1.0, 1e-5)
        op = StiffnessOperator(model)
        ke = op.element_matrices()
        k, f = assemble_stiffness(model, ke), assemble_load(model, ke, 1e-5)
        coords = model.dof_coordinates()
        x_c, _ = solve_direct(k, f, factor=factorize(k, method, coords=coords, symbolic=cache))
        x_f, _ = solve_direct(k, f, factor=factorize(k, method, coords=coords))
        np.testing.assert_allclose(x_c, x_f, atol=1e-10 * np.abs(x_f).max())
    assert (cache.misses, cache.hits, len(cache)) == (1, 2, 1)
    other = build_model(voronoi(n_seeds=40, width=5.0, seed=3), 1.0, 1e-5)
    ko = assemble_stiffness(other, StiffnessOperator(other).element_matrices())
    factorize(ko, method, coords=other.dof_coordinates(), symbolic=cache)
    assert (cache.misses, len(cache)) == (2, 2)
