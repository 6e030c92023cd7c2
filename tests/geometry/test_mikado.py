import numpy as np
import pytest

from warpfibre.geometry import expected_l_over_lc, mikado, n_fibres_for, crossings_for_l_over_lc
from warpfibre.geometry import periodic as pbc


def _realisations(n, L, W, H, seeds):
    return [mikado(n, L, W, H, seed=s) for s in seeds]


@pytest.fixture(scope="module")
def ensemble():
    # rho L = N L^2 / A ~ 16 -> nu ~ 10
    N, L, W, H = 800, 1.0, 7.0, 7.0
    return N, L, W, H, _realisations(N, L, W, H, range(8))


def test_buffon_crossings(ensemble):
    N, L, W, H, nets = ensemble
    nu = np.array([n.meta["crossings_per_fibre"] for n in nets])
    rho = N * L / (W * H)
    # periodic torus, L < W/2: each of the N-1 other fibres crosses with probability 2L^2/(pi A)
    expect = 2 * rho * L / np.pi * (N - 1) / N
    se = nu.std(ddof=1) / np.sqrt(nu.size)
    assert abs(nu.mean() - expect) < 4.5 * se
    assert nets[0].meta["crossings_per_fibre_buffon"] == pytest.approx(2 * rho * L / np.pi)


def test_l_over_lc_after_pruning(ensemble):
    N, L, W, H, nets = ensemble
    ratios, preds = [], []
    for n in nets:
        ratios.append(L / n.segment_lengths().mean())
        preds.append(expected_l_over_lc(n.meta["crossings_per_fibre"]))
    ratios, preds = np.array(ratios), np.array(preds)
    diff = ratios - preds
    se = diff.std(ddof=1) / np.sqrt(diff.size)
    assert abs(diff.mean()) < 4.5 * se + 1e-3 * preds.mean()
    # the closed form of docs/model.md §7.4 at rho L = 24 (nu = 48/pi): 16.43
    assert expected_l_over_lc(2 * 24 / np.pi) == pytest.approx(16.43, abs=0.01)


def test_segment_lengths_and_geometry(ensemble):
    N, L, W, H, nets = ensemble
    cvs = []
    for n in nets:
        lens = n.segment_lengths()
        assert lens.min() > 0 and lens.max() < L
        cvs.append(lens.std() / lens.mean())
        c = n.coordination()
        assert c.min() >= 2 and c.max() <= 4
        v = n.segment_vectors()
        np.testing.assert_allclose(pbc.minimum_image(v, n.box), v, atol=1e-12)
        # segments of one fibre are collinear
        ang = np.mod(n.segment_angles(), np.pi)
        order = np.argsort(n.fibre, kind="stable")
        f, a = n.fibre[order], ang[order]
        same = f[1:] == f[:-1]
        d = np.abs(a[1:] - a[:-1])[same]
        d = np.minimum(d, np.pi - d)
        assert d.max() < 1e-9
        assert np.all(n.nodes >= 0) and np.all(n.nodes < n.box)
    assert abs(np.mean(cvs) - 1.0) < 0.12


def test_pruning_removes_chains_at_low_density():
    # low density: many dangling chains to peel iteratively
    n = mikado(300, 1.0, 6.0, seed=3)
    c = n.coordination()
    assert c.min() >= 2
    assert n.meta["n_segments_before_pruning"] > n.n_segments


def test_rectangular_mikado():
    n = mikado(600, 1.0, 9.0, 4.0, seed=2)
    assert n.width == 9.0 and n.height == 4.0
    assert np.all(n.nodes[:, 0] < 9.0) and np.all(n.nodes[:, 1] < 4.0)
    assert n.segment_lengths().max() < 1.0
    assert n.meta["rho"] == pytest.approx(600 / 36.0)


def test_reproducible_and_helpers():
    a = mikado(200, 1.0, 4.0, seed=11)
    b = mikado(200, 1.0, 4.0, seed=11)
    np.testing.assert_array_equal(a.nodes, b.nodes)
    np.testing.assert_array_equal(a.segments, b.segments)
    nu = crossings_for_l_over_lc(43.5)
    assert expected_l_over_lc(nu) == pytest.approx(43.5, rel=1e-12)
    assert 4500 < n_fibres_for(43.5, 8.3) < 4700
