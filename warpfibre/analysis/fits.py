"""Fits and scaling helpers for the seed's figures (Figs. 5-9).

Every fit is weighted least squares (weights 1/sigma^2 when ``sigma`` is
given). Standard errors come from the parameter covariance. Following
:func:`scipy.optimize.curve_fit`, ``absolute_sigma=False`` (default) rescales
the covariance by the reduced chi^2 (sigma are relative weights, or absent);
``absolute_sigma=True`` takes sigma as absolute one-standard-deviation errors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from ..errors import InputError

__all__ = [
    "Fit",
    "PowerLawFit",
    "fit_sin2",
    "fit_sin2_sin4",
    "fit_power_law",
    "mu_critical",
    "kappa_critical",
    "collapse_quality",
    "plateau",
]


@dataclass(frozen=True)
class Fit:
    """Result of a least-squares fit.

    ``params`` / ``stderr``: name -> value / one-sigma error; ``cov`` the
    covariance in ``names`` order; ``residual`` = y - model (unweighted);
    ``r2`` the (weighted) coefficient of determination; ``chi2_red`` the
    weighted residual sum of squares per degree of freedom; ``dof``.
    """

    names: tuple[str, ...]
    params: dict[str, float]
    stderr: dict[str, float]
    cov: np.ndarray
    residual: np.ndarray
    r2: float
    chi2_red: float
    dof: int
    model: str = ""

    def __getitem__(self, name: str) -> float:
        return self.params[name]

    def __repr__(self) -> str:
        body = ", ".join(f"{k}={self.params[k]:.6g}±{self.stderr[k]:.2g}" for k in self.names)
        return f"Fit({self.model}: {body}, R²={self.r2:.4f})"


@dataclass(frozen=True)
class PowerLawFit:
    """y = prefactor * x**exponent fitted in log-log space within ``window``.

    ``*_ci``: (low, high) confidence interval at ``confidence`` (t
    distribution with n_points - 2 dof, or normal when absolute_sigma);
    ``*_err``: one-sigma errors (prefactor_err is the error of ln prefactor
    times the prefactor); ``window`` the (xmin, xmax) actually requested,
    ``x_range`` the range of x used; ``r2`` in log space.
    """

    exponent: float
    exponent_err: float
    exponent_ci: tuple[float, float]
    prefactor: float
    prefactor_err: float
    prefactor_ci: tuple[float, float]
    window: tuple[float, float]
    x_range: tuple[float, float]
    n_points: int
    confidence: float
    r2: float
    cov_log: np.ndarray = field(repr=False)

    def __call__(self, x):
        return self.prefactor * np.asarray(x, dtype=np.float64) ** self.exponent

    def __str__(self) -> str:
        lo, hi = self.exponent_ci
        return (
            f"exponent {self.exponent:.4g} [{lo:.4g}, {hi:.4g}] ({100 * self.confidence:g} % CI), "
            f"prefactor {self.prefactor:.4g}, window {self.window}, {self.n_points} points"
        )


# ------------------------------------------------------------------ linear LSQ
def _prepare(x, y, sigma, name_x="theta"):
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise InputError(f"{name_x} and y must have the same length, got {x.size} and {y.size}")
    if sigma is None:
        s = np.ones_like(y)
    else:
        s = np.broadcast_to(np.asarray(sigma, dtype=np.float64).ravel(), y.shape).astype(np.float64)
        if np.any(~np.isfinite(s)) or np.any(s <= 0.0):
            raise InputError("sigma must be finite and positive")
    if np.any(~np.isfinite(x)) or np.any(~np.isfinite(y)):
        raise InputError(f"{name_x} and y must be finite")
    return x, y, s


def _wlstsq(X, y, s, absolute_sigma):
    """Weighted linear least squares: params, covariance, residual, r2, chi2_red, dof."""
    n, p = X.shape
    dof = n - p
    if dof < (0 if absolute_sigma else 1):
        raise InputError(f"need more than {p} data points for {p} parameters, got {n}")
    Xw = X / s[:, None]
    yw = y / s
    beta, *_ = np.linalg.lstsq(Xw, yw, rcond=None)
    resid = y - X @ beta
    chi2 = float(np.sum((resid / s) ** 2))
    cov = np.linalg.pinv(Xw.T @ Xw)
    chi2_red = chi2 / dof if dof > 0 else np.nan
    if not absolute_sigma:
        cov = cov * chi2_red
    w = 1.0 / s**2
    ybar = np.sum(w * y) / np.sum(w)
    tss = float(np.sum(w * (y - ybar) ** 2))
    r2 = 1.0 - chi2 / tss if tss > 0 else np.nan
    return beta, cov, resid, float(r2), float(chi2_red), dof


def fit_sin2(theta, y, sigma=None, *, absolute_sigma: bool = False) -> Fit:
    """Fit y = A sin^2(2 theta) (Voronoi dH/H0 vs theta_i, seed Fig. 5). Returns :class:`Fit` with A."""
    t, y, s = _prepare(theta, y, sigma)
    X = (np.sin(2.0 * t) ** 2)[:, None]
    beta, cov, resid, r2, chi2_red, dof = _wlstsq(X, y, s, absolute_sigma)
    return Fit(("A",), {"A": float(beta[0])}, {"A": float(np.sqrt(cov[0, 0]))}, cov, resid, r2, chi2_red, dof,
               model="A sin²2θ")


def fit_sin2_sin4(theta, y, sigma=None, *, absolute_sigma: bool = False) -> Fit:
    """Fit y = A (sin^2(2 theta) + beta sin^4(theta)) (Mikado, seed Fig. 5).

    Solved exactly as the linear model y = A sin^2 2θ + B sin^4 θ, B = A beta;
    the (A, beta) covariance is the linear one transformed by the Jacobian of
    (A, B) -> (A, B/A), which is what a nonlinear fit gives at the optimum.
    """
    t, y, s = _prepare(theta, y, sigma)
    X = np.column_stack([np.sin(2.0 * t) ** 2, np.sin(t) ** 4])
    (A, B), cov_ab, resid, r2, chi2_red, dof = _wlstsq(X, y, s, absolute_sigma)
    if A == 0.0:
        raise InputError("fitted amplitude A is zero: beta = B/A is undefined")
    J = np.array([[1.0, 0.0], [-B / A**2, 1.0 / A]])
    cov = J @ cov_ab @ J.T
    beta = B / A
    return Fit(("A", "beta"), {"A": float(A), "beta": float(beta)},
               {"A": float(np.sqrt(cov[0, 0])), "beta": float(np.sqrt(cov[1, 1]))},
               cov, resid, r2, chi2_red, dof, model="A (sin²2θ + β sin⁴θ)")


def fit_power_law(x, y, sigma=None, window=None, *, confidence: float = 0.95,
                  absolute_sigma: bool = False) -> PowerLawFit:
    """Fit y = c x^b by least squares on (ln x, ln y) restricted to window = (xmin, xmax).

    sigma: errors of y (propagated to ln y as sigma/y). The window is
    inclusive; ``None`` (or ``None`` ends) means unbounded. Confidence
    intervals use the t distribution with n - 2 dof (normal when
    absolute_sigma). Every y in the window must be positive.
    """
    x, y, s = _prepare(x, y, sigma, "x")
    lo = -np.inf if window is None or window[0] is None else float(window[0])
    hi = np.inf if window is None or window[1] is None else float(window[1])
    if not lo < hi:
        raise InputError(f"window must satisfy xmin < xmax, got {window!r}")
    m = (x >= lo) & (x <= hi)
    if m.sum() < 2 + (0 if absolute_sigma else 1):
        raise InputError(f"only {int(m.sum())} points inside window {window!r}: need at least 3")
    xm, ym, sm = x[m], y[m], s[m]
    if np.any(xm <= 0.0) or np.any(ym <= 0.0):
        raise InputError("power-law fit needs x > 0 and y > 0 inside the window")
    sl = sm / ym if sigma is not None else np.ones_like(ym)
    X = np.column_stack([np.ones_like(xm), np.log(xm)])
    (c, b), cov, _, r2, _, dof = _wlstsq(X, np.log(ym), sl, absolute_sigma)
    if not 0.0 < confidence < 1.0:
        raise InputError(f"confidence must lie in (0, 1), got {confidence!r}")
    q = stats.norm.ppf(0.5 + 0.5 * confidence) if absolute_sigma else stats.t.ppf(0.5 + 0.5 * confidence, dof)
    se_c, se_b = float(np.sqrt(cov[0, 0])), float(np.sqrt(cov[1, 1]))
    pref = float(np.exp(c))
    return PowerLawFit(
        exponent=float(b),
        exponent_err=se_b,
        exponent_ci=(float(b - q * se_b), float(b + q * se_b)),
        prefactor=pref,
        prefactor_err=pref * se_c,
        prefactor_ci=(float(np.exp(c - q * se_c)), float(np.exp(c + q * se_c))),
        window=(float(lo), float(hi)),
        x_range=(float(xm.min()), float(xm.max())),
        n_points=int(m.sum()),
        confidence=float(confidence),
        r2=r2,
        cov_log=cov,
    )


# ------------------------------------------------------------ scaling theory
def mu_critical(kappa, L_i, l_c, L=None, *, architecture: str):
    """Critical inclusion stretching stiffness (seed, Figs. 7-8).

    Voronoi: mu_c = kappa L_i^2 / l_c^4. Mikado: mu_c = kappa L_i^2 L^2 / l_c^6
    (L, the base fibre length, required). kappa is the base bending stiffness;
    use the measured l_c of each realisation. Arrays broadcast.
    """
    arch = str(architecture).lower()
    k, Li, lc = (np.asarray(v, dtype=np.float64) for v in (kappa, L_i, l_c))
    if np.any(lc <= 0.0):
        raise InputError(f"l_c must be positive, got {l_c!r}")
    if arch == "voronoi":
        out = k * Li**2 / lc**4
    elif arch == "mikado":
        if L is None:
            raise InputError("mu_critical(architecture='mikado') needs the base fibre length L")
        out = k * Li**2 * np.asarray(L, dtype=np.float64) ** 2 / lc**6
    else:
        raise InputError(f"architecture must be 'voronoi' or 'mikado', got {architecture!r}")
    return float(out) if np.ndim(out) == 0 else out


def kappa_critical(kappa, L, l_c):
    """Critical inclusion bending stiffness kappa_c = kappa (L / l_c)^3 (Mikado, seed Fig. 9)."""
    k, L_, lc = (np.asarray(v, dtype=np.float64) for v in (kappa, L, l_c))
    if np.any(lc <= 0.0):
        raise InputError(f"l_c must be positive, got {l_c!r}")
    out = k * (L_ / lc) ** 3
    return float(out) if np.ndim(out) == 0 else out


def collapse_quality(curves, n_grid: int = 50, *, log_y: bool = False) -> float:
    """Mean relative spread of already-rescaled curves on their common x range.

    curves: sequence of (x, y) (x > 0). Each curve is interpolated linearly in
    ln x (in ln y too when log_y) onto n_grid log-spaced points of the range
    covered by every curve; at each point the spread is std/|mean| across
    curves; the mean over the grid is returned. 0 is a perfect collapse.
    """
    if len(curves) < 2:
        raise InputError(f"collapse_quality needs at least 2 curves, got {len(curves)}")
    if int(n_grid) < 2:
        raise InputError(f"n_grid must be >= 2, got {n_grid!r}")
    prepared = []
    for k, (x, y) in enumerate(curves):
        x = np.asarray(x, dtype=np.float64).ravel()
        y = np.asarray(y, dtype=np.float64).ravel()
        if x.shape != y.shape or x.size < 2:
            raise InputError(f"curve {k}: x and y must have the same length >= 2")
        if np.any(x <= 0.0) or np.any(~np.isfinite(x)) or np.any(~np.isfinite(y)):
            raise InputError(f"curve {k}: x must be positive and x, y finite")
        if log_y and np.any(y <= 0.0):
            raise InputError(f"curve {k}: log_y needs y > 0")
        o = np.argsort(x)
        prepared.append((np.log(x[o]), np.log(y[o]) if log_y else y[o]))
    lo = max(p[0][0] for p in prepared)
    hi = min(p[0][-1] for p in prepared)
    if not hi > lo:
        raise InputError("curves have no common overlapping x range")
    grid = np.linspace(lo, hi, int(n_grid))
    Y = np.array([np.interp(grid, lx, ly) for lx, ly in prepared])
    if log_y:
        Y = np.exp(Y)
    mean = Y.mean(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        spread = Y.std(axis=0) / np.abs(mean)
    if not np.all(np.isfinite(spread)):
        raise InputError("curves have a zero mean somewhere on the common range: relative spread undefined")
    return float(spread.mean())


def plateau(x, y, n_last: int = 3) -> float:
    """Plateau value: mean of y at the n_last largest x (e.g. dH at kappa_i -> inf, Fig. 9)."""
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise InputError(f"x and y must have the same length, got {x.size} and {y.size}")
    n_last = int(n_last)
    if not 1 <= n_last <= x.size:
        raise InputError(f"n_last must lie in [1, {x.size}], got {n_last}")
    o = np.argsort(x, kind="stable")
    return float(np.mean(y[o[-n_last:]]))
