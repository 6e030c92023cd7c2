"""An exact referee: the discrete problem solved in multiprecision.

Every float64 solver is judged against this. The problem is the one the model
defines: each segment's element matrix k_s = Rᵀ k_local R of the condensed
Timoshenko element (docs/model.md; the formulas of ``kernels/beam.py``)
evaluated in ``prec``-bit arithmetic from the model's float64 segment geometry
(cos φ, sin φ, ℓ, μ/ℓ, c, Φ) — not the float64 rounding of k_s, which moves H*
by up to 1e-5 at stiff inclusions while the float64 kernels, evaluating the
formulas, stay within 1e-9. K = Σ P_sᵀ k_s P_s and f are summed in ``prec``
bits, and CG — preconditioned by a float64 factor of K, with exact residuals —
runs until the energy drop per step is below ``tol``·H. The energy is the
element sum H(w) = ½ Σ_s (P_s w + γ a_s)ᵀ k_s (P_s w + γ a_s), never H_aff + Π
(the wall work makes |Π| ≈ H_aff ≫ H at stiff inclusions, so that difference
loses every digit in float64 and most in extended precision).

Why multiprecision: the float64-*assembled* K is not the problem. Where an
inclusion meets soft fibres, each entry of K adds inclusion stiffnesses (~1e9)
to fibre bending stiffnesses (~1e-8); the rounding of that sum exceeds the
fibre's own stiffness, so a solve of the assembled K — however refined, in
whatever precision — converges to another problem (3e-4 off in H at
l_b/l_c = 3e-5, μ_i/μ = 1e6, κ_i/κ = 1e13; docs/direct.md). The Warp
kernels never form those sums.

Cost: object arrays of mpf, slow even at a few thousand DOF: a test referee, not a solver.
Needs ``mpmath`` (the ``test`` extra).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.network_model import NetworkModel


@dataclass
class ExactSolution:
    """w: (n_dof,) float64 rounding of the exact fluctuation; H: its exact elastic energy (float);
    steps: CG steps; prec: bits."""

    w: np.ndarray
    H: float
    steps: int
    prec: int
    problem: object

    def energy_error(self, w: np.ndarray) -> float:
        """(H(w) − H*) / H* = ½‖w − w*‖²_K / H* of a float64 fluctuation w, evaluated exactly."""
        return float((self.problem.energy(np.asarray(w, dtype=np.float64)) - self.problem.H_star) / self.problem.H_star)


class _Problem:
    def __init__(self, model: NetworkModel, gamma: float, prec: int):
        try:
            import mpmath as mp
        except ImportError:  # pragma: no cover - depends on the machine
            raise ImportError("the exact referee needs mpmath (pip install 'warpfibre[test]')") from None
        from .operator import StiffnessOperator

        self.mp = mp.mp.clone() if hasattr(mp.mp, "clone") else mp.mp
        self.mp.prec = int(prec)
        self.mpf = self.mp.mpf
        ke = StiffnessOperator(model, device="cpu").element_matrices()
        ke = 0.5 * (ke + ke.transpose(0, 2, 1))  # the energy sees only the symmetric part
        self.ke64 = ke
        self.conv = np.vectorize(lambda v: self.mpf(float(v)), otypes=[object])
        self.ke = self._exact_elements(model)
        sd = model.dofs.segment_dofs.astype(np.int64)
        self.sd, self.n = sd, int(model.n_dof)
        rows = np.broadcast_to(sd[:, :, None], ke.shape)
        cols = np.broadcast_to(sd[:, None, :], ke.shape)
        keep = (rows >= 0) & (cols >= 0)
        key = rows[keep] * self.n + cols[keep]
        order = np.argsort(key, kind="stable")
        key, vals = key[order], self.ke[keep][order]
        ukey, start = np.unique(key, return_index=True)
        self.data = np.add.reduceat(vals, start)
        self.cols = ukey % self.n
        self.rstart = np.searchsorted(ukey // self.n, np.arange(self.n))
        self.ga = self.conv(model.affine) * self.mpf(gamma)
        fe = -(self.ke * self.ga[:, None, :]).sum(axis=2)
        self.f = np.array([self.mpf(0)] * self.n, dtype=object)
        np.add.at(self.f, sd[sd >= 0], fe[sd >= 0])
        self.H_star = None

    def _exact_elements(self, model: NetworkModel) -> np.ndarray:
        """(m, 6, 6) object array: Rᵀ k_local R from the float64 geometry, in multiprecision."""
        g = self.conv(model.geom)
        cs, sn, ell, a, c, phi = (g[:, i] for i in range(6))
        m = cs.shape[0]
        zero, one = self.mpf(0), self.mpf(1)
        kl = np.full((m, 6, 6), zero, dtype=object)
        kl[:, 0, 0] = kl[:, 3, 3] = a
        kl[:, 0, 3] = kl[:, 3, 0] = -a
        v1, t1, v2, t2 = 1, 2, 4, 5
        fv = {v1: 12 * c, v2: -12 * c, t1: 6 * c * ell, t2: 6 * c * ell}
        ft1 = {v1: 6 * c * ell, v2: -6 * c * ell, t1: c * ell * ell * (4 + phi), t2: c * ell * ell * (2 - phi)}
        ft2 = {v1: 6 * c * ell, v2: -6 * c * ell, t1: c * ell * ell * (2 - phi), t2: c * ell * ell * (4 + phi)}
        for j, v in fv.items():
            kl[:, v1, j] = v
            kl[:, v2, j] = -v
        for j, v in ft1.items():
            kl[:, t1, j] = v
        for j, v in ft2.items():
            kl[:, t2, j] = v
        R = np.full((m, 6, 6), zero, dtype=object)
        for o in (0, 3):
            R[:, o, o] = R[:, o + 1, o + 1] = cs
            R[:, o, o + 1] = sn
            R[:, o + 1, o] = -sn
            R[:, o + 2, o + 2] = one
        kR = (kl[:, :, :, None] * R[:, None, :, :]).sum(axis=2)
        return (R.transpose(0, 2, 1)[:, :, :, None] * kR[:, None, :, :]).sum(axis=2)

    def K(self, x):
        return np.add.reduceat(self.data * x[self.cols], self.rstart)

    def energy(self, w):
        wz = np.append(w if w.dtype == object else self.conv(w), self.mpf(0))
        d = wz[np.where(self.sd >= 0, self.sd, self.n)] + self.ga
        return (d * (self.ke * d[:, None, :]).sum(axis=2)).sum() / 2


def exact_solution(model: NetworkModel, gamma: float, prec: int = 256, tol: float = 1e-24,
                   maxiter: int = 400) -> ExactSolution:
    """The exact fluctuation and energy of ``model`` under shear γ (see the module doc).

    prec: mantissa bits; tol: stop when a CG step lowers the energy by less than tol·H; maxiter: CG steps.
    """
    from .direct import assemble_stiffness, factorize

    if model.n_dof == 0:
        raise InputError("exact_solution: the model has no free DOFs")
    p = _Problem(model, gamma, prec)
    fac = factorize(assemble_stiffness(model, p.ke64), "superlu", coords=model.dof_coordinates())

    def precondition(r):
        r64 = np.array([float(v) for v in r])
        s = float(np.abs(r64).max()) or 1.0
        return p.conv(fac.solve(r64 / s)) * p.mpf(s)

    x = np.array([p.mpf(0)] * p.n, dtype=object)
    r = p.f.copy()
    z = precondition(r)
    d = z.copy()
    rz = r @ z
    h = None
    steps = 0
    for steps in range(1, maxiter + 1):
        q = p.K(d)
        alpha = rz / (d @ q)
        x = x + alpha * d
        drop = alpha * rz / 2  # the energy decrease of this step
        if h is None:
            h = p.energy(x)
        if abs(drop) <= tol * abs(h):
            break
        r = r - alpha * q if steps % 20 else p.f - p.K(x)
        z = precondition(r)
        rz_new = r @ z
        d = z + (rz_new / rz) * d
        rz = rz_new
    else:
        raise RuntimeError(f"exact_solution: no convergence in {maxiter} steps")
    p.H_star = p.energy(x)
    return ExactSolution(w=np.array([float(v) for v in x]), H=float(p.H_star), steps=steps, prec=int(prec),
                         problem=p)


__all__ = ["exact_solution", "ExactSolution"]
