import numpy as np
import pytest

from warpfibre.geometry import periodic as pbc
from warpfibre.geometry import triangular_lattice_seeds, voronoi


def _check_periodic_consistency(net):
    v = net.segment_vectors()
    # every segment is its own minimum image (short compared with the box)
    np.testing.assert_allclose(pbc.minimum_image(v, net.box), v, atol=1e-12)
    assert np.all(net.nodes >= 0) and np.all(net.nodes < net.box)


def test_poisson_voronoi_counts_and_lengths():
    M, W, H = 1500, 1.0, 1.3
    lam = M / (W * H)
    means, dens = [], []
    for seed in range(10):
        net = voronoi(M, W, H, seed=seed)
        assert net.n_nodes == 2 * M
        assert net.n_segments == 3 * M
        assert np.all(net.coordination() == 3)
        assert net.periodic == (True, True)
        _check_periodic_consistency(net)
        lens = net.segment_lengths()
        assert lens.min() > 0
        means.append(lens.mean())
        dens.append(lens.sum() / net.area)
    means, dens = np.array(means), np.array(dens)
    se_m = means.std(ddof=1) / np.sqrt(means.size)
    se_d = dens.std(ddof=1) / np.sqrt(dens.size)
    assert abs(means.mean() - 2.0 / (3.0 * np.sqrt(lam))) < 4.5 * se_m
    assert abs(dens.mean() - 2.0 * np.sqrt(lam)) < 4.5 * se_d
    # the bound is a real statistical bound, not a loose tolerance
    assert 4.5 * se_m < 0.01 * means.mean()


def test_voronoi_margin_tiling_matches_full_tiling(monkeypatch):
    import importlib

    vmod = importlib.import_module("warpfibre.geometry.voronoi")

    a = voronoi(300, 2.0, 1.0, seed=4)
    orig = vmod._tiled_ridges
    monkeypatch.setattr(vmod, "_tiled_ridges", lambda pts, box, margin: orig(pts, box, float(box.min())))
    b = vmod.voronoi(300, 2.0, 1.0, seed=4)
    np.testing.assert_allclose(np.sort(a.segment_lengths()), np.sort(b.segment_lengths()), rtol=0, atol=1e-13)
    assert a.n_nodes == b.n_nodes


@pytest.mark.parametrize("cols,rows", [(6, 4), (10, 12), (7, 8)])
def test_honeycomb_from_triangular_lattice(cols, rows):
    a = 0.7
    seeds, W, H = triangular_lattice_seeds(cols, rows, a)
    assert W == pytest.approx(cols * a)
    assert H / W == pytest.approx(rows / cols * np.sqrt(3) / 2, rel=1e-14)
    net = voronoi(seeds=seeds, width=W, height=H)
    M = cols * rows
    assert net.n_nodes == 2 * M and net.n_segments == 3 * M
    assert np.all(net.coordination() == 3)
    np.testing.assert_allclose(net.segment_lengths(), a / np.sqrt(3), rtol=0, atol=1e-12)
    _check_periodic_consistency(net)


def test_square_lattice_degenerate_vertices_are_merged():
    s = np.array([[i + 0.5, j + 0.5] for i in range(5) for j in range(4)], float)
    net = voronoi(seeds=s, width=5.0, height=4.0)
    assert net.n_nodes == 20 and net.n_segments == 40
    assert np.all(net.coordination() == 4)
    np.testing.assert_allclose(net.segment_lengths(), 1.0, atol=1e-12)


def test_rectangular_voronoi():
    net = voronoi(400, 3.0, 1.0, seed=1)
    assert net.width == 3.0 and net.height == 1.0
    assert net.n_segments == 1200 and np.all(net.coordination() == 3)
    _check_periodic_consistency(net)
    assert net.meta["n_seeds"] == 400 and net.kind == "voronoi"
