"""Geometric nested-dissection ordering of the DOFs for sparse factorisation.

SuperLU's built-in orderings (minimum degree on AᵀA or A + Aᵀ) produce a lot
of fill on 2D networks of ~10⁵ nodes. Networks come with coordinates, so a nested dissection is cheap to build from
geometry: split the DOFs at the median of the longer extent, take as
separator the DOFs on one side that couple to the other (the stiffness graph
decides, so x-periodic wrap-around couplings are separated too), recurse on
both halves and number each separator after its halves (docs/references.md [14]).
What the ordering saves at paper scale: BENCHMARKS.md §5 ("The direct solve").
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def nested_dissection(coords: np.ndarray, graph: sp.spmatrix, leaf: int = 64) -> np.ndarray:
    """Permutation (n,) ordering DOFs by recursive coordinate bisection.

    coords: (n, 2) position of each DOF (its node); graph: (n, n) sparse matrix
    whose pattern is the coupling graph (e.g. K); leaf: block size at which the
    recursion stops. Separators are numbered after the parts they separate.
    """
    n = coords.shape[0]
    adj = sp.csr_matrix(graph)
    on_right = np.zeros(n, dtype=bool)
    pieces: list[np.ndarray] = []
    stack: list[tuple[np.ndarray, bool]] = [(np.arange(n), False)]
    # iterative post-order: (idx, expanded) — a separator is emitted after its halves
    while stack:
        idx, expanded = stack.pop()
        if expanded or idx.size <= leaf:
            pieces.append(idx)
            continue
        pts = coords[idx]
        axis = int(np.argmax(pts.max(axis=0) - pts.min(axis=0)))
        left = pts[:, axis] <= np.median(pts[:, axis])
        if left.all() or not left.any():  # coincident coordinates: cannot split further
            pieces.append(idx)
            continue
        lo, hi = idx[left], idx[~left]
        on_right[hi] = True
        sub = adj[lo]
        rows = np.repeat(np.arange(lo.size), np.diff(sub.indptr))
        cross = np.zeros(lo.size, dtype=bool)
        cross[rows[on_right[sub.indices]]] = True
        on_right[hi] = False
        # pushed in reverse: left part first, then right, then the separator
        stack.append((lo[cross], True))
        stack.append((hi, False))
        stack.append((lo[~cross], False))
    order = np.concatenate(pieces)
    assert order.size == n
    return order
