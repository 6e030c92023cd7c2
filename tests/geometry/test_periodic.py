import numpy as np

from warpfibre.geometry import periodic as pbc


def test_wrap_in_range_and_idempotent():
    box = (2.0, 3.0)
    p = np.array([[-1e-17, 3.0], [2.0, -3.0], [5.5, 7.25], [-0.5, 1.0]])
    w = pbc.wrap(p, box)
    assert np.all(w >= 0) and np.all(w[:, 0] < 2.0) and np.all(w[:, 1] < 3.0)
    np.testing.assert_array_equal(pbc.wrap(w, box), w)
    np.testing.assert_allclose(w[2], [1.5, 1.25])


def test_wrap_non_periodic_untouched():
    p = np.array([[-1.0, 5.0]])
    np.testing.assert_array_equal(pbc.wrap(p, (2.0, 3.0), (True, False)), [[1.0, 5.0]])


def test_minimum_image_and_shift():
    box = np.array([2.0, 3.0])
    d = np.array([[1.9, -2.9], [0.4, 0.2]])
    mi = pbc.minimum_image(d, box)
    np.testing.assert_allclose(mi, [[-0.1, 0.1], [0.4, 0.2]])
    a = np.array([[1.9, 2.9]])
    v = np.array([[0.2, 0.3]])
    b = pbc.wrap(a + v, box)
    n = pbc.image_shift(a, v, b, box)
    np.testing.assert_array_equal(n, [[1, 1]])
    np.testing.assert_allclose(b + n * box - a, v)
    assert pbc.image_shift(a, v, b, box, (True, False))[0, 1] == 0
