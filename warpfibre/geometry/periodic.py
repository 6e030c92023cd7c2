"""Periodic box arithmetic: the one place for wrap / minimum-image / image shifts.

Every geometry module goes through these functions; nothing else in the
package re-implements minimum-image arithmetic.

Conventions: ``box`` is ``(width, height)``; ``periodic`` is ``(bool, bool)``.
A segment from node ``i`` to node ``j`` with integer image shift ``n`` has the
vector ``nodes[j] + n * box - nodes[i]``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "as_box",
    "wrap",
    "minimum_image",
    "image_shift",
    "segment_vectors",
]


def as_box(box) -> np.ndarray:
    """(2,) float64 box lengths."""
    b = np.asarray(box, dtype=np.float64).reshape(2)
    return b


def _pmask(periodic) -> np.ndarray:
    return np.asarray(periodic, dtype=bool).reshape(2)


def wrap(points: np.ndarray, box, periodic=(True, True)) -> np.ndarray:
    """Wrap points into ``[0, box)`` along the periodic directions.

    Guaranteed to return values strictly below the box length (the case
    ``x mod W == W`` that floating point can produce for tiny negative ``x``
    is mapped to 0). Non-periodic coordinates are returned unchanged.
    """
    b = as_box(box)
    pm = _pmask(periodic)
    p = np.array(points, dtype=np.float64, copy=True)
    for ax in range(2):
        if pm[ax]:
            v = np.mod(p[..., ax], b[ax])
            v[v >= b[ax]] = 0.0
            p[..., ax] = v
    return p


def minimum_image(d: np.ndarray, box, periodic=(True, True)) -> np.ndarray:
    """Minimum-image version of difference vectors ``d`` (shape (..., 2))."""
    b = as_box(box)
    pm = _pmask(periodic)
    d = np.array(d, dtype=np.float64, copy=True)
    for ax in range(2):
        if pm[ax]:
            d[..., ax] -= b[ax] * np.rint(d[..., ax] / b[ax])
    return d


def image_shift(start: np.ndarray, vector: np.ndarray, end: np.ndarray, box, periodic=(True, True)) -> np.ndarray:
    """Integer image ``n`` (int8, shape (..., 2)) with ``end + n*box == start + vector``.

    ``start`` and ``end`` are (wrapped) node positions and ``vector`` the true
    (unwrapped) segment vector from start to end. Non-periodic directions get 0.
    """
    b = as_box(box)
    pm = _pmask(periodic)
    r = (np.asarray(start, dtype=np.float64) + np.asarray(vector, dtype=np.float64) - np.asarray(end, dtype=np.float64)) / b
    n = np.rint(r)
    n[..., ~pm] = 0
    return n.astype(np.int8)


def segment_vectors(nodes: np.ndarray, segments: np.ndarray, image: np.ndarray, box) -> np.ndarray:
    """(n_seg, 2) vectors ``nodes[j] + image*box - nodes[i]``."""
    b = as_box(box)
    return nodes[segments[:, 1]] + image * b - nodes[segments[:, 0]]
