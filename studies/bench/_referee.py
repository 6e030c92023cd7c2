"""The benchmarks' referee: what every measured answer is judged against (not a test).

The reference answer of an assembled K (float64) and load f is the library's refined direct solve,
:func:`warpfibre.solve.direct.solve_direct` with ``extended=True``: a float64 factor (CHOLMOD where
installed, else SuperLU in a geometric nested-dissection order, or the ``method`` asked for), refined by
conjugate gradients on an ``np.longdouble`` residual until the potential stops falling (relative to the
total energy H when ``affine_energy`` is given). Energies are compared through the potential
Π(w) = ½wᵀKw − fᵀw, evaluated in ``np.longdouble``: Π − Π* = ½‖w − w*‖²_K ≥ 0 is the energy error of w,
and ``(Π(w) − Π*)/H`` is the relative energy error every benchmark table reports.

This is a referee of the float64-*assembled* K; docs/direct.md ("Accuracy") says where that is the
problem the model defines (G_affine/G ≲ 1e9, which includes every benchmark case) and where only the
multiprecision referee :mod:`warpfibre.solve.referee` will do (tests only: it is slow).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Reference:
    """x: (n_dof,) float64 reference solution; pi: Π(x) in longdouble; method: the factor's name;
    factor_seconds / solve_seconds: one factorisation and one plain (unrefined) solve, as a direct solver
    would spend them; refine_seconds, refine_steps, refine_stop: the extended refinement on top."""

    x: np.ndarray
    pi: np.longdouble
    method: str
    factor_seconds: float
    solve_seconds: float
    refine_seconds: float
    refine_steps: int
    refine_stop: str
    residual_history: list = field(default_factory=list)

    def record(self) -> dict:
        """The JSON-ready summary a benchmark stores with its case."""
        return dict(method=self.method, factor_seconds=self.factor_seconds, solve_seconds=self.solve_seconds,
                    seconds=self.factor_seconds + self.solve_seconds, potential=float(self.pi),
                    refine_seconds=self.refine_seconds, refine_steps=self.refine_steps, refine_stop=self.refine_stop)


def potential(k, f, w) -> np.longdouble:
    """Π(w) = ½wᵀKw − fᵀw of a float64 (or longdouble) sparse K, evaluated and returned in np.longdouble
    (at stiff inclusions |Π| ≫ H: a float64 Π would round away the energy differences being measured)."""
    kx = k if k.dtype == np.longdouble else k.astype(np.longdouble)
    w = np.asarray(w, dtype=np.longdouble)
    return 0.5 * (w @ (kx @ w)) - np.asarray(f, dtype=np.longdouble) @ w


def energy_gap(k, f, w, pi_ref) -> float:
    """Π(w) − Π* = ½‖w − w*‖²_K (≥ 0 up to rounding) of a float64 fluctuation w, as a float; ``pi_ref``: Π* in
    longdouble (:attr:`Reference.pi`). Divide by H* (or |Π*|) for the relative energy error."""
    return float(potential(k, f, w) - pi_ref)


def referee(k, f, coords=None, method: str = "auto", affine_energy: float | None = None) -> Reference:
    """The reference solution of K x = f (module docstring). coords: (n_dof, 2) DOF positions for SuperLU's
    nested-dissection order; affine_energy: H_aff = ½γ²Σ aᵀk a (:func:`warpfibre.solve.direct.affine_energy`),
    so that refinement stops relative to H rather than to |Π| ≫ H."""
    from warpfibre.solve.direct import factorize, solve_direct

    fac = factorize(k.tocsc(), method, coords=coords)
    t = time.perf_counter()
    fac.solve(f)
    t_solve = time.perf_counter() - t
    t = time.perf_counter()
    x, info = solve_direct(k, f, factor=fac, extended=True, affine_energy=affine_energy)
    return Reference(x=x, pi=potential(k, f, x), method=fac.method, factor_seconds=fac.factor_seconds,
                     solve_seconds=t_solve, refine_seconds=time.perf_counter() - t,
                     refine_steps=info["refine_steps"], refine_stop=info["refine_stop"],
                     residual_history=info["residual_history"])


def model_referee(model, element_matrices, k, f, gamma: float, method: str = "auto") -> Reference:
    """:func:`referee` of a model's assembled K and f(γ): its DOF positions order SuperLU, its affine energy
    (from the (m, 6, 6) ``element_matrices``) scales the refinement's stopping test."""
    from warpfibre.solve.direct import affine_energy

    return referee(k, f, model.dof_coordinates(), method, affine_energy(model, element_matrices, gamma))
