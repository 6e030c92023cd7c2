"""Newton–Krylov minimisation of the co-rotational network's energy at one load level.

At a fixed shear strain γ (and, optionally, dead nodal loads γ·P) the
equilibrium x minimises Π(x) = E(x; γ) − γ Pᵀx over the free DOFs. Each Newton
iteration solves K_T δ = −g (g = ∂Π/∂x) with the project's matrix-free PCG
(:class:`~warpfibre.solve.pcg.PCG`) on the tangent kernels, then takes a step
along δ chosen by a backtracking (Armijo) line search on Π.

* **Inner tolerance** (inexact Newton): PCG stops at a relative energy-norm error
  ½‖δ − δ*‖²_K ≤ η² · ½ gᵀM⁻¹g, with η² = min(ρ, 10⁻⁴/ρ) clipped to
  [``inner_rtol_min``, ``inner_rtol_max``], ρ = ½λ̃²/E (λ̃² = gᵀM⁻¹g the preconditioned
  Newton decrement, E the elastic energy): tight near the minimum, which keeps the
  outer convergence quadratic, and when the correction is far larger than the energy
  itself (a poor predictor), loose in between.
* **Preconditioner**: a sparse factor of K_T, assembled from the per-segment
  tangent matrices of the Warp kernel (:class:`TangentFactorCache`). It is kept
  across Newton iterations and load steps and refreshed when the extra CG steps
  it costs exceed the time of one factorisation (``policy="measured"``), when CG
  breaks down with it, or every iteration (``"always"``).
* **Indefinite tangents**: away from a stable equilibrium K_T can have negative
  eigenvalues (compressed, buckling fibres). The factor's inertia (SuperLU: the
  signs of the pivots of its symmetric LDLᵀ-like factorisation; CHOLMOD /
  PARDISO: success or failure of Cholesky) detects it, and the step is then
  taken with K_T + σD (D = |diag K_T|, σ raised ×4 from ``shift_start``, or from a
  tenth of the last successful shift, until the shifted matrix is positive
  definite): a Levenberg–Marquardt step, still a descent direction, so the line
  search can proceed.
* **Stopping rule** (energy, as the linear solves): the Newton decrement λ² = −gᵀδ
  estimates twice the energy distance to the minimum; the iteration stops when
  ½λ² ≤ ``rtol`` · max(E, ½λ₀²) (λ₀ the first decrement of the load step: the
  scale of the correction when E → 0, e.g. when unloading to γ = 0), after taking
  that last step: a full one, or any accepted one where a fresh factor of the
  tangent needed no shift (positive definite).

Failure (no convergence in ``max_iterations``, line search exhausted, non-finite
values, no positive definite shift) raises :class:`NewtonFailure`, which the
load-stepping driver (:mod:`warpfibre.solve.nonlinear`) answers by cutting the step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..checks import positive_float, positive_int
from ..errors import ConvergenceError, InputError, NetworkCannotBearShear
from .corotational import CorotationalOperator, TangentOperator
from .preconditioners.base import Preconditioner, to_device

FACTOR_METHODS = ("auto", "superlu", "cholmod", "pardiso", "cudss")
POLICIES = ("measured", "always")
SHIFT_GROWTH = 4.0  # factor between the shifts σ tried for an indefinite tangent
SINGULAR_PIVOT = 1e-14  # |pivot| / |diagonal entry| below which K_T counts as singular (as check_mechanism)


@dataclass(frozen=True)
class NewtonOptions:
    """How each load level is solved (dimensionless tolerances; see the module doc).

    rtol: Newton stops at ½λ² ≤ rtol·max(E, ½λ₀²) (relative energy distance to the minimum).
    max_iterations: Newton iterations per load level before it counts as failed.
    inner_rtol_min, inner_rtol_max: bounds of the inner PCG's relative energy tolerance η².
    inner_maxiter: PCG steps per inner solve.
    method: the sparse factor of K_T (``auto``: CHOLMOD when installed, else SuperLU in a
    nested-dissection order; ``pardiso`` on request).
    policy: ``measured`` (refresh the factor when its extra CG steps cost more than a
    factorisation) or ``always`` (a fresh factor every iteration: plain Newton with direct solves).
    armijo: sufficient-decrease constant of the line search; max_backtracks: its trial steps.
    shift_start, shift_max: the range of σ tried for an indefinite K_T (relative to |diag K_T|).
    """

    rtol: float = 1e-12
    max_iterations: int = 25
    inner_rtol_min: float = 1e-14
    inner_rtol_max: float = 1e-2
    inner_maxiter: int = 300
    method: str = "auto"
    policy: str = "measured"
    armijo: float = 1e-4
    max_backtracks: int = 30
    shift_start: float = 1e-8
    shift_max: float = 1e4

    def __post_init__(self) -> None:
        def put(name, value):
            object.__setattr__(self, name, value)

        for name in ("rtol", "inner_rtol_min", "inner_rtol_max", "shift_start", "shift_max"):
            put(name, positive_float(name, getattr(self, name)))
        for name in ("max_iterations", "inner_maxiter", "max_backtracks"):
            put(name, positive_int(name, getattr(self, name)))
        if self.inner_rtol_min > self.inner_rtol_max:
            raise InputError(f"inner_rtol_min={self.inner_rtol_min!r} exceeds inner_rtol_max={self.inner_rtol_max!r}")
        if self.shift_max < self.shift_start:
            raise InputError(f"shift_max={self.shift_max!r} is below shift_start={self.shift_start!r}")
        if self.method not in FACTOR_METHODS:
            raise InputError(f"method={self.method!r}: must be one of {', '.join(FACTOR_METHODS)}")
        if self.policy not in POLICIES:
            raise InputError(f"policy={self.policy!r}: must be one of {', '.join(POLICIES)}")
        put("armijo", positive_float("armijo", self.armijo))
        if self.armijo >= 0.5:
            raise InputError(f"armijo={self.armijo!r}: must be below 0.5")


def _cuda_with_cudss(device: str) -> bool:
    """True on a CUDA device with nvmath-python's cuDSS installed."""
    if not str(device).startswith("cuda"):
        return False
    from .factor import have_cudss

    return have_cudss()


class NewtonFailure(Exception):
    """One load level did not converge (``reason`` in words, ``history`` per iteration)."""

    def __init__(self, reason: str, history: list[dict]):
        super().__init__(reason)
        self.reason = reason
        self.history = history


# ---------------------------------------------------------------------------------------------- the factor
class TangentFactor:
    """A sparse factorisation of an assembled (symmetric) K_T, with its inertia where the backend gives it.

    ``superlu``: SciPy SuperLU in symmetric mode with diagonal pivots (an LDLᵀ-like
    factorisation), in a geometric nested-dissection order computed once for the
    pattern; the number of negative pivots is K_T's number of negative eigenvalues.
    ``cholmod`` / ``pardiso``: Cholesky (through :func:`warpfibre.solve.direct.factorize`);
    failure means "not positive definite". ``cudss``: cuDSS Cholesky on the GPU of K_T assembled there
    (:meth:`factor_tangent`: the segment tangents gathered into the CSR pattern of K, planned once per
    pattern), failure likewise; ``auto`` picks it on a CUDA device with cuDSS installed, else CHOLMOD
    when installed, else SuperLU.
    """

    def __init__(self, model, method: str = "auto", device: str = "cpu"):
        from .direct import HAVE_CHOLMOD, SymbolicCache

        self.model = model
        self.device = device
        if method == "auto":
            method = "cudss" if _cuda_with_cudss(device) else ("cholmod" if HAVE_CHOLMOD else "superlu")
        if method == "cudss" and not _cuda_with_cudss(device):
            raise InputError(f"method='cudss': needs a CUDA device with nvmath-python/cuDSS installed, got {device!r}")
        self.method = method
        self._pattern = None  # cudss: the device pattern of K_T (that of K) and its planned factor
        self._cudss = None
        self._perm = None
        self._symbolic = SymbolicCache(max_entries=1)
        self._solve = None
        self.seconds = 0.0
        self.negative_pivots: int | None = None  # None: unknown (Cholesky backends)
        self.positive_definite = False

    def factor(self, k: sp.spmatrix) -> None:
        """Factorise K (n x n, symmetric); sets ``positive_definite`` and ``negative_pivots``.

        A singular K (a zero pivot, or SuperLU's pivot at round-off of its diagonal entry: ratio ≤
    :data:`SINGULAR_PIVOT`) leaves no factor (``positive_definite`` False, ``negative_pivots`` None).
        """
        t0 = time.perf_counter()
        self._solve = None
        self._lu = None
        self.negative_pivots = None
        self.positive_definite = False
        if self.method == "superlu":
            self._factor_superlu(sp.csc_matrix(k))
        else:
            from .direct import factorize

            try:
                f = factorize(k, self.method, symbolic=self._symbolic)
            except NetworkCannotBearShear:
                pass  # Cholesky failed: not positive definite
            else:
                self._solve = f.solve
                self.positive_definite = True
                self.negative_pivots = 0
        self.seconds = time.perf_counter() - t0

    def factor_tangent(self, T: TangentOperator) -> None:
        """``cudss``: factorise K_T (+ σD, T's shift) assembled on T's device; sets ``positive_definite``."""
        import warp as wp

        from .assembly import DevicePattern
        from .factor import CudssFactor

        t0 = time.perf_counter()
        self._solve = None
        self.negative_pivots = None
        self.positive_definite = False
        if self._pattern is None:
            self._pattern = DevicePattern.build(self.model, T.device)
        ke = wp.zeros((T.m, 6, 6), dtype=wp.float64, device=T.device)
        wp.launch(T.kernels.tangent_matrices, dim=(T.m, 6), inputs=[T.base.geom, T.state, ke], device=T.device)
        values = self._pattern.gather(ke)
        if T.sigma:
            self._pattern.add_diagonal(values, T.sigma, T._diag)  # T's device copy of the shift's D
        if self._cudss is None:  # the analysis: once per pattern, again after a failed Cholesky
            self._cudss = CudssFactor(self._pattern, values, factorize=False)
            t0 = time.perf_counter()  # what a factorisation costs is measured without the analysis
        try:
            self._cudss.refactor(values)
        except NetworkCannotBearShear:  # the Cholesky failed: not positive definite
            pass
        else:
            if not self._cudss.perturbed_pivots():  # a replaced pivot: not numerically positive definite
                self.positive_definite = True
                self.negative_pivots = 0
                self._solve = self._cudss_solve
        if not self.positive_definite:
            # the next factorisation (of K_T + σD) starts from a new cuDSS solver: what cuDSS reports of a
            # failed factorisation is not known to be reset by the next one on the same plan, and a report
            # left over would refuse every shift (a paper-scale Voronoi path stopped so at γ ≈ 0.21 on an
            # H100, "no shift σ <= 1e4", where K_T + 1e4·|diag K_T| is diagonally dominant)
            self._cudss.free()
            self._cudss = None
        self.seconds = time.perf_counter() - t0

    def free(self) -> None:
        """Release the device factor (cudss) now; a no-op for the host backends."""
        if self._cudss is not None:
            self._cudss.free()
            self._cudss = None

    def _cudss_solve(self, b: np.ndarray) -> np.ndarray:
        import warp as wp

        r = wp.array(np.asarray(b, dtype=np.float64), dtype=wp.float64, device=self.device)
        z = wp.zeros_like(r)
        self._cudss.apply(r, z)
        return z.numpy()

    def _factor_superlu(self, kc: sp.csc_matrix) -> None:
        from .ordering import nested_dissection

        if self._perm is None:
            self._perm = nested_dissection(self.model.dof_coordinates(), kc)
        perm = self._perm
        kp = kc[perm][:, perm].tocsc()
        try:
            lu = spla.splu(kp, permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        except RuntimeError:  # an exactly zero pivot: singular
            return
        d = lu.U.diagonal()
        if np.any(np.abs(d) <= SINGULAR_PIVOT * np.abs(kp.diagonal())):
            return  # a pivot at round-off of its own diagonal entry: numerically singular (a zero-energy mode)
        symmetric = np.array_equal(lu.perm_r, lu.perm_c)
        self.negative_pivots = int(np.sum(d < 0)) if symmetric else None
        self.positive_definite = bool(symmetric and np.all(d > 0))
        self._lu = (lu, d / np.abs(kp.diagonal())) if symmetric and not self.positive_definite else None

        def solve(b: np.ndarray) -> np.ndarray:
            out = np.empty_like(b, dtype=np.float64)
            out[perm] = lu.solve(np.asarray(b, dtype=np.float64)[perm])
            return out

        self._solve = solve

    def negative_curvature(self) -> np.ndarray | None:
        """A direction y with yᵀKy < 0 from the last factor, if it was indefinite (SuperLU only), else None.

        With PKPᵀ = L D Lᵀ (SuperLU in symmetric mode, U = D Lᵀ), y = Pᵀ L⁻ᵀ e_j gives yᵀKy = d_j: j is
        the most negative pivot relative to its diagonal entry.
        """
        if getattr(self, "_lu", None) is None:
            return None
        lu, rel = self._lu
        j = int(np.argmin(rel))
        e = np.zeros(rel.size)
        e[j] = 1.0
        y = spla.spsolve_triangular(sp.csr_matrix(lu.L.T), e, lower=False, unit_diagonal=True)
        out = np.empty_like(y)
        out[self._perm] = y
        return out

    @property
    def ready(self) -> bool:
        return self._solve is not None

    def solve(self, b: np.ndarray) -> np.ndarray:
        return np.asarray(self._solve(b), dtype=np.float64)


class TangentPreconditioner(Preconditioner):
    """z = K₀⁻¹ r with K₀ the last factorised tangent (host solve; r, z are Warp arrays)."""

    kind = "tangent-factor"
    on_device = False

    def __init__(self, factor: TangentFactor, n: int):
        super().__init__(n)
        self.factor = factor
        self.setup_seconds = factor.seconds

    def apply(self, r, z) -> None:
        t0 = time.perf_counter()
        device_factor = getattr(self.factor, "_cudss", None) if self.factor.method == "cudss" else None
        if device_factor is not None:  # cuDSS: r and z stay on the device
            device_factor.apply(r, z)
        else:
            to_device(self.factor.solve(r.numpy().astype(np.float64)), z)
        self.applications += 1
        self.apply_seconds += time.perf_counter() - t0


@dataclass
class TangentFactorCache:
    """The factor of K_T that preconditions the inner PCG, kept across Newton iterations and load steps.

    ``refactor(T)`` factorises the tangent ``T`` (assembled from its per-segment
    matrices, each symmetrised; with its shift σD if it has one). After every
    solve :meth:`record` learns the seconds per CG step; :meth:`stale_costs_more`
    then says whether the CG steps a stale factor needs beyond a fresh one's
    (``fresh_iterations``, measured) cost more than one factorisation.
    counts: factorisations, reuses, shifted factorisations.
    """

    model: object
    method: str = "auto"
    policy: str = "measured"
    counts: dict = field(default_factory=lambda: {"factorisations": 0, "reuses": 0, "shifted": 0})
    fresh_iterations: int = 3
    step_seconds: float = 0.0
    extra_iterations: int = 0
    factor: TangentFactor | None = None
    sigma: float = 0.0  # the shift of the matrix the factor was made of
    last_shift: float = 0.0  # the shift of the last successful solve (0: none was needed)
    fresh: bool = False  # the factor is of the current tangent
    device: str = "cpu"  # where the tangents live (``auto`` picks cuDSS on a CUDA device)

    def __post_init__(self):
        self.factor = TangentFactor(self.model, self.method, self.device)

    def refactor(self, T: TangentOperator) -> TangentFactor:
        """Factorise T's K_T (+ σD, T's shift if it has one); returns the factor (check ``positive_definite``)."""
        from .direct import assemble_stiffness

        if T.sigma:
            self.counts["shifted"] += 1
        if self.factor.method == "cudss":
            self.factor.factor_tangent(T)
        else:
            ke = T.element_matrices()
            k = assemble_stiffness(self.model, 0.5 * (ke + ke.transpose(0, 2, 1)))
            if T.sigma:
                k = k + sp.diags(T.sigma * T.shift_diag, format="csc")
            self.factor.factor(k)
        self.counts["factorisations"] += 1
        self.sigma = T.sigma
        self.fresh = True
        self.extra_iterations = 0
        return self.factor

    def stale_costs_more(self) -> bool:
        if self.policy == "always" or not self.factor.ready:
            return True
        return self.extra_iterations * self.step_seconds > self.factor.seconds

    def record(self, iterations: int, seconds: float, fresh: bool) -> None:
        if iterations > 0:
            self.step_seconds = seconds / iterations
        if fresh:
            self.fresh_iterations = max(1, iterations)
            self.extra_iterations = 0
        else:
            self.counts["reuses"] += 1
            self.extra_iterations = max(0, iterations - self.fresh_iterations)

    def free(self) -> None:
        """Release the tangent factor's device memory (a path does this when it ends)."""
        self.factor.free()

    def preconditioner(self) -> TangentPreconditioner:
        return TangentPreconditioner(self.factor, self.model.n_dof)


def tangent_diagonal(T: TangentOperator) -> np.ndarray:
    """|diag K_T| over free DOFs (the shift's scaling), floored at 1e-12 of its largest entry."""
    ke = T.element_matrices()
    sd = T.model.dofs.segment_dofs
    d = np.zeros(T.n)
    for k in range(6):
        ok = sd[:, k] >= 0
        np.add.at(d, sd[ok, k], ke[ok, k, k])
    d = np.abs(d)
    return np.maximum(d, 1e-12 * (d.max() if d.size else 1.0))


# ------------------------------------------------------------------------------------------ inner solves
def solve_tangent(T: TangentOperator, rhs: np.ndarray, cache: TangentFactorCache, options: NewtonOptions,
                  rtol: float, x0: np.ndarray | None = None, allow_shift: bool = True,
                  fresh: bool = False) -> tuple[np.ndarray, dict]:
    """Solve K_T δ = rhs by PCG preconditioned by the cached factor of K_T; returns (δ, info).

    rtol: PCG's relative energy tolerance (against ½ rhsᵀM⁻¹rhs). fresh: factorise T first.
    If K_T is not positive definite (the factor's inertia, or CG breakdown with a fresh factor) and
    ``allow_shift``, the solve is of K_T + σD with the first σ of the sequence (see the module doc)
    that is positive definite (σ ≤ shift_max); without ``allow_shift`` :class:`NewtonFailure` is raised instead.
    info: iterations, fresh_factor, sigma, negative_pivots (of the last fresh unshifted factor, or None).
    """
    from .pcg import PCG

    T.set_shift(0.0, None)
    if x0 is not None and not np.all(np.isfinite(x0)):
        x0 = None
    info = {"iterations": 0, "fresh_factor": False, "sigma": 0.0, "negative_pivots": None, "factorisations": 0}
    sigma = 0.0
    diag = None
    refreshed = False
    if fresh or cache.stale_costs_more() or cache.sigma != 0.0:
        cache.refactor(T)
        refreshed = True
        info["factorisations"] += 1
        info["negative_pivots"] = cache.factor.negative_pivots
    while True:
        indefinite = refreshed and not cache.factor.positive_definite
        if not indefinite:
            P = cache.preconditioner()
            T.rhs = rhs
            z = cache.factor.solve(rhs)
            lam2 = float(rhs @ z)
            if np.isfinite(lam2) and lam2 > 0:
                t0 = time.perf_counter()
                pcg = PCG(T, P, maxiter=options.inner_maxiter, check_every=1)
                try:
                    d, pinfo = pcg.solve(rhs, x0, rtol=rtol, energy_reference=0.5 * lam2, delay=2, restarts=1,
                                         accept_drift=True)
                    pinfo = pinfo.as_dict()
                except ConvergenceError as e:
                    pinfo = {"iterations": int(e.history.get("iterations", 0)), "status": "failed"}
                    info["pcg_error"] = str(e)[:300]
                    d = _accept_breakdown(pcg, T, rhs, cache.factor, rtol * 0.5 * lam2) if "broke down" in str(e) \
                        else None
                cache.record(pinfo["iterations"], time.perf_counter() - t0, fresh=refreshed)
                info["iterations"] += pinfo["iterations"]
                if d is not None and np.all(np.isfinite(d)):
                    info.update(fresh_factor=refreshed, sigma=sigma, pcg_status=pinfo.get("status"))
                    cache.last_shift = sigma
                    return d, info
            elif lam2 == 0.0 and not np.any(rhs):
                info.update(fresh_factor=refreshed, sigma=sigma)
                return np.zeros_like(rhs), info
            if not refreshed:  # a stale factor failed: try a fresh one first
                cache.refactor(T)
                refreshed = True
                info["factorisations"] += 1
                if sigma == 0.0:
                    info["negative_pivots"] = cache.factor.negative_pivots
                continue
        # K_T (+ the current shift) is not positive definite: shift more
        if not allow_shift:
            raise NewtonFailure(f"the tangent is not positive definite ({cache.factor.negative_pivots} negative "
                                f"pivots)", [info])
        if diag is None:
            diag = tangent_diagonal(T)
        # start a decade below the shift that worked last (the tangent changes little between iterations); the
        # smallest shift that makes K_T + σD positive definite keeps the step long along the negative-curvature
        # direction (where a buckling or snapping state wants to go), the line search keeps it a descent
        sigma = max(options.shift_start, cache.last_shift / 10.0) if sigma == 0.0 else sigma * SHIFT_GROWTH
        if sigma > options.shift_max:
            why = f"; the last inner PCG failed: {info['pcg_error']}" if "pcg_error" in info else ""
            raise NewtonFailure(f"no shift σ <= shift_max={options.shift_max:g} made K_T + σD positive definite "
                                f"and solvable{why}", [info])
        T.set_shift(sigma, diag)
        cache.refactor(T)
        refreshed = True
        info["factorisations"] += 1


def _accept_breakdown(pcg, T: TangentOperator, rhs: np.ndarray, factor: TangentFactor, tol: float):
    """PCG's iterate at a breakdown, if it already solves the system: CG with an exact factor reaches the
    solution in a step or two, and on a small system the next step's p·Kp is then zero. Accepted when the
    true residual's energy ½ rᵀM⁻¹r (M the factor) is within ``tol`` (the solve's absolute target)."""
    x = pcg.ws.x.numpy().astype(np.float64)
    r = rhs - T.matvec(T.asarray(x), T.zeros()).numpy()
    err = 0.5 * float(r @ factor.solve(r))
    return x if np.all(np.isfinite(x)) and 0.0 <= err <= tol else None


# ------------------------------------------------------------------------------------------------ Newton
class EquilibriumProblem:
    """Π(x; γ) = E(x; γ) − γ Pᵀx on a :class:`CorotationalOperator` (P: dead loads per unit γ, or None)."""

    def __init__(self, op: CorotationalOperator, dead_load: np.ndarray | None = None):
        self.op = op
        self.n = op.n
        if dead_load is not None:
            dead_load = np.asarray(dead_load, dtype=np.float64)
            if dead_load.shape != (op.n,) or not np.all(np.isfinite(dead_load)):
                raise InputError(f"dead_load: must be a finite array of shape ({op.n},), got {dead_load.shape}")
        self.dead_load = dead_load

    def evaluate(self, x: np.ndarray, gamma: float) -> dict:
        """Energy Π, elastic energy E, gradient g = ∂Π/∂x and segment end forces at (x, γ)."""
        seg = self.op.segment_energy(x, gamma)
        E = float(np.sum(seg))
        g, end_forces = self.op.gradient(x, gamma)
        work = 0.0
        if self.dead_load is not None:
            work = gamma * float(self.dead_load @ x)
            g = g - gamma * self.dead_load
        scale = float(np.sum(np.abs(seg))) + abs(work)
        return {"pi": E - work, "E": E, "g": g, "end_forces": end_forces, "scale": scale}

    def potential(self, x: np.ndarray, gamma: float) -> tuple[float, float]:
        """(Π, round-off scale of Π) at (x, γ)."""
        seg = self.op.segment_energy(x, gamma)
        work = 0.0 if self.dead_load is None else gamma * float(self.dead_load @ x)
        return float(np.sum(seg)) - work, float(np.sum(np.abs(seg))) + abs(work)


def minimise(problem: EquilibriumProblem, x0: np.ndarray, gamma: float, options: NewtonOptions,
             cache: TangentFactorCache) -> tuple[np.ndarray, dict, dict]:
    """Newton–Krylov with a line search from x0 at the load level γ.

    Returns (x, state, report): state = :meth:`EquilibriumProblem.evaluate` at x;
    report: iterations, cg_iterations, factorisations, shifts, and ``history`` (one
    dict per iteration: energy, gradient norm, decrement, step length, CG steps, σ).
    Raises :class:`NewtonFailure` when the level does not converge.
    """
    x = np.array(x0, dtype=np.float64)
    st = problem.evaluate(x, gamma)
    history: list[dict] = []
    lam0_half = None
    report = {"iterations": 0, "cg_iterations": 0, "factorisations": 0, "shifts": 0, "backtracks": 0}
    eps = np.finfo(np.float64).eps
    for it in range(options.max_iterations + 1):
        if not (np.isfinite(st["pi"]) and np.all(np.isfinite(st["g"]))):
            raise NewtonFailure("the energy or the forces are not finite", history)
        g = st["g"]
        gnorm = float(np.linalg.norm(g))
        rec = {"energy": st["E"], "potential": st["pi"], "gradient_norm": gnorm}
        history.append(rec)
        if gnorm == 0.0:
            rec["decrement"] = 0.0
            break
        if it == options.max_iterations:
            raise NewtonFailure(f"no convergence in max_iterations={options.max_iterations} Newton iterations "
                                f"(last ½λ² = {history[-2].get('half_decrement', np.nan):.3g}, E = {st['E']:.6g})",
                                history)
        T = problem.op.tangent(x, gamma)
        # forcing: from ρ = ½λ̃²/E (λ̃² = gᵀM⁻¹g with the cached factor, E the energy scale),
        # η² = min(ρ, 10⁻⁴/ρ): tight near the minimum (ρ → 0: quadratic convergence) and when the
        # correction dwarfs the energy (ρ ≫ 1: a poor predictor, whose step error would swamp E)
        escale = max(st["E"], lam0_half or 0.0)
        eta2 = options.inner_rtol_max
        if cache.factor.ready and escale > 0:
            z = cache.factor.solve(-g)
            rho = -0.5 * float(g @ z) / escale if np.all(np.isfinite(z)) else np.nan  # z = M⁻¹(−g)
            if rho > 0:
                eta2 = min(rho, 1e-4 / rho)
        rtol_inner = float(np.clip(eta2, options.inner_rtol_min, options.inner_rtol_max))
        delta, sinfo = solve_tangent(T, -g, cache, options, rtol=rtol_inner)
        report["cg_iterations"] += sinfo["iterations"]
        report["factorisations"] += sinfo["factorisations"]
        report["shifts"] += int(sinfo["sigma"] > 0)
        slope = float(g @ delta)  # = −λ²
        half_lam2 = -0.5 * slope
        rec.update(half_decrement=half_lam2, cg_iterations=sinfo["iterations"], sigma=sinfo["sigma"],
                   inner_rtol=rtol_inner, fresh_factor=sinfo["fresh_factor"])
        if not (np.isfinite(slope) and slope < 0):
            raise NewtonFailure(f"the Newton direction is not a descent direction (gᵀδ = {slope!r})", history)
        if lam0_half is None:
            lam0_half = half_lam2
        eref = max(st["E"], lam0_half)
        converged = half_lam2 <= options.rtol * eref
        # line search on Π (with a round-off allowance: near the minimum Π changes below its own rounding)
        pi0 = st["pi"]
        slack = 64.0 * eps * st["scale"]
        t = 1.0
        for bt in range(options.max_backtracks + 1):
            xt = x + t * delta
            pit, _ = problem.potential(xt, gamma)
            if np.isfinite(pit) and (pit <= pi0 + options.armijo * t * slope or
                                     (converged and pit <= pi0 + slack) or
                                     (half_lam2 <= 1e3 * slack and pit <= pi0 + slack)):
                break
            if bt == options.max_backtracks:
                raise NewtonFailure(f"the line search found no decrease of the energy in {options.max_backtracks} "
                                    f"trial steps (½λ² = {half_lam2:.3g}, E = {st['E']:.6g})", history)
            # minimiser of the quadratic through Π(0), Π'(0) = slope, Π(t); kept in [0.1 t, 0.5 t]
            if np.isfinite(pit):
                tq = -slope * t * t / (2.0 * (pit - pi0 - slope * t))
                t = float(np.clip(tq, 0.1 * t, 0.5 * t))
            else:
                t *= 0.1
            report["backtracks"] += 1
        rec["step"] = t
        x = xt
        st = problem.evaluate(x, gamma)
        report["iterations"] = it + 1
        # with a tangent known to be positive definite (a fresh factor of it, unshifted) the decrement certified
        # the point before the step, and the accepted step lowered Π further or moved it within Π's rounding:
        # stop even if the line search damped it (t < 1), which near a snap-through otherwise repeats until
        # max_iterations. Otherwise (a shift, or a stale factor that checked no inertia) a full step is required.
        if converged and (t == 1.0 or (sinfo["sigma"] == 0 and sinfo["fresh_factor"])):
            history.append({"energy": st["E"], "potential": st["pi"], "gradient_norm": float(np.linalg.norm(st["g"]))})
            break
    report["history"] = history
    return x, st, report


__all__ = ["NewtonOptions", "NewtonFailure", "TangentFactor", "TangentFactorCache", "TangentPreconditioner",
           "EquilibriumProblem", "minimise", "solve_tangent", "tangent_diagonal"]
