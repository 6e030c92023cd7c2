"""Mikado networks: N straight fibres of length L, cross-linked at every crossing.

Midpoints are uniform in the ``width`` x ``height`` box, orientations uniform
in [0, pi); the network is fully periodic. Candidate pairs come from a
periodic ``scipy.spatial.cKDTree`` on the midpoints with radius L (two fibres
of length L can only cross if their midpoints are within L), so the cost
scales with the number of crossings. Fibres must be shorter than half the
smaller box side; then a pair crosses at most once, through the nearest
image.

Segments join consecutive crossings along each fibre (the dangling ends
beyond the first/last crossing are dropped), then non-wall nodes of
coordination 1 are removed iteratively (:func:`.cleanup.prune_dangling`).

Two definitions of the mean segment length are in use (docs/model.md §7.4):
``l_c`` = mean length of the segments that remain after pruning (the seed's,
reported by :func:`warpfibre.geometry.network_stats`), and ``L / nu`` with
``nu`` the mean number of crossings per fibre (Head et al., docs/references.md [2]).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq
from scipy.spatial import cKDTree

from ..errors import InputError
from . import periodic as pbc
from ..checks import positive_float, positive_int, seed_value
from .cleanup import prune_dangling
from .network import BASE, INTERIOR, Network

__all__ = ["mikado", "expected_l_over_lc", "crossings_for_l_over_lc", "n_fibres_for"]


def expected_l_over_lc(nu: float) -> float:
    """L / l_c after dangling-end removal for ``nu`` crossings per fibre (docs/model.md §7.4)."""
    e = np.exp(-nu)
    return float(nu * (nu - 1.0 + e) / (nu - 2.0 + (nu + 2.0) * e))


def crossings_for_l_over_lc(l_over_lc: float) -> float:
    """Mean crossings per fibre nu giving the target L / l_c (inverse of :func:`expected_l_over_lc`)."""
    t = positive_float("l_over_lc", l_over_lc)
    if t <= 3.0 + 1e-9:
        raise InputError(f"l_over_lc: must exceed 3 (the nu -> 0 limit), got {l_over_lc!r}")
    return float(brentq(lambda nu: expected_l_over_lc(nu) - t, 1e-3, 10.0 * t + 10.0, xtol=1e-13))


def n_fibres_for(l_over_lc: float, width_over_length: float, aspect: float = 1.0) -> int:
    """Number of fibres giving L/l_c in a box ``width = width_over_length * L``, ``height = aspect * width``.

    Uses Buffon (docs/references.md [7]): nu = 2 rho L / pi with rho = N L / (W H).
    """
    nu = crossings_for_l_over_lc(l_over_lc)
    wl = positive_float("width_over_length", width_over_length)
    a = positive_float("aspect", aspect)
    return int(round(nu * np.pi * wl * wl * a / 2.0))


def mikado(
    n_fibres: int,
    length: float,
    width: float,
    height: float | None = None,
    seed: int | None = None,
) -> Network:
    """A periodic Mikado network of ``n_fibres`` fibres of ``length`` in a ``width`` x ``height`` box.

    ``height`` defaults to ``width``. ``seed`` seeds ``numpy.random.default_rng``.
    ``fibre`` holds the generating fibre id of each segment; ``image`` the
    integer shift of node j relative to node i. ``meta`` holds n_fibres,
    length, seed, the line density rho = N L / (W H), the crossings per fibre
    before pruning (``crossings_per_fibre``), Buffon's prediction
    ``2 rho L / pi`` and the segment count before pruning.

    Raises :class:`~warpfibre.errors.InputError` for non-integer or
    non-positive ``n_fibres``, non-positive or non-finite sizes, and
    ``length >= min(width, height) / 2``.
    """
    n = positive_int("n_fibres", n_fibres)
    L = positive_float("length", length)
    W = positive_float("width", width)
    H = W if height is None else positive_float("height", height)
    seed = seed_value("seed", seed)
    if L >= 0.5 * min(W, H):
        raise InputError(
            f"length: must be < min(width, height)/2 = {0.5 * min(W, H)!r} so that fibres cross at most once "
            f"through the periodic images, got length={L!r}"
        )
    box = np.array([W, H])
    rng = np.random.default_rng(seed)
    mid = pbc.wrap(rng.uniform(0.0, 1.0, size=(n, 2)) * box, box)
    theta = rng.uniform(0.0, np.pi, size=n)
    t = np.stack([np.cos(theta), np.sin(theta)], axis=1)

    tree = cKDTree(mid, boxsize=box)
    pairs = tree.query_pairs(r=L, output_type="ndarray")
    if pairs.size == 0:
        pairs = np.zeros((0, 2), dtype=np.int64)
    a, b = pairs[:, 0], pairs[:, 1]
    d = pbc.minimum_image(mid[b] - mid[a], box)
    ta, tb = t[a], t[b]
    cross = ta[:, 0] * tb[:, 1] - ta[:, 1] * tb[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (d[:, 0] * tb[:, 1] - d[:, 1] * tb[:, 0]) / cross
        u = (d[:, 0] * ta[:, 1] - d[:, 1] * ta[:, 0]) / cross
    h = 0.5 * L
    ok = (np.abs(cross) > 1e-14) & (np.abs(s) <= h) & (np.abs(u) <= h)
    a, b, s, u = a[ok], b[ok], s[ok], u[ok]
    nx = a.size
    p = pbc.wrap(mid[a] + s[:, None] * ta[ok], box)

    # entries (fibre, position along fibre, node) for both fibres of each crossing
    fib = np.concatenate([a, b])
    pos = np.concatenate([s, u])
    node = np.concatenate([np.arange(nx), np.arange(nx)])
    order = np.lexsort((pos, fib))
    fib, pos, node = fib[order], pos[order], node[order]
    same = fib[1:] == fib[:-1]
    i = node[:-1][same]
    j = node[1:][same]
    f = fib[:-1][same]
    vec = (pos[1:] - pos[:-1])[same][:, None] * t[f]
    image = pbc.image_shift(p[i], vec, p[j], box)
    segments = np.stack([i, j], axis=1).astype(np.int64)
    m0 = segments.shape[0]
    rho = n * L / (W * H)
    meta = {
        "generator": "mikado",
        "n_fibres": n,
        "length": L,
        "width": W,
        "height": H,
        "seed": seed,
        "rho": rho,
        "crossings_per_fibre": 2.0 * nx / n,
        "crossings_per_fibre_buffon": 2.0 * rho * L / np.pi,
        "n_crossings": int(nx),
        "n_segments_before_pruning": int(m0),
    }
    net = Network(
        nodes=p,
        segments=segments,
        image=image,
        family=np.full(m0, BASE, dtype=np.int8),
        fibre=f.astype(np.int64),
        wall=np.full(nx, INTERIOR, dtype=np.int8),
        width=W,
        height=H,
        periodic=(True, True),
        kind="mikado",
        meta=meta,
    )
    return prune_dangling(net)
