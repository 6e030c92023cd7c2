"""Warp vector kernels for the matrix-free PCG: dots, CG updates, (block-)Jacobi.

Vectors are 1D arrays of the operator's dtype ``T`` (float32 or float64);
every scalar the iteration needs (r·z, p·Kp, r·r, the step count) lives in
float64 device arrays, so the loop runs without host synchronisation and the
same launches are valid inside a captured CUDA graph:

``it``      (1,) int32: the current CG step k (advanced by :data:`advance`).
``rz``      (maxiter + 1,) float64: r_kᵀ z_k.
``pap``     (maxiter + 1,) float64: p_kᵀ K p_k.
``rr``      (maxiter + 1,) float64: r_kᵀ r_k.
``flag``    (1,) int32: set to 1 on breakdown (p·Kp ≤ 0, non-finite, r·z < 0).

Dot products accumulate in float64 whatever ``T`` is: each of ``lanes``
threads sums a strided slice, then adds its partial sum atomically (lanes = 1
on the CPU backend, a few thousand on CUDA).
"""

from __future__ import annotations

from typing import Any

import warp as wp


@wp.kernel
def dot_into(
    a: wp.array(dtype=Any),
    b: wp.array(dtype=Any),
    n: wp.int32,
    lanes: wp.int32,
    it: wp.array(dtype=wp.int32),
    shift: wp.int32,
    out: wp.array(dtype=wp.float64),
):
    """out[it[0] + shift] += Σ a_i b_i (float64 accumulation; out zeroed beforehand)."""
    t = wp.tid()
    s = wp.float64(0.0)
    for i in range(t, n, lanes):
        s += wp.float64(a[i]) * wp.float64(b[i])
    wp.atomic_add(out, it[0] + shift, s)


@wp.kernel
def cg_step_xr(
    x: wp.array(dtype=Any),
    r: wp.array(dtype=Any),
    p: wp.array(dtype=Any),
    ap: wp.array(dtype=Any),
    it: wp.array(dtype=wp.int32),
    rz: wp.array(dtype=wp.float64),
    pap: wp.array(dtype=wp.float64),
    flag: wp.array(dtype=wp.int32),
):
    """α = r_kᵀz_k / p_kᵀKp_k; x += α p; r −= α Kp (α = 0 and flag on breakdown)."""
    i = wp.tid()
    k = it[0]
    d = pap[k]
    alpha = wp.float64(0.0)
    if d > wp.float64(0.0) and d < wp.float64(1.0e300) and rz[k] >= wp.float64(0.0):
        alpha = rz[k] / d
    elif i == 0:
        flag[0] = 1
    x[i] = x[i] + type(x[i])(alpha) * p[i]
    r[i] = r[i] - type(r[i])(alpha) * ap[i]


@wp.kernel
def cg_step_p(
    p: wp.array(dtype=Any),
    z: wp.array(dtype=Any),
    it: wp.array(dtype=wp.int32),
    rz: wp.array(dtype=wp.float64),
):
    """β = r_{k+1}ᵀz_{k+1} / r_kᵀz_k; p = z + β p."""
    i = wp.tid()
    k = it[0]
    beta = wp.float64(0.0)
    if rz[k] > wp.float64(0.0):
        beta = rz[k + 1] / rz[k]
    p[i] = z[i] + type(p[i])(beta) * p[i]


@wp.kernel
def advance(it: wp.array(dtype=wp.int32)):
    """k += 1 (one thread)."""
    it[0] = it[0] + 1


@wp.kernel
def copy_vec(src: wp.array(dtype=Any), dst: wp.array(dtype=Any)):
    i = wp.tid()
    dst[i] = src[i]


@wp.kernel
def jacobi_apply(dinv: wp.array(dtype=wp.float64), r: wp.array(dtype=Any), z: wp.array(dtype=Any)):
    """z = D⁻¹ r (inverse diagonal in float64)."""
    i = wp.tid()
    z[i] = type(z[i])(dinv[i] * wp.float64(r[i]))


@wp.kernel
def block3_apply(
    idx: wp.array2d(dtype=wp.int32),
    binv: wp.array3d(dtype=wp.float64),
    r: wp.array(dtype=Any),
    z: wp.array(dtype=Any),
):
    """z[idx[b]] = B_b⁻¹ r[idx[b]] for 3x3 blocks (idx = -1 pads a smaller block).

    Blocks partition the DOFs, so every z entry is written exactly once.
    """
    b = wp.tid()
    r0 = wp.float64(0.0)
    r1 = wp.float64(0.0)
    r2 = wp.float64(0.0)
    if idx[b, 0] >= 0:
        r0 = wp.float64(r[idx[b, 0]])
    if idx[b, 1] >= 0:
        r1 = wp.float64(r[idx[b, 1]])
    if idx[b, 2] >= 0:
        r2 = wp.float64(r[idx[b, 2]])
    for k in range(3):
        j = idx[b, k]
        if j >= 0:
            z[j] = type(z[j])(binv[b, k, 0] * r0 + binv[b, k, 1] * r1 + binv[b, k, 2] * r2)


def _register_overloads() -> None:
    i1 = wp.array(dtype=wp.int32)
    d1 = wp.array(dtype=wp.float64)
    for T in (wp.float32, wp.float64):
        a1 = wp.array(dtype=T)
        wp.overload(dot_into, {"a": a1, "b": a1, "n": wp.int32, "lanes": wp.int32, "it": i1, "shift": wp.int32, "out": d1})
        wp.overload(cg_step_xr, {"x": a1, "r": a1, "p": a1, "ap": a1, "it": i1, "rz": d1, "pap": d1, "flag": i1})
        wp.overload(cg_step_p, {"p": a1, "z": a1, "it": i1, "rz": d1})
        wp.overload(copy_vec, {"src": a1, "dst": a1})
        wp.overload(jacobi_apply, {"dinv": d1, "r": a1, "z": a1})
        wp.overload(
            block3_apply, {"idx": wp.array2d(dtype=wp.int32), "binv": wp.array3d(dtype=wp.float64), "r": a1, "z": a1}
        )


_register_overloads()
