import numpy as np
import pytest

from warpfibre.analysis import (
    collapse_quality,
    fit_power_law,
    fit_sin2,
    fit_sin2_sin4,
    kappa_critical,
    mu_critical,
    plateau,
)
from warpfibre.errors import InputError

THETA = np.linspace(0, np.pi / 2, 17)


def test_fit_sin2_recovers_amplitude_with_honest_errors():
    A, s = 0.11, 0.004
    f = np.sin(2 * THETA) ** 2
    se_exact = s / np.sqrt(np.sum(f**2))  # analytic one-sigma error of A
    rng = np.random.default_rng(0)
    est, se = [], []
    for _ in range(300):
        y = A * f + rng.normal(0, s, THETA.size)
        fit = fit_sin2(THETA, y)
        est.append(fit["A"])
        se.append(fit.stderr["A"])
    est, se = np.array(est), np.array(se)
    assert np.all(np.abs(est - A) < 4 * se)
    assert np.mean(np.abs(est - A) < se) == pytest.approx(0.68, abs=0.08)  # one-sigma coverage
    assert np.std(est) == pytest.approx(se_exact, rel=0.15)  # scatter matches the formula
    assert np.median(se) == pytest.approx(se_exact, rel=0.2)  # reported error is the right size
    # absolute sigma: the error is exactly the analytic one
    fit = fit_sin2(THETA, A * f + rng.normal(0, s, THETA.size), sigma=s, absolute_sigma=True)
    assert fit.stderr["A"] == pytest.approx(se_exact, rel=1e-12)
    assert abs(fit["A"] - A) < 3 * fit.stderr["A"]
    assert 0.9 < fit.r2 <= 1.0 and fit.residual.shape == THETA.shape and fit.dof == THETA.size - 1


def test_fit_sin2_sin4_recovers_beta():
    A, beta, s = 0.25, 0.6, 0.005
    rng = np.random.default_rng(1)
    model = A * (np.sin(2 * THETA) ** 2 + beta * np.sin(THETA) ** 4)
    sig = s * (1 + THETA)  # heteroscedastic, known
    fits = [fit_sin2_sin4(THETA, model + rng.normal(0, sig), sigma=sig, absolute_sigma=True) for _ in range(300)]
    a = np.array([f["A"] for f in fits])
    b = np.array([f["beta"] for f in fits])
    sa = np.array([f.stderr["A"] for f in fits])
    sb = np.array([f.stderr["beta"] for f in fits])
    assert np.all(np.abs(a - A) < 4 * sa) and np.all(np.abs(b - beta) < 4 * sb)
    assert np.std(a) == pytest.approx(np.median(sa), rel=0.2)
    assert np.std(b) == pytest.approx(np.median(sb), rel=0.2)
    # noiseless data: exact
    f0 = fit_sin2_sin4(THETA, model)
    assert f0["A"] == pytest.approx(A, rel=1e-12) and f0["beta"] == pytest.approx(beta, rel=1e-10)
    assert f0.r2 == pytest.approx(1.0)
    # a sin^2 2θ fit of asymmetric data is visibly worse
    assert fit_sin2(THETA, model).r2 < 0.99


def test_fit_power_law_window_and_confidence_interval():
    rng = np.random.default_rng(2)
    x = np.geomspace(1, 1000, 40)
    b_true, c_true = 1.57, 0.03
    inside = (x >= 150) & (x <= 1000)
    hits, widths = 0, []
    for _ in range(400):
        y = np.where(inside, c_true * x**b_true, 5.0 * x**1.07) * np.exp(rng.normal(0, 0.05, x.size))
        fit = fit_power_law(x, y, window=(150, 1000))
        lo, hi = fit.exponent_ci
        hits += lo <= b_true <= hi
        widths.append(hi - lo)
    assert fit.window == (150.0, 1000.0) and fit.n_points == int(inside.sum())
    assert fit.x_range[0] >= 150
    assert hits / 400 == pytest.approx(0.95, abs=0.03)
    # interval width ~ 2 t se with se = s / sqrt(sum (ln x - mean)^2)
    lx = np.log(x[inside])
    se = 0.05 / np.sqrt(np.sum((lx - lx.mean()) ** 2))
    assert np.median(widths) / (2 * se) == pytest.approx(2.1, rel=0.2)  # t_{0.975, ~10 dof}
    lo_c, hi_c = fit.prefactor_ci
    assert lo_c < fit.prefactor < hi_c
    # noiseless, with sigma: exact recovery; model callable
    y = 2.0 * x**1.97
    fit = fit_power_law(x, y, sigma=0.01 * y)
    assert fit.exponent == pytest.approx(1.97, rel=1e-12) and fit.prefactor == pytest.approx(2.0, rel=1e-10)
    np.testing.assert_allclose(fit(x), y, rtol=1e-10)
    assert "exponent" in str(fit)
    with pytest.raises(InputError):
        fit_power_law(x, y, window=(2000, 3000))
    with pytest.raises(InputError):
        fit_power_law(x, -y)


def test_critical_stiffnesses():
    assert mu_critical(2.0, 10.0, 0.5, architecture="voronoi") == pytest.approx(2.0 * 100 / 0.0625)
    assert mu_critical(2.0, 10.0, 0.5, L=3.0, architecture="Mikado") == pytest.approx(2.0 * 100 * 9 / 0.5**6)
    np.testing.assert_allclose(mu_critical(1.0, np.array([1.0, 2.0]), 1.0, architecture="voronoi"), [1.0, 4.0])
    assert kappa_critical(3.0, 43.5, 1.0) == pytest.approx(3.0 * 43.5**3)
    with pytest.raises(InputError):
        mu_critical(1.0, 1.0, 1.0, architecture="mikado")  # needs L
    with pytest.raises(InputError):
        mu_critical(1.0, 1.0, 1.0, architecture="honeycomb")
    with pytest.raises(TypeError):
        mu_critical(1.0, 1.0, 1.0)  # architecture is required


def test_collapse_quality():
    g = lambda x: 1.0 + np.tanh(np.log(x))  # noqa: E731
    # the same master curve sampled on different, partly overlapping grids: ~0
    curves = [(np.geomspace(0.01, 10, 400), None), (np.geomspace(0.05, 50, 300), None), (np.geomspace(0.002, 3, 500), None)]
    curves = [(x, g(x)) for x, _ in curves]
    assert collapse_quality(curves) < 2e-4
    # exact in log-log for power laws
    pl = [(np.geomspace(a, a * 100, 7), None) for a in (1.0, 2.0, 3.0)]
    pl = [(x, 3 * x**1.5) for x, _ in pl]
    assert collapse_quality(pl, log_y=True) < 1e-12
    # not collapsed: y_k = k g(x) -> spread std([1,2,3])/2 everywhere
    bad = [(x, k * g(x)) for k, (x, _) in enumerate(curves, start=1)]
    assert collapse_quality(bad) == pytest.approx(np.std([1, 2, 3]) / 2, rel=1e-3)
    bad_pl = [(x, k * y) for k, (x, y) in enumerate(pl, start=1)]
    assert collapse_quality(bad_pl, log_y=True) == pytest.approx(np.std([1, 2, 3]) / 2, rel=1e-12)
    with pytest.raises(InputError):
        collapse_quality([(np.array([1.0, 2.0]), np.array([1.0, 1.0])), (np.array([3.0, 4.0]), np.array([1.0, 1.0]))])
    with pytest.raises(InputError):
        collapse_quality(curves[:1])


def test_plateau():
    x = np.array([1e6, 1.0, 1e3, 1e9, 1e12])
    y = np.array([0.98, 0.1, 0.5, 1.0, 1.02])
    assert plateau(x, y) == pytest.approx(1.0)
    assert plateau(x, y, n_last=1) == pytest.approx(1.02)
    with pytest.raises(InputError):
        plateau(x, y, n_last=0)
