"""Nonaffinity of a displacement field: nodal |U - U_aff| and the angular measure <dtheta^2(r)>.

Conventions (docs/model.md §4, §5):

* ``displacement`` is the solver's (n_nodes, 3) total displacement
  (u_x, u_y, theta), affine part included; only (u_x, u_y) is used here.
* The affine field of simple shear is U_aff = (gamma y, 0) at the node's
  reference position. Under clamped walls it matches the walls exactly
  (bottom 0, top gamma*height). Under Lees-Edwards conditions the image of
  node j across the y boundary moves by an extra gamma*height in x, which is
  exactly the affine field of the image point: the nonaffine part
  U - U_aff is therefore periodic, and defined up to a rigid translation
  (removed here by subtracting its mean).
* Angular nonaffinity (Head, Levine & MacKintosh 2003, docs/references.md [2]): for a pair of nodes
  with reference separation r (minimum image in x; in y too for
  Lees-Edwards), theta_aff = atan2(r_y, r_x + gamma r_y) and theta the angle
  of the deformed separation. dtheta = theta - theta_aff wrapped to (-pi, pi]
  is computed as the signed angle between the affinely deformed separation a
  and the actual one d = a + (w_j - w_i), w = U - U_aff: an affine field gives
  dtheta = 0 exactly, in floating point too, and periodic images need no
  special case. Gamma(r) = <dtheta^2>/gamma^2 per |r| bin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from ._common import (
    check_displacement,
    check_gamma,
    minimum_image,
    node_selection,
    periodic_flags,
    resolve_boundary,
    wrap,
)

__all__ = [
    "AngularNonaffinity",
    "angular_nonaffinity",
    "nonaffine_displacement",
    "nonaffine_vectors",
]


def nonaffine_vectors(net, displacement, gamma, boundary: str | None = None) -> np.ndarray:
    """(n_nodes, 2) nonaffine displacement U - U_aff, U_aff = (gamma y, 0).

    ``boundary``: ``"walls"`` or ``"lees_edwards"`` (``None``: inferred from
    ``net.periodic``: periodic in y means Lees-Edwards). For Lees-Edwards the
    mean (rigid) translation is subtracted, since the solution is only defined
    up to one.
    """
    g = check_gamma(gamma)
    bc = resolve_boundary(net, boundary)
    u = check_displacement(net, displacement)
    w = u.copy()
    w[:, 0] -= g * net.nodes[:, 1]
    if bc == "lees_edwards" and net.n_nodes:
        w -= w.mean(axis=0)
    return w


def nonaffine_displacement(net, displacement, gamma, boundary: str | None = None) -> np.ndarray:
    """(n_nodes,) |U - U_aff| / (|gamma| W_y) at every node (seed Fig. 3).

    See :func:`nonaffine_vectors` for U_aff and the Lees-Edwards translation.
    """
    w = nonaffine_vectors(net, displacement, gamma, boundary)
    return np.hypot(w[:, 0], w[:, 1]) / (abs(float(gamma)) * float(net.height))


@dataclass(frozen=True)
class AngularNonaffinity:
    """Gamma(r) = <dtheta^2>/gamma^2 binned by pair distance |r|.

    ``r_edges`` (n_bins + 1,), ``r_centres`` (bin midpoints), ``r_mean`` (mean
    |r| of the pairs in each bin), ``gamma_r``, ``stderr`` (std/sqrt(count) of
    dtheta^2/gamma^2: pairs sharing nodes are correlated, so this is a lower
    bound on the true error; average realisations for a real error bar),
    ``counts`` (pairs per bin). Bins without pairs hold NaN (stderr NaN below 2
    pairs). ``method`` is ``"exhaustive"`` or ``"sampled"``; ``n_pairs`` the
    number of pairs used.
    """

    r_edges: np.ndarray
    r_centres: np.ndarray
    r_mean: np.ndarray
    gamma_r: np.ndarray
    stderr: np.ndarray
    counts: np.ndarray
    method: str
    n_pairs: int


def angular_nonaffinity(
    net,
    displacement,
    gamma,
    r_bins,
    n_pairs: int | None = None,
    seed=None,
    nodes=None,
    *,
    boundary: str | None = None,
    max_pairs: int = 50_000_000,
    per_bin: bool = False,
) -> AngularNonaffinity:
    """Angular nonaffinity Gamma(r) = <(theta - theta_aff)^2>/gamma^2 (seed Fig. 2).

    r_bins: increasing bin edges of |r| (pairs with r_bins[0] <= |r| < r_bins[-1]
    and |r| > 0 count). n_pairs: ``None`` for every pair within r_bins[-1]
    (cKDTree, periodic box where applicable; refused above ``max_pairs``
    expected pairs), or the number of pairs to draw uniformly at random (with
    replacement) among all pairs with r_bins[0] <= |r| < r_bins[-1] (exact
    uniform cell-list rejection sampler, so every bin gets an unbiased mean and
    all n_pairs land in a bin). per_bin: with n_pairs, draw n_pairs in *each*
    bin instead (stratified: uniform within every bin, so small-r bins of log
    spaced edges are as well sampled as large ones; a bin without any pair
    stays empty). seed: for the
    sampler. nodes: optional subset (index array or boolean mask), e.g.
    ``net.wall == 0`` to exclude wall nodes. boundary: as in
    :func:`nonaffine_vectors`.
    """
    g = check_gamma(gamma)
    bc = resolve_boundary(net, boundary)
    edges = np.asarray(r_bins, dtype=np.float64).ravel()
    if edges.size < 2 or np.any(~np.isfinite(edges)) or np.any(np.diff(edges) <= 0) or edges[0] < 0:
        raise InputError(f"r_bins must be >= 2 finite, strictly increasing, non-negative edges, got {r_bins!r}")
    r_max = float(edges[-1])
    sel = node_selection(net, nodes)
    if sel.size < 2:
        raise InputError(f"need at least 2 nodes for pairs, got {sel.size}")
    w = nonaffine_vectors(net, displacement, g, bc)[sel]
    periodic = periodic_flags(net, bc)
    box = net.box
    X = wrap(net.nodes[sel], box, periodic)

    if n_pairs is None:
        method = "exhaustive"
        area = _extent_area(X, box, periodic)
        expected = 0.5 * sel.size * (sel.size - 1) * min(1.0, np.pi * r_max**2 / area)
        if expected > max_pairs:
            raise InputError(
                f"about {expected:.3g} pairs within r_max={r_max:g} (> max_pairs={max_pairs}); "
                "pass n_pairs to sample pairs at random"
            )
        boxsize = [box[k] if periodic[k] else 0.0 for k in range(2)]
        tree = cKDTree(X, boxsize=boxsize if any(periodic) else None)
        pairs = tree.query_pairs(r_max, output_type="ndarray")
        i, j = pairs[:, 0], pairs[:, 1]
    else:
        method = "sampled"
        n_pairs = int(n_pairs)
        if n_pairs < 1:
            raise InputError(f"n_pairs must be a positive integer, got {n_pairs}")
        rng = np.random.default_rng(seed)
        if per_bin:
            ij = [_sample_pairs(X, box, periodic, float(edges[k]), float(edges[k + 1]), n_pairs, rng,
                                allow_short=True) for k in range(edges.size - 1)]
            i = np.concatenate([p[0] for p in ij])
            j = np.concatenate([p[1] for p in ij])
        else:
            i, j = _sample_pairs(X, box, periodic, float(edges[0]), r_max, n_pairs, rng)

    r = minimum_image(X[j] - X[i], box, periodic)
    dist = np.hypot(r[:, 0], r[:, 1])
    a = np.column_stack([r[:, 0] + g * r[:, 1], r[:, 1]])
    d = a + (w[j] - w[i])
    dtheta = np.arctan2(a[:, 0] * d[:, 1] - a[:, 1] * d[:, 0], a[:, 0] * d[:, 0] + a[:, 1] * d[:, 1])
    value = (dtheta / g) ** 2

    nb = edges.size - 1
    b = np.searchsorted(edges, dist, side="right") - 1
    ok = (b >= 0) & (b < nb) & (dist > 0.0)
    b, value, dist = b[ok], value[ok], dist[ok]
    counts = np.bincount(b, minlength=nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(b, weights=value, minlength=nb) / counts
        r_mean = np.bincount(b, weights=dist, minlength=nb) / counts
        ss = np.bincount(b, weights=(value - mean[b]) ** 2, minlength=nb)
        std = np.sqrt(ss / (counts - 1))
        stderr = np.where(counts >= 2, std / np.sqrt(counts), np.nan)
    return AngularNonaffinity(
        r_edges=edges,
        r_centres=0.5 * (edges[1:] + edges[:-1]),
        r_mean=r_mean,
        gamma_r=mean,
        stderr=stderr,
        counts=counts,
        method=method,
        n_pairs=int(ok.sum()),
    )


# ----------------------------------------------------------------- internals
def _extent_area(X, box, periodic) -> float:
    span = [box[k] if periodic[k] else max(np.ptp(X[:, k]), 1e-300) for k in range(2)]
    return float(span[0] * span[1])


def _sample_pairs(X, box, periodic, r_min, r_max, n_pairs, rng, max_rounds: int = 200, allow_short=False):
    """Ordered node pairs (i, j), i != j, max(r_min, 0) < |r| < r_max (r_min inclusive when > 0), uniform over them.

    Cell list with cells no smaller than r_max, so every partner of i lies in
    the 3x3 block around i's cell, each reachable by exactly one offset. Draw
    i uniformly, an offset uniformly, j uniformly within the target cell, and
    accept with probability N_cell/N_max: every ordered pair is then drawn with
    the same probability 1/(n * n_offsets * N_max) before the distance test.
    """
    n = X.shape[0]
    ncell, lo, size, offs = [], [], [], []
    for k in range(2):
        if periodic[k]:
            lo_k, span = 0.0, float(box[k])
        else:
            lo_k, span = float(X[:, k].min()), float(np.ptp(X[:, k]))
        nc = int(min(np.floor(span / r_max), 2.0 * np.sqrt(n) + 1)) if span > 0 else 1  # cells >= r_max
        if nc < 3 and (periodic[k] or nc <= 1):
            nc = 1  # a periodic 2-cell ring would reach one cell by two offsets
        nc = max(nc, 1)
        ncell.append(nc)
        lo.append(lo_k)
        size.append(span / nc if span > 0 else 1.0)
        offs.append(np.array([0]) if nc == 1 else np.array([-1, 0, 1]))
    cxy = [np.clip(np.floor((X[:, k] - lo[k]) / size[k]).astype(np.int64), 0, ncell[k] - 1) for k in range(2)]
    cell = cxy[0] * ncell[1] + cxy[1]
    order = np.argsort(cell, kind="stable")
    counts = np.bincount(cell, minlength=ncell[0] * ncell[1])
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    nmax = counts.max()
    ox, oy = np.meshgrid(offs[0], offs[1], indexing="ij")
    ox, oy = ox.ravel(), oy.ravel()

    out_i, out_j, got, drawn = [], [], 0, 0
    batch = max(4 * n_pairs, 1024)
    for _ in range(max_rounds):
        batch = int(min(batch, 20_000_000))
        i = rng.integers(0, n, batch)
        o = rng.integers(0, ox.size, batch)
        tx, ty = cxy[0][i] + ox[o], cxy[1][i] + oy[o]
        valid = np.ones(batch, dtype=bool)
        for k, t in ((0, tx), (1, ty)):
            if periodic[k]:
                t %= ncell[k]
            else:
                valid &= (t >= 0) & (t < ncell[k])
        tcell = np.where(valid, tx * ncell[1] + ty, 0)
        nt = np.where(valid, counts[tcell], 0)
        valid &= rng.random(batch) * nmax < nt
        slot = np.minimum((rng.random(batch) * nt).astype(np.int64), np.maximum(nt - 1, 0))
        j = order[np.minimum(starts[tcell] + slot, n - 1)]  # clamped where nt == 0 (rejected)
        valid &= i != j
        r = minimum_image(X[j] - X[i], box, periodic)
        d = np.hypot(r[:, 0], r[:, 1])
        valid &= (d < r_max) & (d > 0.0) & (d >= r_min)
        out_i.append(i[valid])
        out_j.append(j[valid])
        got += int(valid.sum())
        drawn += batch
        if got >= n_pairs or (got == 0 and drawn >= 20_000_000):
            break
        rate = max(valid.mean(), 1.0 / batch)
        batch = int(1.2 * (n_pairs - got) / rate) + 1024
    if not out_i or got == 0:
        out_i, out_j = [np.zeros(0, dtype=np.int64)], [np.zeros(0, dtype=np.int64)]
    if got < n_pairs and not allow_short:
        raise InputError(
            f"could only sample {got} of {n_pairs} pairs with {r_min:g} <= |r| < {r_max:g}: too few such pairs"
        )
    return np.concatenate(out_i)[:n_pairs], np.concatenate(out_j)[:n_pairs]
