import warnings

import numpy as np
import pytest

from warpfibre.errors import InputError, NetworkCannotBearShear
from warpfibre.geometry import (
    BOTTOM,
    INTERIOR,
    TOP,
    cut_walls,
    load_path_report,
    mikado,
    network_from_arrays,
    prune_dangling,
    remove_floating_clusters,
    triangular_lattice_seeds,
    voronoi,
)


@pytest.mark.parametrize("maker", [lambda: mikado(500, 1.0, 5.0, 4.0, seed=5), lambda: voronoi(300, 2.0, 1.5, seed=5)])
def test_cut_walls(maker):
    net = maker()
    cut = cut_walls(net)
    assert cut.periodic == (True, False)
    assert np.all(cut.image[:, 1] == 0)
    top = cut.wall == TOP
    bot = cut.wall == BOTTOM
    assert top.sum() > 0 and bot.sum() > 0
    assert np.all(cut.nodes[top, 1] == cut.height)
    assert np.all(cut.nodes[bot, 1] == 0.0)
    n_cut = int(np.sum(net.image[:, 1] != 0))
    assert top.sum() == n_cut and bot.sum() == n_cut
    assert np.all(cut.coordination()[top | bot] == 1)
    assert cut.segment_lengths().sum() == pytest.approx(net.segment_lengths().sum(), rel=1e-13)
    assert cut.segment_lengths().min() > 0
    # interior nodes still have coordination >= 2
    assert cut.coordination()[cut.wall == INTERIOR].min() >= 2
    rep = load_path_report(cut, "walls")
    assert rep.n_load_bearing >= 1


def test_cut_walls_honeycomb():
    seeds, W, H = triangular_lattice_seeds(8, 8, 1.0)
    cut = cut_walls(voronoi(seeds=seeds, width=W, height=H))
    assert cut.segment_lengths().sum() == pytest.approx(3 * 64 / np.sqrt(3), rel=1e-13)
    assert np.all(cut.nodes[cut.wall == TOP, 1] == H)


def test_cut_walls_needs_y_periodic():
    n = cut_walls(voronoi(50, seed=1))
    with pytest.raises(InputError, match="periodic"):
        cut_walls(n)


def test_prune_dangling_chain():
    # square loop with a dangling chain of 3 segments, plus a wall-anchored tail
    nodes = [[0, 1], [1, 1], [1, 2], [0, 2], [2, 1.5], [3, 1.5], [4, 1.5], [0.5, 0]]
    segs = [[0, 1], [1, 2], [2, 3], [3, 0], [1, 4], [4, 5], [5, 6], [0, 7]]
    net = network_from_arrays(nodes, segs, width=4.0, height=2.0)
    assert net.wall[7] == BOTTOM and net.wall[2] == TOP and net.wall[3] == TOP
    p = prune_dangling(net)
    assert p.n_segments == 5 and p.n_nodes == 5
    assert np.all(p.coordination()[p.wall == INTERIOR] >= 2)


def _walls_net(with_float=True, connected=True):
    nodes = [[1, 0], [1, 1], [1, 2], [3, 0], [3, 0.8], [3, 1.2], [3, 2]]
    segs = [[0, 1], [1, 2], [3, 4], [5, 6]] if connected else [[0, 1], [3, 4], [5, 6]]
    if with_float:
        nodes += [[2, 1], [2.3, 1.2], [2.1, 1.5]]
        segs += [[7, 8], [8, 9], [9, 7]]
    if not connected:
        nodes[2] = [1.0, 1.5]
    return network_from_arrays(np.array(nodes, float), np.array(segs), width=4.0, height=2.0)


def test_floating_cluster_removed_with_warning():
    net = _walls_net()
    rep = load_path_report(net, "walls")
    assert rep.n_components == 4
    d = rep.as_dict()
    assert d["n_both"] == 1 and d["n_bottom_only"] == 1 and d["n_top_only"] == 1 and d["n_neither"] == 1
    with pytest.warns(UserWarning, match="1 floating cluster"):
        out, rep2 = remove_floating_clusters(net, "walls")
    assert out.n_nodes == 7 and out.n_segments == 4
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out2, _ = remove_floating_clusters(out, "walls")  # nothing floating: no warning
    assert out2.n_segments == 4


def test_no_load_path_raises():
    net = _walls_net(with_float=False, connected=False)
    with pytest.raises(NetworkCannotBearShear) as ei:
        remove_floating_clusters(net, "walls")
    assert ei.value.reason == "no-load-path"


def _le_net(with_y=True):
    nodes = [[0.5, 1], [1.5, 1], [2.5, 1], [3.5, 1]]
    segs = [[0, 1], [1, 2], [2, 3], [3, 0]]
    image = [[0, 0], [0, 0], [0, 0], [1, 0]]
    if with_y:
        nodes += [[2, 0.5], [2, 1.7], [2, 2.5], [2.2, 3.5]]
        segs += [[4, 5], [5, 6], [6, 7], [7, 4]]
        image += [[0, 0], [0, 0], [0, 0], [0, 1]]
    k = len(nodes)
    nodes += [[0.5, 3], [1, 3.5], [1.2, 2.8]]
    segs += [[k, k + 1], [k + 1, k + 2], [k + 2, k]]
    image += [[0, 0]] * 3
    return network_from_arrays(nodes, segs, width=4.0, height=4.0, image=image, periodic=(True, True))


def test_lees_edwards_winding():
    net = _le_net()
    rep = load_path_report(net, "lees_edwards")
    assert rep.n_components == 3
    ranks = rep.winding_rank[rep.labels[[0, 4, 8]]]
    np.testing.assert_array_equal(ranks, [1, 1, 0])
    assert rep.winds_x[rep.labels[0]] and not rep.winds_y[rep.labels[0]]
    assert rep.winds_y[rep.labels[4]] and not rep.winds_x[rep.labels[4]]
    with pytest.warns(UserWarning, match="floating"):
        out, _ = remove_floating_clusters(net, "lees_edwards")
    assert out.n_nodes == 8
    with pytest.raises(NetworkCannotBearShear):
        remove_floating_clusters(_le_net(with_y=False), "lees_edwards")
    m = mikado(400, 1.0, 4.0, seed=2)
    r = load_path_report(m, "lees_edwards")
    assert r.winding_rank.max() == 2 and r.n_load_bearing >= 1


def test_boundary_argument_checked():
    with pytest.raises(InputError, match="boundary"):
        load_path_report(voronoi(20, seed=0), "nope")
    with pytest.raises(InputError, match="boundary"):
        load_path_report(voronoi(20, seed=0), "walls")


def test_cut_walls_node_exactly_on_boundary():
    # node 0 sits on y = 0; segment 0 -> 1 goes downwards through the boundary (image -1)
    nodes = np.array([[0.5, 0.0], [0.5, 0.7], [1.5, 0.2], [1.5, 0.8]])
    segs = np.array([[0, 1], [1, 0], [2, 3], [3, 2], [1, 3], [0, 2]])
    img = np.array([[0, 0], [0, 1], [0, 0], [0, 1], [0, 0], [0, 0]])
    net = network_from_arrays(nodes, segs, width=2.0, height=1.0, image=img, periodic=(True, True))
    c = cut_walls(net)
    assert c.segment_lengths().sum() == pytest.approx(net.segment_lengths().sum(), rel=1e-14)
    assert c.segment_lengths().min() > 0
    assert c.wall[0] == BOTTOM  # reused as the bottom wall node, no zero-length piece
    assert np.all(c.nodes[c.wall == TOP, 1] == 1.0) and np.all(c.nodes[c.wall == BOTTOM, 1] == 0.0)
