import numpy as np
import pytest

from warpfibre.errors import InputError
from warpfibre.geometry import BASE, INCLUSION, insert_inclusion, mikado, network_from_arrays, voronoi


def _brute_force_crossings(net, c, t, L):
    """Independent count: orientation tests against all 3x3 periodic placements of every segment."""
    A = c - 0.5 * L * t
    B = c + 0.5 * L * t
    pts = []

    def orient(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])

    v = net.segment_vectors()
    p0 = net.nodes[net.segments[:, 0]]
    for sx in (-1, 0, 1):
        for sy in (-1, 0, 1):
            C = p0 + np.array([sx, sy]) * net.box
            D = C + v
            o1 = orient(A, B, C)
            o2 = orient(A, B, D)
            o3 = orient(C, D, A)
            o4 = orient(C, D, B)
            hit = (o1 * o2 < 0) & (o3 * o4 < 0)
            for k in np.flatnonzero(hit):
                # intersection point along the inclusion
                den = v[k, 0] * t[1] - v[k, 1] * t[0]
                w = c - C[k]
                s = (w[0] * v[k, 1] - w[1] * v[k, 0]) / den
                pts.append(s)
    return np.sort(np.array(pts))


@pytest.mark.parametrize(
    "kind,L,theta",
    [
        ("voronoi", 1.9, 0.0),  # nearly the full width: crosses segments that straddle x = 0
        ("voronoi", 2.6, np.arctan2(1.8, 1.9)),  # nearly the diagonal: corner-crossing segments
        ("voronoi", 1.0, 0.7),
        ("mikado", 3.5, np.pi / 4),
        ("mikado", 3.9, 0.0),
        ("mikado", 3.9, np.pi / 2),
    ],
)
def test_crossings_match_brute_force(kind, L, theta):
    if kind == "voronoi":
        net = voronoi(200, 1.95, 1.85, seed=7)
    else:
        net = mikado(250, 1.0, 4.0, seed=7)
    c = net.box / 2
    t = np.array([np.cos(theta), np.sin(theta)])
    s_ref = _brute_force_crossings(net, c, t, L)
    inc = insert_inclusion(net, L, theta, mu=1e3, kappa=1e4)
    meta = inc.meta["inclusion"]
    assert meta["n_crossings"] == s_ref.size
    isegs = inc.family == INCLUSION
    assert isegs.sum() == s_ref.size - 1
    lens = inc.segment_lengths()
    assert lens[isegs].sum() == pytest.approx(s_ref[-1] - s_ref[0], rel=1e-12)
    assert lens[~isegs].sum() == pytest.approx(net.segment_lengths().sum(), rel=1e-13)
    assert np.all(inc.fibre[isegs] == net.fibre.max() + 1)
    np.testing.assert_array_equal(inc.mu[isegs], 1e3)
    np.testing.assert_array_equal(inc.kappa[isegs], 1e4)
    assert np.all(np.isnan(inc.mu[~isegs])) and np.all(np.isnan(inc.kappa[~isegs]))
    assert inc.n_nodes == net.n_nodes + s_ref.size
    # inclusion segments are collinear with the inclusion
    ang = inc.segment_angles()[isegs]
    assert np.allclose(np.sin(ang - theta), 0.0, atol=1e-12)
    assert np.all(inc.nodes >= 0) and np.all(inc.nodes < inc.box)
    assert lens.min() > 0


@pytest.mark.parametrize("theta", [0.3, np.pi / 4, 1.2])
@pytest.mark.parametrize("maker", [lambda: voronoi(300, 2.0, seed=3), lambda: mikado(300, 1.0, 4.0, seed=3)])
def test_mirror_symmetry(maker, theta):
    net = maker()
    a = insert_inclusion(net, 1.7, theta, 10.0, 10.0)
    b = insert_inclusion(net.mirrored(), 1.7, np.pi - theta, 10.0, 10.0)
    assert a.meta["inclusion"]["n_crossings"] == b.meta["inclusion"]["n_crossings"]
    np.testing.assert_allclose(np.sort(a.segment_lengths()), np.sort(b.segment_lengths()), rtol=0, atol=1e-12)
    am = a.mirrored()
    np.testing.assert_allclose(
        np.sort(am.segment_angles()[am.family == INCLUSION]), np.sort(b.segment_angles()[b.family == INCLUSION]), atol=1e-12
    )


def test_crossing_at_existing_node_reuses_it():
    xs = [0.5, 1.5, 2.5]
    nodes = np.array([[x, y] for y in xs for x in xs])
    idx = lambda i, j: 3 * j + i  # noqa: E731
    segs = [[idx(i, j), idx(i + 1, j)] for j in range(3) for i in range(2)]
    segs += [[idx(i, j), idx(i, j + 1)] for j in range(2) for i in range(3)]
    net = network_from_arrays(nodes, segs, width=3.0, height=3.0)
    theta = np.arctan(0.5)
    inc = insert_inclusion(net, 2.6, theta, 5.0, 5.0)
    assert inc.meta["inclusion"]["n_crossings"] == 3
    assert inc.n_nodes == net.n_nodes + 2
    assert np.sum(inc.family == INCLUSION) == 2
    assert inc.segment_lengths()[inc.family == INCLUSION].sum() == pytest.approx(2 * np.hypot(1.0, 0.5))
    assert inc.coordination()[idx(1, 1)] == 6


def test_existing_overrides_kept_and_cut_network():
    net = voronoi(200, 2.0, seed=1)
    mu = np.full(net.n_segments, np.nan)
    mu[:10] = 7.0
    net = net.replace(mu=mu)
    inc = insert_inclusion(net.cut_walls(), 1.5, 0.4, 2.0, 3.0)
    assert inc.periodic == (True, False)
    assert np.sum(inc.mu == 7.0) >= 10
    assert inc.kappa is not None
    assert np.all(inc.family[inc.mu == 7.0] == BASE)


@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(length=2.1, angle=0.0), "length"),
        (dict(length=2.0, angle=0.0), "length"),
        (dict(length=2.0, angle=0.0, centre=(0.9, 1.0)), "length"),
        (dict(length=0.5, angle=0.0, centre=(2.5, 1.0)), "centre"),
        (dict(length=0.5, angle=0.0, centre=(np.nan, 1.0)), "centre"),
        (dict(length=-1.0, angle=0.0), "length"),
        (dict(length=np.inf, angle=0.0), "length"),
        (dict(length=1.0, angle=np.nan), "angle"),
        (dict(length=1.0, angle=0.0, mu=0.0), "mu"),
        (dict(length=1.0, angle=0.0, kappa=-1.0), "kappa"),
        (dict(length=1.0, angle=0.0, kappa=np.nan), "kappa"),
    ],
)
def test_bad_inclusion(kwargs, field):
    net = voronoi(100, 2.0, seed=0)
    kw = dict(mu=1.0, kappa=1.0)
    kw.update(kwargs)
    with pytest.raises(InputError, match=field):
        insert_inclusion(net, **kw)


@pytest.mark.parametrize("frac", [0.01, 0.5, 1.0])
def test_inclusion_shorter_than_a_cell_warns_and_leaves_network_unchanged(frac):
    """Fewer than two crossings (here: L_i up to one mean segment length at the box centre) used to raise
    IndexError; the documented behaviour is a warning and no inclusion segment."""
    net = voronoi(n_seeds=120, width=1.0, seed=3)
    lc = float(net.segment_lengths().mean())
    c, t, L = np.array([0.5, 0.5]), np.array([np.cos(0.3), np.sin(0.3)]), frac * lc
    n_ref = _brute_force_crossings(net, c, t, L).size
    assert n_ref < 2  # this placement really crosses fewer than two segments (independent count)
    with pytest.warns(UserWarning, match="no inclusion segment was added"):
        out = insert_inclusion(net, length=L, angle=0.3, mu=1e3, kappa=1e-3)
    np.testing.assert_array_equal(out.nodes, net.nodes)
    np.testing.assert_array_equal(out.segments, net.segments)
    assert not np.any(out.family == INCLUSION)
    meta = out.meta["inclusion"]
    assert meta["n_crossings"] == n_ref and meta["fibre"] is None and meta["length_between_crossings"] == 0.0


def test_inclusion_with_one_crossing_adds_nothing():
    net = voronoi(n_seeds=120, width=1.0, seed=3)
    with pytest.warns(UserWarning, match="crosses 1 segment"):
        out = insert_inclusion(net, length=0.1, angle=0.3, mu=1e3, kappa=1e-3)
    assert out.n_nodes == net.n_nodes and out.n_segments == net.n_segments
    assert out.meta["inclusion"]["n_crossings"] == 1


def test_short_inclusion_composite_has_the_base_energy():
    """A composite whose inclusion added nothing solves to exactly the base network's energy."""
    import warnings

    import warpfibre as wf

    net = voronoi(n_seeds=120, width=1.0, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        comp = net.with_inclusion(length=0.01, angle=0.3, mu=1e3, kappa=1e-3)
    h0 = wf.shear(net, kappa=1e-5, outputs=()).energy.total
    h1 = wf.shear(comp, kappa=1e-5, outputs=()).energy.total
    assert h1 == pytest.approx(h0, rel=1e-12)


@pytest.mark.parametrize("angle", [45.0, -7.0, 2 * np.pi + 0.01])
def test_angle_above_two_pi_warns_degrees(angle):
    net = voronoi(n_seeds=120, width=1.0, seed=3)
    with pytest.warns(UserWarning, match="radians"):
        out = net.with_inclusion(length=0.5, angle=angle, mu=1e3, kappa=1e-3)
    assert out.meta["inclusion"]["angle"] == angle  # used as given (radians), only warned


def test_angle_within_two_pi_does_not_warn():
    import warnings

    net = voronoi(n_seeds=120, width=1.0, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        net.with_inclusion(length=0.5, angle=-np.pi, mu=1e3, kappa=1e-3)
        net.with_inclusion(length=0.5, angle=2 * np.pi, mu=1e3, kappa=1e-3)
