import numpy as np
import pytest

from warpfibre.errors import InputError
from warpfibre.geometry import BOTTOM, INCLUSION, INTERIOR, SIDE, TOP, network_from_arrays


def _ok():
    nodes = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [0.0, 1.0], [2.0, 1.0]])
    segs = np.array([[0, 1], [1, 2], [3, 1], [1, 4]])
    return nodes, segs


def test_defaults_and_walls():
    nodes, segs = _ok()
    net = network_from_arrays(nodes, segs)
    assert net.width == 2.0 and net.height == 2.0
    assert net.periodic == (False, False)
    np.testing.assert_array_equal(net.wall, [BOTTOM, INTERIOR, TOP, INTERIOR, INTERIOR])
    np.testing.assert_array_equal(net.fibre, np.arange(4))
    assert net.mu is None and net.kind == "user"
    cl = network_from_arrays(nodes, segs, sides="clamped")
    np.testing.assert_array_equal(cl.wall, [BOTTOM, INTERIOR, TOP, SIDE, SIDE])


def test_bounding_box_origin_shift():
    nodes, segs = _ok()
    net = network_from_arrays(nodes + [5.0, -3.0], segs)
    np.testing.assert_allclose(net.nodes, nodes)
    assert net.meta["origin"] == [5.0, -3.0]


def test_periodic_user_network_and_nan_default():
    nodes = np.array([[0.2, 0.5], [0.8, 0.5]])
    segs = np.array([[0, 1], [1, 0]])
    image = np.array([[0, 0], [1, 0]])
    net = network_from_arrays(
        nodes, segs, width=1.0, height=1.0, image=image, periodic=(True, False), mu=[np.nan, 2.0], family=[0, 1]
    )
    np.testing.assert_allclose(net.segment_lengths(), [0.6, 0.4])
    assert net.family[1] == INCLUSION
    m, k = net.material(1.0, 3.0)
    np.testing.assert_array_equal(m, [1.0, 2.0])


def _bad_cases():
    nodes, segs = _ok()
    return [
        (dict(nodes=nodes[:, :1]), "nodes"),
        (dict(nodes=nodes.astype(str)), "nodes"),
        (dict(nodes=np.where(nodes == 1.0, np.nan, nodes)), "nodes"),
        (dict(nodes=np.where(nodes == 1.0, np.inf, nodes)), "nodes"),
        (dict(nodes=np.array(nodes, dtype=object)), "nodes"),
        (dict(segments=segs.astype(float)), "segments"),
        (dict(segments=segs[:, :1]), "segments"),
        (dict(segments=np.array([[0, 5]])), "segments"),
        (dict(segments=np.array([[-1, 2]])), "segments"),
        (dict(segments=np.array([[1, 1]])), "segments"),
        (dict(segments=np.array([[0, 1], [1, 0]])), "segments"),
        (dict(segments=np.array([[0, 1], [0, 1]])), "segments"),
        (dict(nodes=np.array([[0.0, 0], [0, 0], [1, 1]]), segments=np.array([[0, 1], [1, 2]])), "segments"),
        (dict(width=0.0), "width"),
        (dict(width=-1.0), "width"),
        (dict(height=np.nan), "height"),
        (dict(height=np.inf), "height"),
        (dict(width="2"), "width"),
        (dict(width=1.0), "nodes"),
        (dict(image=np.ones((4, 2), int)), "image"),
        (dict(image=np.zeros((3, 2), int)), "image"),
        (dict(image=np.zeros((4, 2))), "image"),
        (dict(family=[0, 1, 2, 0]), "family"),
        (dict(family=[0, 1, 0]), "family"),
        (dict(fibre=[0, -1, 2, 3]), "fibre"),
        (dict(mu=[1.0, -1.0, 1.0, 1.0]), "mu"),
        (dict(mu=[1.0, 0.0, 1.0, 1.0]), "mu"),
        (dict(kappa=[1.0, np.inf, 1.0, 1.0]), "kappa"),
        (dict(kappa=[1.0, 1.0]), "kappa"),
        (dict(wall=[0, 0, 0, 0, 9]), "wall"),
        (dict(wall=[0, 0]), "wall"),
        (dict(periodic=(True, False)), "width"),
        (dict(periodic=(True,)), "periodic"),
        (dict(periodic="yes"), "periodic"),
        (dict(sides="glued"), "sides"),
        (dict(sides="clamped", periodic=(True, False), width=2.5), "sides"),
    ]


@pytest.mark.parametrize("kwargs,field", _bad_cases())
def test_bad_user_input(kwargs, field):
    nodes, segs = _ok()
    kw = dict(nodes=nodes, segments=segs)
    kw.update(kwargs)
    with pytest.raises(InputError, match=field):
        network_from_arrays(**kw)
