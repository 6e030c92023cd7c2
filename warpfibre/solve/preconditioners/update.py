"""Reuse a two-level Schwarz preconditioner across a stiffness sweep of one realisation.

A μ_i or κ_i sweep changes K only in the rows of the inclusion's DOFs; the
network, the boxes, the patches and the coarse basis Φ stay valid. Reusing
the preconditioner unchanged costs iterations (measured, 12k-DOF Voronoi
composite, l_b/l_c = 1e-3, κ_i/κ = 1e11, built at μ_i/μ = 1e3: 104 → 609
iterations at μ_i/μ = 1e-6), because the patches and the coarse matrix still
hold the old inclusion. :func:`updated_schwarz` therefore re-factorises only
the patches that hold a changed DOF and forms the coarse matrix ΦᵀK_newΦ with
the old Φ (its harmonic extension, the expensive part of the setup, is
kept). Every other patch factor is shared with the original.

    P0 = build_preconditioner(op0, "schwarz", k=k0)
    P1 = updated_schwarz(P0, k0, k1)      # K changed in the inclusion only

The result is again symmetric positive definite (exact patch solves and an
exact coarse solve of the new K), so PCG stays correct whatever changed; how
much the old Φ costs in iterations is what the sweep benchmark measures.
"""

from __future__ import annotations

import copy
import time

import numpy as np
import scipy.sparse as sp

from ...errors import InputError
from .schwarz import Schwarz, _factor


def changed_dofs(k_old: sp.spmatrix, k_new: sp.spmatrix, rtol: float = 0.0) -> np.ndarray:
    """Indices of the DOFs whose row of K changed (|ΔK_ij| > rtol·max|K_old|), sorted."""
    if k_old.shape != k_new.shape:
        raise InputError(f"k_new: shape {k_new.shape} differs from the preconditioner's {k_old.shape} "
                         "(a sweep that changes the network needs a new preconditioner)")
    d = sp.csr_matrix(k_new - k_old)
    d.eliminate_zeros()
    if rtol > 0:
        d.data[np.abs(d.data) <= rtol * abs(k_old).max()] = 0.0
        d.eliminate_zeros()
    return np.flatnonzero(np.diff(d.indptr) > 0)


def updated_schwarz(P: Schwarz, k_old: sp.spmatrix, k_new: sp.spmatrix) -> Schwarz:
    """A copy of host Schwarz ``P`` (built on ``k_old``) that preconditions ``k_new``.

    Patches containing a changed DOF are re-factorised, the coarse matrix is
    re-formed and re-factorised on the kept Φ; the rest is shared. The copy
    records ``setup_seconds`` of the update and ``info["update"]``.
    """
    if not isinstance(P, Schwarz) or not P.factor_patches:
        raise InputError(f"preconditioner {getattr(P, 'kind', type(P).__name__)!r}: updated_schwarz takes a host "
                         "'schwarz' preconditioner")
    t0 = time.perf_counter()
    k_new = sp.csr_matrix(k_new)
    changed = changed_dofs(sp.csr_matrix(k_old), k_new)
    mark = np.zeros(P.n, dtype=bool)
    mark[changed] = True
    Q = copy.copy(P)
    Q.patch_solves = list(P.patch_solves)
    refactored = 0
    for i, pd in enumerate(P.patches):
        if mark[pd].any():
            Q.patch_solves[i] = _factor(k_new[pd][:, pd], f"patch {i} of the updated K")
            refactored += 1
    if P.phi is not None and changed.size:
        kc = (P.phi.T @ k_new @ P.phi).tocsc()
        Q.kc = 0.5 * (kc + kc.T)
        Q.coarse_solve = _factor(Q.kc, "updated coarse matrix")
    Q.setup_seconds = time.perf_counter() - t0
    Q.applications, Q.apply_seconds = 0, 0.0
    Q.info = dict(P.info)
    Q.info["update"] = (f"{changed.size} changed DOFs; {refactored} of {len(P.patches)} patches re-factorised; "
                        f"coarse re-formed on the kept basis ({Q.setup_seconds:.3g} s)")
    return Q
