"""Periodic Voronoi networks (and the regular honeycomb).

M seeds (uniform, or given) are tiled 3 x 3, ``scipy.spatial.Voronoi`` is
computed for the tiled set, and the ridges belonging to central-tile cells
are kept, each periodic edge once. Its Voronoi vertices, wrapped into the
box, are the nodes (welded cross-links, coordination 3); its edges are the
segments, with integer image shifts; every edge is its own fibre. qhull
vertices closer than ``1e-9 * sqrt(area / M)`` are merged (so there are no
zero-length edges, e.g. for degenerate seed sets such as a square lattice).

A triangular lattice of seeds (:func:`triangular_lattice_seeds`) gives the
exact regular honeycomb with edge ``spacing / sqrt(3)``.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Voronoi, cKDTree

from ..errors import InputError
from . import periodic as pbc
from ..checks import positive_float, positive_int, seed_value
from .network import BASE, INTERIOR, Network

__all__ = ["voronoi", "triangular_lattice_seeds"]


_OFF = np.array([(dx, dy) for dy in (-1, 0, 1) for dx in (-1, 0, 1)], dtype=np.float64)


def _tiled_ridges(pts: np.ndarray, box: np.ndarray, margin: float):
    """Voronoi of the seeds plus their periodic copies within ``margin`` of the box (3x3 tiling, clipped).

    With ``margin`` equal to the box size this is the plain 3 x 3 tiling.
    Returns the diagram, the kept ridges' point pairs and vertex pairs (each periodic edge once) and whether the tiling was complete.
    """
    M = pts.shape[0]
    full = margin >= box.min()
    tiles, ids, coords = [], [], []
    for t, o in enumerate(_OFF):
        q = pts + o * box
        if full or t == 4:
            sel = np.arange(M)
        else:
            sel = np.flatnonzero(
                (q[:, 0] >= -margin) & (q[:, 0] <= box[0] + margin) & (q[:, 1] >= -margin) & (q[:, 1] <= box[1] + margin)
            )
        tiles.append(np.full(sel.size, t))
        ids.append(sel)
        coords.append(q[sel])
    tile = np.concatenate(tiles)
    sid = np.concatenate(ids)
    vor = Voronoi(np.concatenate(coords))
    rp = vor.ridge_points
    rv = np.asarray(vor.ridge_vertices, dtype=np.int64)
    tp, sp_ = tile[rp[:, 0]], sid[rp[:, 0]]
    tq, sq = tile[rp[:, 1]], sid[rp[:, 1]]
    c = 4
    # each periodic edge once: the ridge whose endpoint with the smaller seed id is in the central tile
    keep = ((tp == c) & (sp_ < sq)) | ((tq == c) & (sq < sp_))
    # a seed adjacent to its own image (tiny M): the ridge with a "positive" shift of the other copy
    selfp = (sp_ == sq) & ((tp == c) | (tq == c))
    if np.any(selfp):
        other = np.where(tp == c, tq, tp)
        sh = _OFF[other]
        pos = (sh[:, 1] > 0) | ((sh[:, 1] == 0) & (sh[:, 0] > 0))
        keep |= selfp & pos
    rv = rv[keep]
    if np.any(rv < 0):
        if not full:
            return _tiled_ridges(pts, box, float(box.min()))
        raise InputError(
            f"n_seeds: too few seeds ({M}) for a periodic Voronoi diagram from a 3x3 tiling (unbounded central cell)"
        )
    return vor, rp[keep], rv, full


def triangular_lattice_seeds(n_cols: int, n_rows: int, spacing: float = 1.0) -> tuple[np.ndarray, float, float]:
    """Seeds of a triangular lattice and the periodic box that fits it.

    Returns ``(seeds, width, height)`` with ``width = n_cols * spacing``,
    ``height = n_rows * spacing * sqrt(3)/2`` (so height/width =
    (rows/cols)·sqrt(3)/2); ``n_rows`` must be even for periodicity. The
    lattice is offset by (spacing/4, spacing·sqrt(3)/8) so that no seed or
    Voronoi vertex lies on the box boundary. Its Voronoi diagram is the
    regular honeycomb with edge ``spacing / sqrt(3)``.
    """
    nc = positive_int("n_cols", n_cols)
    nr = positive_int("n_rows", n_rows, minimum=2)
    if nr % 2:
        raise InputError(f"n_rows: must be even for a periodic triangular lattice, got {n_rows!r}")
    a = positive_float("spacing", spacing)
    dy = a * np.sqrt(3.0) / 2.0
    jj, ii = np.meshgrid(np.arange(nr), np.arange(nc), indexing="ij")
    x = (ii + 0.5 * (jj % 2)) * a + 0.25 * a
    y = jj * dy + 0.25 * dy
    seeds = np.stack([x.ravel(), y.ravel()], axis=1)
    return seeds, nc * a, nr * dy


def voronoi(
    n_seeds: int | None = None,
    width: float = 1.0,
    height: float | None = None,
    seed: int | None = None,
    seeds: np.ndarray | None = None,
) -> Network:
    """A periodic Voronoi network of ``n_seeds`` uniform seeds (or the given ``seeds``) in a box.

    ``height`` defaults to ``width``; ``seed`` seeds ``numpy.random.default_rng``;
    ``seeds`` is an (M, 2) array of seed positions (wrapped into the box);
    give either ``n_seeds`` or ``seeds``. ``meta`` records n_seeds, seed,
    the seed density lambda = M / area and the number of merged vertices.
    """
    W = positive_float("width", width)
    H = W if height is None else positive_float("height", height)
    box = np.array([W, H])
    seed = seed_value("seed", seed)
    if seeds is None:
        if n_seeds is None:
            raise InputError("n_seeds: give n_seeds or seeds, got n_seeds=None and seeds=None")
        M = positive_int("n_seeds", n_seeds, minimum=3)
        rng = np.random.default_rng(seed)
        pts = pbc.wrap(rng.uniform(0.0, 1.0, size=(M, 2)) * box, box)
    else:
        arr = np.asarray(seeds)
        if arr.dtype.kind not in "iuf" or arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 3:
            raise InputError(f"seeds: must be a real (M, 2) array with M >= 3, got shape {arr.shape} dtype {arr.dtype}")
        if not np.all(np.isfinite(arr)):
            raise InputError("seeds: contains NaN or inf")
        if n_seeds is not None and int(n_seeds) != arr.shape[0]:
            raise InputError(f"n_seeds: {n_seeds!r} does not match seeds.shape[0] = {arr.shape[0]}")
        pts = pbc.wrap(arr.astype(np.float64), box)
        M = pts.shape[0]
    spacing = np.sqrt(W * H / M)
    margin = min(6.0 * spacing, W, H)
    while True:
        vor, rpk, rv, full = _tiled_ridges(pts, box, margin)
        # exactness check: each kept vertex's empty circle must lie inside the tiled region
        X = vor.vertices[rv]  # (k, 2, 2)
        gen = vor.points[rpk[:, 0]]
        R = np.linalg.norm(X[:, 0, :] - gen, axis=1)
        R2 = np.linalg.norm(X[:, 1, :] - gen, axis=1)
        lo = np.minimum(X[:, 0, :] - R[:, None], X[:, 1, :] - R2[:, None]).min(axis=0)
        hi = np.maximum(X[:, 0, :] + R[:, None], X[:, 1, :] + R2[:, None]).max(axis=0)
        if full or (np.all(lo >= -margin) and np.all(hi <= box + margin)):
            break
        margin = min(2.0 * margin, W, H)
    X1 = vor.vertices[rv[:, 0]]
    X2 = vor.vertices[rv[:, 1]]
    # canonical periodic vertices: wrap and merge within tolerance
    used, inv = np.unique(rv.ravel(), return_inverse=True)
    P = pbc.wrap(vor.vertices[used], box)
    tol = 1e-9 * np.sqrt(W * H / M)
    tree = cKDTree(P, boxsize=box)
    pr = tree.query_pairs(r=tol, output_type="ndarray")
    nu = P.shape[0]
    g = coo_matrix((np.ones(len(pr)), (pr[:, 0], pr[:, 1])) if len(pr) else ([], ([], [])), shape=(nu, nu))
    ncl, lab = connected_components(g, directed=False)
    rep = np.zeros(ncl, dtype=np.int64)
    rep[lab[::-1]] = np.arange(nu)[::-1]
    nodes = P[rep]
    e = lab[inv.reshape(-1, 2)]
    vec = X2 - X1
    img = pbc.image_shift(nodes[e[:, 0]], vec, nodes[e[:, 1]], box)
    # drop zero-length edges (merged vertices)
    lens = np.hypot(*pbc.segment_vectors(nodes, e, img, box).T)
    good = lens > tol
    e, img = e[good], img[good]
    # drop duplicates (either orientation) that merging may create
    flip = e[:, 0] > e[:, 1]
    key = np.where(flip[:, None], e[:, ::-1], e)
    kimg = np.where(flip[:, None], -img, img)
    _, first = np.unique(np.concatenate([key, kimg.astype(np.int64)], axis=1), axis=0, return_index=True)
    first = np.sort(first)
    e, img = e[first], img[first]
    m = e.shape[0]
    n_merged = int(nu - ncl)
    meta = {
        "generator": "voronoi",
        "n_seeds": int(M),
        "seed": seed,
        "width": W,
        "height": H,
        "seed_density": M / (W * H),
        "n_merged_vertices": n_merged,
        "from_given_seeds": seeds is not None,
    }
    return Network(
        nodes=nodes,
        segments=e.astype(np.int64),
        image=img,
        family=np.full(m, BASE, dtype=np.int8),
        fibre=np.arange(m, dtype=np.int64),
        wall=np.full(nodes.shape[0], INTERIOR, dtype=np.int8),
        width=W,
        height=H,
        periodic=(True, True),
        kind="voronoi",
        meta=meta,
    )
