"""Every bad generator argument raises InputError naming the field."""

import numpy as np
import pytest

from warpfibre.errors import InputError
from warpfibre.geometry import crossings_for_l_over_lc, mikado, n_fibres_for, triangular_lattice_seeds, voronoi

CASES = [
    (lambda: mikado(0, 1.0, 5.0), "n_fibres"),
    (lambda: mikado(-3, 1.0, 5.0), "n_fibres"),
    (lambda: mikado(10.5, 1.0, 5.0), "n_fibres"),
    (lambda: mikado("10", 1.0, 5.0), "n_fibres"),
    (lambda: mikado(True, 1.0, 5.0), "n_fibres"),
    (lambda: mikado(10, 0.0, 5.0), "length"),
    (lambda: mikado(10, -1.0, 5.0), "length"),
    (lambda: mikado(10, np.nan, 5.0), "length"),
    (lambda: mikado(10, np.inf, 5.0), "length"),
    (lambda: mikado(10, 2.5, 5.0), "length"),
    (lambda: mikado(10, 2.0, 5.0, 3.9), "length"),
    (lambda: mikado(10, 1.0, 0.0), "width"),
    (lambda: mikado(10, 1.0, np.inf), "width"),
    (lambda: mikado(10, 1.0, 5.0, -2.0), "height"),
    (lambda: mikado(10, 1.0, 5.0, seed=-1), "seed"),
    (lambda: mikado(10, 1.0, 5.0, seed=1.5), "seed"),
    (lambda: voronoi(0, 1.0), "n_seeds"),
    (lambda: voronoi(2, 1.0), "n_seeds"),
    (lambda: voronoi(10.2, 1.0), "n_seeds"),
    (lambda: voronoi(None, 1.0), "n_seeds"),
    (lambda: voronoi(10, 0.0), "width"),
    (lambda: voronoi(10, np.nan), "width"),
    (lambda: voronoi(10, 1.0, -1.0), "height"),
    (lambda: voronoi(seeds=np.zeros((5, 3))), "seeds"),
    (lambda: voronoi(seeds=np.array([[0.1, np.nan]] * 5)), "seeds"),
    (lambda: voronoi(seeds=np.array([["a", "b"]] * 5)), "seeds"),
    (lambda: voronoi(4, seeds=np.random.default_rng(0).uniform(size=(5, 2))), "n_seeds"),
    (lambda: triangular_lattice_seeds(4, 3, 1.0), "n_rows"),
    (lambda: triangular_lattice_seeds(0, 4, 1.0), "n_cols"),
    (lambda: triangular_lattice_seeds(4, 4, -1.0), "spacing"),
    (lambda: crossings_for_l_over_lc(2.0), "l_over_lc"),
    (lambda: n_fibres_for(43.5, -1.0), "width_over_length"),
]


@pytest.mark.parametrize("call,field", CASES)
def test_bad_input(call, field):
    with pytest.raises(InputError, match=field) as ei:
        call()
    assert field in str(ei.value)


def test_float_integral_counts_accepted():
    assert mikado(50.0, 1.0, 4.0, seed=1).meta["n_fibres"] == 50
