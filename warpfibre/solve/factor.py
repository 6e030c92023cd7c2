"""Sparse Cholesky/LU factors of K as preconditioners of the matrix-free CG: the direct-solve engine.

Every direct solve in warpfibre is checked by the float64 Warp kernels of the
matrix-free operator. With a fresh factorisation of the assembled K the solve
is w₁ = K⁻¹f and one step of iterative refinement with the true residual
f − K·w₁ of the Warp kernels, whose size in energy certifies the answer; where
that check fails (and always with a factor of another point), the solve is the
float64 matrix-free CG (:mod:`.pcg`) preconditioned by the factor. Within a sweep (μ_i, κ_i, γ: same
sparsity pattern) the factor of an earlier point stays a good preconditioner:
:class:`FactorCache` reuses it while the extra CG steps cost less than a new
numeric factorisation, measured on the device at hand.

Backends (``method``):

``cudss``     NVIDIA cuDSS on the GPU, through nvmath-python (``pip install
              'warpfibre[cuda]'``): K assembled on the device by Warp kernels
              (:mod:`.assembly`), analysis (reordering + symbolic factorisation)
              once per pattern, numeric Cholesky per point, solves on the
              device. float64 by default.
``cholmod``   CHOLMOD (scikit-sparse, ``warpfibre[cholmod]``) on the host.
``pardiso``   MKL PARDISO (pypardiso, ``warpfibre[pardiso]``: pip wheels only) on the host.
``superlu``   SciPy SuperLU on the host (always available), in a geometric
              nested-dissection order.
``auto``      cuDSS on a CUDA device when installed, else CHOLMOD when installed, else
              SuperLU; the choice and its reason go into the solve's info. PARDISO is
              used only when asked for: its multithreaded factor changes in the last
              digits with MKL's thread count and from run to run, so serial, dask and
              resumed runs would no longer agree bit for bit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from ..errors import InputError, NetworkCannotBearShear
from .assembly import DevicePattern, pattern_key
from .preconditioners.base import Preconditioner

METHODS = ("auto", "cudss", "cholmod", "pardiso", "superlu")
CUDSS_INSTALL = "pip install 'warpfibre[cuda]' (nvmath-python, nvidia-cudss-cu12/-cu13 and CuPy)"
# "cudss": the library's own reordering (its default); "geometric": our nested dissection passed as a
# user permutation (no reordering in the analysis); "amd" / "nested_dissection": cuDSS's named algorithms
CUDSS_ORDERINGS = ("cudss", "geometric", "amd", "nested_dissection", "user")


def cudss_threading_lib() -> str | None:
    """Path of cuDSS's OpenMP threading layer (shipped in its wheel), or None.

    With it the host phases of the analysis (reordering, symbolic factorisation)
    run multithreaded; ``CUDSS_THREADING_LIB`` overrides the search.
    """
    import os
    import sys

    env = os.environ.get("CUDSS_THREADING_LIB")
    if env:
        return env if os.path.isfile(env) else None
    for base in sys.path:
        for sub in ("nvidia/cu13/lib", "nvidia/cu12/lib", "nvidia/cudss/lib"):
            path = os.path.join(base or ".", sub, "libcudss_mtlayer_gomp.so.0")
            if os.path.isfile(path):
                return path
    return None


def have_cudss() -> bool:
    """True when nvmath-python's cuDSS solver and CuPy import."""
    try:
        import cupy  # noqa: F401
        from nvmath.sparse.advanced import DirectSolver  # noqa: F401
    except Exception:
        return False
    return True


def choose_method(method: str, device: str) -> tuple[str, str]:
    """(backend, reason) for ``method`` on ``device`` (``auto`` resolved as the module doc says)."""
    from .direct import HAVE_CHOLMOD, HAVE_PARDISO

    if method not in METHODS:
        raise InputError(f"method={method!r}: the direct solver takes {', '.join(METHODS)}")
    on_cuda = wp.get_device(device).is_cuda
    if method == "cudss":
        if not on_cuda:
            raise InputError(f"method='cudss' needs a CUDA device, the operator is on {device!r}")
        if not have_cudss():
            raise ImportError(f"method='cudss': nvmath-python/cuDSS is not installed ({CUDSS_INSTALL})")
        return "cudss", "requested"
    if method == "cholmod" and not HAVE_CHOLMOD:
        raise ImportError("method='cholmod': scikit-sparse is not installed (pip install 'warpfibre[cholmod]')")
    if method == "pardiso" and not HAVE_PARDISO:
        raise ImportError("method='pardiso': pypardiso is not installed (pip install 'warpfibre[pardiso]')")
    if method != "auto":
        return method, "requested"
    host = "cholmod" if HAVE_CHOLMOD else "superlu"  # PARDISO only on request: see the module doc
    if on_cuda:
        if have_cudss():
            return "cudss", "CUDA device: cuDSS factors K on the GPU"
        return host, f"CUDA device but cuDSS is not installed ({CUDSS_INSTALL}): host {host}"
    if host == "superlu":
        return host, "CPU: SuperLU (install warpfibre[cholmod], or ask for method='pardiso', for a faster factor)"
    return host, f"CPU: {host} installed"


class Factor:
    """A numeric factorisation of K on one pattern; ``refactor(values)`` renews it, ``apply`` solves."""

    method = "none"
    on_device = True

    def refactor(self, values: wp.array) -> float:  # pragma: no cover - abstract
        """New numeric factor from (nnz,) float64 values on the pattern's device; returns seconds."""
        raise NotImplementedError

    def apply(self, r: wp.array, z: wp.array) -> None:  # pragma: no cover - abstract
        """z = K⁻¹ r (float64 Warp arrays of the operator's device)."""
        raise NotImplementedError


class HostFactor(Factor):
    """CHOLMOD, PARDISO or SuperLU-ND on the host; the symbolic analysis is kept for the pattern.

    K comes from SciPy's COO → CSC assembly of the (symmetrised) element matrices
    of the Warp element kernel: on the host that is faster than the device gather map.
    """

    on_device = False

    def __init__(self, method: str, coords: np.ndarray | None):
        from .direct import SymbolicCache

        self.method = self.requested = method
        self.coords = coords
        self.symbolic = SymbolicCache(max_entries=1)
        self._f = None
        self.k = None

    def refactor(self, k) -> float:
        """New numeric factor of the SciPy sparse K; returns seconds."""
        from .direct import factorize

        t0 = time.perf_counter()
        self.k = k
        self._f = factorize(k, self.requested, coords=self.coords, symbolic=self.symbolic)
        self.method = self._f.method
        return time.perf_counter() - t0

    def apply(self, r: wp.array, z: wp.array) -> None:
        from .preconditioners.base import to_device

        to_device(self._f.solve(r.numpy().astype(np.float64)), z)


def host_stiffness(op):
    """K (SciPy CSC) of the operator's model from its element kernel, each element matrix symmetrised."""
    from .direct import assemble_stiffness

    ke = op.element_matrices()
    return assemble_stiffness(op.model, 0.5 * (ke + ke.transpose(0, 2, 1)))


class CudssFactor(Factor):
    """cuDSS Cholesky of the device-assembled K (nvmath-python ``DirectSolver``, SPD).

    The solver is planned once (reordering + symbolic factorisation on the
    pattern); :meth:`refactor` copies new values into the matrix the plan was
    made for and factorises again. All calls run on the Warp stream of the
    device, so Warp launches and cuDSS phases are ordered without host syncs.
    precision ``float32`` stores and factors K in float32 (r and z are cast).
    """

    method = "cudss"

    def __init__(self, dpattern: DevicePattern, values: wp.array, precision: str = "float64",
                 ordering: str = "cudss", coords: np.ndarray | None = None, perm: np.ndarray | None = None,
                 factorize: bool = True):
        import cupy as cp
        import cupyx.scipy.sparse as csp
        from nvmath.sparse.advanced import (DirectSolver, DirectSolverMatrixType, DirectSolverMatrixViewType,
                                            DirectSolverOptions)

        if precision not in ("float64", "float32"):
            raise InputError(f"precision={precision!r}: cuDSS factors in 'float64' or 'float32'")
        if ordering not in CUDSS_ORDERINGS:
            raise InputError(f"ordering={ordering!r}: cuDSS orders by {', '.join(CUDSS_ORDERINGS)}")
        if ordering == "geometric" and coords is None:
            raise InputError("ordering='geometric' needs the DOF coordinates (coords)")
        if ordering == "user":
            perm = np.asarray(perm if perm is not None else [], dtype=np.int64)
            n = dpattern.pattern.n
            if perm.shape != (n,) or not np.array_equal(np.sort(perm), np.arange(n)):
                raise InputError(f"perm: ordering='user' needs a permutation of the {n} DOFs, got shape {perm.shape}")
        self.precision = precision
        self.ordering = ordering
        self.device = dpattern.device
        self.n = dpattern.pattern.n
        self._stream = wp.get_stream(self.device)
        self._ptr = self._stream.cuda_stream
        self._cp = cp
        dtype = np.float64 if precision == "float64" else np.float32
        t0 = time.perf_counter()
        with cp.cuda.ExternalStream(self._ptr):
            a = csp.csr_matrix((cp.asarray(values).astype(dtype), cp.asarray(dpattern.indices),
                                cp.asarray(dpattern.indptr)), shape=(self.n, self.n))
            self._a = a  # the plan refers to this matrix: new values are written into a.data
            self._b = cp.zeros(self.n, dtype=dtype)
        self.threading_lib = cudss_threading_lib()
        try:
            self._solver = self._make_solver(DirectSolver, DirectSolverOptions, DirectSolverMatrixType,
                                             DirectSolverMatrixViewType)
        except Exception:  # the threading layer did not load (no libgomp): single-threaded analysis
            if self.threading_lib is None:
                raise
            self.threading_lib = None
            self._solver = self._make_solver(DirectSolver, DirectSolverOptions, DirectSolverMatrixType,
                                             DirectSolverMatrixViewType)
        try:  # a solver that is not returned must be freed here: nothing else would release its device memory
            self._plan(dpattern, ordering, coords, perm)
            self.plan_seconds = time.perf_counter() - t0
            # factorize=False: the caller factorises (refactor) and keeps the plan even where that Cholesky fails
            self.factor_seconds = self.refactor(values, copy=False) if factorize else 0.0
        except BaseException:
            self.free()
            raise

    def _plan(self, dpattern: DevicePattern, ordering: str, coords, perm) -> None:
        """The analysis: the fill-reducing order (``ordering``) and the symbolic factorisation."""
        self.order_seconds = 0.0
        if ordering == "geometric":
            t = time.perf_counter()
            from .ordering import nested_dissection

            self._set_user_permutation(nested_dissection(np.asarray(coords),
                                                         dpattern.pattern.to_scipy(np.ones(dpattern.pattern.nnz))))
            self.order_seconds = time.perf_counter() - t
        elif ordering == "user":
            self._set_user_permutation(perm)
        elif ordering != "cudss":
            from nvmath.bindings import cudss

            self._solver.plan_config.reordering_algorithm = getattr(cudss.ReorderingAlg, ordering.upper())
        self._solver.plan(stream=self._ptr)
        wp.synchronize_device(self.device)

    def _make_solver(self, DirectSolver, DirectSolverOptions, MatrixType, ViewType):
        opts = DirectSolverOptions(sparse_system_type=MatrixType.SPD, sparse_system_view=ViewType.FULL,
                                   multithreading_lib=self.threading_lib)
        return DirectSolver(self._a, self._b, options=opts, stream=self._ptr)

    def _set_user_permutation(self, order: np.ndarray) -> None:
        """Give cuDSS the fill-reducing ``order`` (DOF indices, elimination order) instead of its own reordering."""
        from nvmath.bindings import cudss

        self._perm = np.ascontiguousarray(order, dtype=np.int32)  # cuDSS copies it; kept for inspection
        cudss.data_set(self._solver.handle, self._solver.data_ptr, cudss.DataParam.USER_PERM,
                       self._perm.ctypes.data, self._perm.nbytes)

    def permutation(self) -> np.ndarray:
        """(n,) int64 the elimination order of the analysis (cuDSS's own reordering, or the one given)."""
        return np.asarray(self._solver.plan_info.row_permutation, dtype=np.int64).copy()

    def refactor(self, values: wp.array, copy: bool = True) -> float:
        t0 = time.perf_counter()
        if copy:
            with self._cp.cuda.ExternalStream(self._ptr):
                self._a.data[...] = self._cp.asarray(values)
        self._solver.factorize(stream=self._ptr)
        wp.synchronize_device(self.device)
        status = int(getattr(self._solver.factorization_info, "info", 0) or 0)
        if status != 0 and self.precision == "float32":
            # measured on the paper-scale composites (docs/direct.md): float32 cannot hold the stiffness
            # contrast of a stiff inclusion, so its Cholesky breaks down; that says nothing about the network
            raise InputError(f"precision='float32': the float32 Cholesky factor of K broke down (cuDSS info = "
                             f"{status}): float32 cannot resolve this network's stiffness contrast; use the "
                             "float64 factor (the default)")
        if status != 0:
            raise NetworkCannotBearShear("mechanism", f"cuDSS Cholesky failed (info = {status}): K is not "
                                         "positive definite (zero-energy modes besides those pinned)")
        return time.perf_counter() - t0

    def perturbed_pivots(self) -> int | None:
        """Pivots the last factorisation replaced (cuDSS's pivot epsilon): > 0 means K was not numerically
        positive definite although the Cholesky reported success; None where cuDSS does not say."""
        n = getattr(self._solver.factorization_info, "npivots", None)
        try:
            return None if n is None else int(n)
        except (TypeError, ValueError):
            return None

    def apply(self, r: wp.array, z: wp.array) -> None:
        cp = self._cp
        with cp.cuda.ExternalStream(self._ptr):
            self._b[...] = cp.asarray(r)
            x = self._solver.solve(stream=self._ptr)
            cp.asarray(z)[...] = x

    def memory(self) -> dict:
        """cuDSS's estimates after analysis (bytes) and the factor's stored entries (``factor_nnz``)."""
        est = self._solver.plan_info.memory_estimates
        out = {"device_bytes_peak": int(est.peak_device_memory),
               "device_bytes_permanent": int(est.permanent_device_memory),
               "host_bytes_peak": int(est.peak_host_memory)}
        try:
            out["factor_nnz"] = int(self._solver.factorization_info.lu_nnz)
        except Exception:  # older cuDSS: the count is optional information
            pass
        return out

    def free(self) -> None:
        """Release the plan, the factor and the device matrix now rather than at garbage collection, and hand
        the unused blocks of CuPy's memory pool (where nvmath-python allocates cuDSS's buffers) back to the
        device: the next pattern of a study has other sizes, and a pool that keeps every freed block grows
        with each one (a study with 8 workers on one GPU ran out of device memory, cuDSS ALLOC_FAILED)."""
        if self._solver is not None:
            self._solver.free()
        self._solver = self._a = self._b = None
        self._cp.get_default_memory_pool().free_all_blocks()


class FactorPreconditioner(Preconditioner):
    """z = K₀⁻¹ r with K₀ the matrix of the last numeric factorisation (``kind = "factor"``)."""

    kind = "factor"

    def __init__(self, factor: Factor, n: int, setup_seconds: float, info: dict):
        super().__init__(n)
        self.factor = factor
        self.on_device = False  # cuDSS phases are not captured in CUDA graphs
        self.setup_seconds = setup_seconds
        self.info = dict(info)

    def apply(self, r: wp.array, z: wp.array) -> None:
        t0 = time.perf_counter()
        self.factor.apply(r, z)
        self.applications += 1
        self.apply_seconds += time.perf_counter() - t0


@dataclass
class _Entry:
    """One sparsity pattern's device pattern, factor and measured costs."""

    dpattern: DevicePattern | None  # None for host factors
    factor: Factor | None = None
    factor_seconds: float = np.inf
    step_seconds: float = 0.0
    last_extra_steps: int = 0
    stale: bool = False


@dataclass
class FactorCache:
    """Factors kept across the points of a sweep, one per sparsity pattern (the ``max_patterns`` latest).

    A realisation's base network and its composite have two patterns; a μ_i,
    κ_i or γ sweep keeps the composite's. For each pattern the plan (analysis)
    is made once. After each solve :meth:`record` learns the seconds of one CG
    step; before the next point, the numeric factor is renewed only when the
    steps the stale factor took beyond a fresh one's (``fresh_iterations``),
    times that cost, exceed the seconds of one numeric factorisation
    (``policy="measured"``). ``"always"`` re-factors every point, ``"never"``
    keeps the first factor of a pattern — except where a stale factor needs more than
    :data:`STALE_MAX_STEPS` CG steps: :func:`solve_factored` then re-factors that point.
    """

    policy: str = "measured"
    fresh_iterations: int = 2  # a fresh factor's refined solve: two factor solves (REFINEMENT_STEPS)
    max_patterns: int = 2
    counts: dict = field(default_factory=lambda: {"analyses": 0, "factorisations": 0, "reuses": 0})
    _entries: dict = field(default_factory=dict)
    _last: object = None
    _operator: object = None

    def operator(self, model, device: str):
        """The float64 :class:`~warpfibre.solve.operator.StiffnessOperator` of ``model`` on ``device``, sharing
        the device arrays of this sweep's previous operator where the model kept them (``with_model``)."""
        from .operator import StiffnessOperator

        last = self._operator
        if last is not None and last.device == device:
            op = last.with_model(model)
        else:
            op = StiffnessOperator(model, device=device)
        self._operator = op
        return op

    def __post_init__(self):
        if self.policy not in ("measured", "always", "never"):
            raise InputError(f"policy={self.policy!r}: must be 'measured', 'always' or 'never'")

    def entry(self, key, build) -> _Entry:
        """The entry of ``key`` (made by ``build()`` if absent; the least recently used is freed)."""
        e = self._entries.pop(key, None)
        if e is None:
            e = build()
            while len(self._entries) >= self.max_patterns:
                old = self._entries.pop(next(iter(self._entries)))
                if old.factor is not None and hasattr(old.factor, "free"):
                    old.factor.free()
        self._entries[key] = e
        self._last = e
        return e

    def free(self) -> None:
        """Free every kept factor now (a study does this when a realisation is done) and forget the operator.
        Every factor is freed even where one fails; the first failure is raised afterwards."""
        first = None
        while self._entries:
            e = self._entries.pop(next(iter(self._entries)))
            if e.factor is not None and hasattr(e.factor, "free"):
                try:
                    e.factor.free()
                except Exception as exc:  # noqa: BLE001 - the others are freed first
                    first = first or exc
        self._last = self._operator = None
        if first is not None:
            raise first

    def needs_refactor(self, e: _Entry) -> bool:
        if e.factor is None or self.policy == "always":
            return True
        if self.policy == "never":
            return False
        return e.last_extra_steps * e.step_seconds > e.factor_seconds

    def record(self, iterations: int, solve_seconds: float) -> None:
        """Learn from the solve that used the latest entry: seconds per CG step, extra steps of a stale factor."""
        e = self._last
        if e is None:
            return
        if iterations > 0:
            e.step_seconds = solve_seconds / iterations
        e.last_extra_steps = max(0, iterations - self.fresh_iterations) if e.stale else 0


def factor_preconditioner(op, method: str = "auto", cache: FactorCache | None = None,
                          precision: str = "float64", ordering: str = "cudss") -> FactorPreconditioner:
    """A :class:`FactorPreconditioner` for the operator's current K (pattern, values, factor).

    cache: a :class:`FactorCache` shared by the points of a sweep: the pattern and
    the plan are reused when the pattern is unchanged, and the numeric factor
    too while :meth:`FactorCache.needs_refactor` says so; the cache's :meth:`FactorCache.free` releases
    its factors. Without one the caller owns the returned preconditioner's factor (``P.factor.free()``
    releases a cuDSS factor's device memory, which nothing else does).
    precision: of the factor (``float32`` only with cuDSS; the CG stays float64).
    ordering: fill-reducing order of the cuDSS analysis (:data:`CUDSS_ORDERINGS`).
    """
    t0 = time.perf_counter()
    cache = cache if cache is not None else FactorCache(policy="always", max_patterns=1)
    backend, reason = choose_method(method, op.device)
    if precision != "float64" and backend != "cudss":
        raise InputError(f"precision={precision!r}: only the cuDSS factor can be float32")
    timings: dict[str, float] = {}

    on_host = backend != "cudss"

    def build():
        t = time.perf_counter()
        dp = None if on_host else DevicePattern.build(op.model, op.device)
        wp.synchronize_device(op.device)
        timings["pattern_seconds"] = time.perf_counter() - t
        return _Entry(dp)

    e = cache.entry((pattern_key(op.model), backend, op.device, precision, ordering), build)
    fresh = e.factor is None or cache.needs_refactor(e)
    values = None
    if fresh:  # a stale factor needs no new matrix: CG applies the new K through the Warp kernels
        t = time.perf_counter()
        if on_host:
            values = host_stiffness(op)
        else:
            geom64 = op.geom if op.precision == "float64" else wp.array(op.model.geom, dtype=wp.float64,
                                                                       device=op.device)
            values = e.dpattern.assemble(geom64)
            wp.synchronize_device(op.device)
        timings["assembly_seconds"] = time.perf_counter() - t
    if e.factor is None:
        if on_host:
            coords = op.model.dof_coordinates() if backend == "superlu" else None
            e.factor = HostFactor(backend, coords)
            timings["factor_seconds"] = e.factor.refactor(values)
        else:
            coords = op.model.dof_coordinates() if ordering == "geometric" else None
            e.factor = CudssFactor(e.dpattern, values, precision=precision, ordering=ordering, coords=coords)
            timings["analysis_seconds"] = e.factor.plan_seconds
            timings["ordering_seconds"] = e.factor.order_seconds
            timings["factor_seconds"] = e.factor.factor_seconds
        e.factor_seconds = timings["factor_seconds"]
        cache.counts["analyses"] += 1
        cache.counts["factorisations"] += 1
        e.stale = False
    elif fresh:
        timings["factor_seconds"] = e.factor_seconds = e.factor.refactor(values)
        cache.counts["factorisations"] += 1
        e.stale = False
    else:
        cache.counts["reuses"] += 1
        e.stale = True
    nnz = e.factor.k.nnz if on_host else e.dpattern.pattern.nnz
    info = {"backend": e.factor.method, "choice": reason, "fresh_factor": not e.stale, "nnz": nnz, **timings}
    return FactorPreconditioner(e.factor, op.n, time.perf_counter() - t0, info)


DIRECT_RTOL = 1e-8  # certified energy error of a direct solve (a fresh float64 factor's refined solve: ~1e-12)
# A stale factor is a preconditioner of another K: CG's energy-error estimate then looks further ahead, and a
# point that needs more than STALE_MAX_STEPS steps is re-factored and solved again. Measured (Mikado μ_i
# sweeps, factor_reuse="measured"): within one sweep a stale factor took <= 39 steps and agreed with a fresh
# one to 5e-9 in H; across κ_i sets it hit 200 steps, and once stopped after 157 steps 2e-4 off in H.
STALE_MAX_STEPS = 40
RESIDUAL_GROWTH_MAX = 10.0
# |α − 1| a fresh factor's refinement step may show (α the Π-minimising step along the correction): measured
# 7e-6, 1.1e-3 and 2e-7 on the tests' three hard cases (the largest at μ_i/μ = 1e6, κ_i/κ = 1e13)
STEP_TOLERANCE = 1e-2
REFINEMENT_STEPS = 2  # a refined fresh solve applies the factor twice: what FactorCache counts as two CG steps
STALE_DELAY = 5


def _refined_solve(op, P, gamma: float, rtol: float) -> tuple[np.ndarray, dict] | None:
    """(w, info) of a fresh factor's solve and one step of iterative refinement, checked; None where the check
    fails (the caller then runs CG).

    w₁ = K₀⁻¹f; r₁ = f − K w₁ by the Warp kernels (the true residual); z = K₀⁻¹r₁; w = w₁ + z. For a fresh
    factor K₀ = K up to rounding, so ½ r₁·z = ½‖w₁ − w*‖²_K = Π(w₁) − Π*: the energy error of w₁, an upper
    bound of w's. That holds where K₀ acts as K on the error; a K₀ that is stiffer (softer) than K in a mode
    that carries the error underestimates (overestimates) it, and then the step along z that minimises Π,
    α = r₁·z / zᵀKz (K z from the Warp kernels), is not 1 — in the dominant error directions α is the ratio
    of K₀ to K. Accepted when the error ≤ rtol · E (E of :class:`~warpfibre.solve.pcg.ShearEnergy`), |α − 1| ≤
    :data:`STEP_TOLERANCE`, and the refined residual is at most :data:`RESIDUAL_GROWTH_MAX` times r₁
    (rounding, not divergence). Two factor solves and three operator kernels, against the four solves of a
    three-step CG with its final check.
    """
    from .pcg import ShearEnergy

    t0 = time.perf_counter()
    f = op.load(gamma)
    x1 = op.zeros()
    P.apply(f, x1)
    r1 = op.residual(x1, gamma)
    z = op.zeros()
    P.apply(r1, z)
    kz = op.matvec(z, op.zeros())
    fh, x1h, r1h, zh, kzh = (a.numpy().astype(np.float64) for a in (f, x1, r1, z, kz))
    x = x1h + zh
    r = op.residual(op.asarray(x), gamma).numpy().astype(np.float64)
    err1 = 0.5 * float(r1h @ zh)
    zkz = float(zh @ kzh)
    alpha = 2.0 * err1 / zkz if zkz > 0 else np.inf  # the step along z that minimises Π: 1 where K₀ = K there
    pi = -0.5 * float(x @ (fh + r))
    eref = ShearEnergy.of(op, gamma)(pi)
    fnorm = float(np.linalg.norm(fh)) or 1.0
    rn1, rn = float(np.linalg.norm(r1h)), float(np.linalg.norm(r))
    # at the float64 floor the refined residual is rounding (measured: 1.4-2.3x r₁ on the hard cases) and Π moves
    # by its rounding; a refinement that diverges grows r by orders of magnitude
    ok = (np.isfinite(err1) and np.isfinite(pi) and -rtol * eref <= err1 <= rtol * eref
          and (err1 == 0.0 or abs(alpha - 1.0) <= STEP_TOLERANCE)
          and rn <= RESIDUAL_GROWTH_MAX * rn1 and np.all(np.isfinite(x)))
    if not ok:
        return None
    info = {"method": "refinement", "device": op.device, "precision": "float64", "status": "converged",
            "iterations": 1, "relative_residual": rn / fnorm, "energy_error_estimate": max(err1, 0.0) / eref,
            "energy_reference": eref, "potential": pi, "residual_history": [rn1 / fnorm, rn / fnorm],
            "rtol": rtol, "setup_seconds": P.setup_seconds, "solve_seconds": time.perf_counter() - t0,
            "refinement_steps": 1}
    return x, info


def _factored_cg(op, P, gamma: float, x0, rtol: float, maxiter: int, delay: int, stale: bool):
    """(w, info, steps) of the Warp CG preconditioned by the factor ``P``; (None, None, steps) where a stale
    factor ran out of its ``maxiter`` steps (the caller re-factors). A factor that breaks down (not positive
    definite, docs/direct.md) falls back to the matrix-free Schwarz PCG, and says so."""
    from ..errors import ConvergenceError
    from .options import PCGOptions
    from .pcg import PCG, solve_pcg, solve_shear

    try:
        w, info = solve_shear(PCG(op, P, maxiter=maxiter, check_every=1), gamma, x0,
                              rtol=rtol, delay=delay, restarts=1, accept_drift=True)
        return w, info.as_dict(), None
    except ConvergenceError as e:
        if stale and (e.history.get("status") == "maxiter" or "broke down" in str(e)):
            return None, None, int(e.history.get("iterations", maxiter) or maxiter)
        if e.history.get("status") == "maxiter" or "broke down" not in str(e):
            raise
        # the factor of the float64-assembled K is not positive definite where assembly rounding exceeds the
        # softest stiffness: fall back to the matrix-free Schwarz PCG
        w, info = solve_pcg(op, gamma, PCGOptions(rtol=rtol), x0=x0)
        info = info.as_dict()
        info["fallback"] = f"factor preconditioner broke down ({str(e)[:160]}); solved by PCG-{info['method']}"
        return w, info, None


def solve_factored(op, gamma: float, method: str = "auto", cache: FactorCache | None = None,
                   rtol: float = DIRECT_RTOL, x0: np.ndarray | None = None, maxiter: int | None = None,
                   precision: str = "float64", ordering: str = "cudss") -> tuple[np.ndarray, dict]:
    """The direct solve: K w = f(γ) by float64 matrix-free CG preconditioned by a factor of K.

    op: a float64 :class:`~warpfibre.solve.operator.StiffnessOperator`; method: see :data:`METHODS`;
    cache: a :class:`FactorCache` shared across a sweep (a stale factor is a preconditioner,
    and CG makes up the difference); rtol: relative energy error, as :func:`~warpfibre.solve.pcg.solve_pcg`;
    maxiter: CG steps (default 200: a factor of a neighbouring point needs tens).
    Without ``cache`` the factor is this solve's own and is freed before it returns (a cuDSS factor holds
    device memory that nothing else releases).
    Returns (w, info); ``info["factor"]`` has the backend, its choice and the seconds of each phase.
    """
    if op.precision != "float64":
        raise InputError(f"precision={op.precision!r}: the direct solve runs its CG in float64")
    if cache is None:
        own = FactorCache(policy="always", max_patterns=1)
        try:
            return solve_factored(op, gamma, method, own, rtol, x0, maxiter, precision, ordering)
        finally:
            try:
                own.free()
            except Exception as exc:  # noqa: BLE001 - the solve's own result or error is what the caller gets
                import warnings

                warnings.warn(f"freeing the solve's factor failed: {type(exc).__name__}: {exc}", RuntimeWarning,
                              stacklevel=2)
    P = factor_preconditioner(op, method, cache, precision=precision, ordering=ordering)
    stale = not P.info["fresh_factor"]
    refined = None
    if not stale and getattr(P.factor, "precision", "float64") == "float64":
        # a fresh float64 factor: its solve plus one refinement step, checked by the Warp kernels' residual
        refined = _refined_solve(op, P, gamma, rtol)
    if refined is not None:
        w, info = refined
        steps, step_time = REFINEMENT_STEPS, P.apply_seconds  # the factor solves: what a CG step costs most
    else:  # CG; a stale factor (an earlier point's) gets at most STALE_MAX_STEPS and a longer look-ahead
        w, info, stale_steps = _factored_cg(op, P, gamma, x0, rtol, min(STALE_MAX_STEPS, maxiter or STALE_MAX_STEPS)
                                            if stale else (maxiter or 200), STALE_DELAY if stale else 2, stale)
        if w is None:  # the stale factor ran out of steps or broke down: a fresh factor on the kept plan, again
            policy, cache.policy = cache.policy, "always"
            try:
                P = factor_preconditioner(op, method, cache, precision=precision, ordering=ordering)
            finally:
                cache.policy = policy
            w, info, _ = _factored_cg(op, P, gamma, x0, rtol, maxiter or 200, 2, False)
            info["stale_factor_retry"] = (f"the stale factor did not converge in {stale_steps} CG steps (limit "
                                          f"{STALE_MAX_STEPS}): re-factored and solved again")
            info["stale_iterations"] = stale_steps
        steps, step_time = info["iterations"], info["solve_seconds"]
    cache.record(steps, step_time)
    info["iterations"] += info.get("stale_iterations", 0)  # every CG step this point cost
    info["method"] = f"direct-{P.info['backend']}"
    info["factor"] = P.info
    info["factor_seconds"] = P.info.get("factor_seconds", 0.0)
    info["setup_seconds"] = P.setup_seconds
    return w, info


__all__ = ["solve_factored", "DIRECT_RTOL", "FactorCache", "FactorPreconditioner", "CudssFactor", "HostFactor", "factor_preconditioner",
           "choose_method", "have_cudss", "METHODS"]
