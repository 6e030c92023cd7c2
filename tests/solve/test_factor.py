"""The direct-solve engine: device-assembled K, a sparse factor as the preconditioner of the Warp CG.

Referee: the float64-assembled K solved by SuperLU and refined with residuals in
np.longdouble (the iterate too) until Π stops changing; Π(w) − Π* = ½‖w − w*‖²_K
is the energy error of w. Cases: the hard cases' stiff inclusions (Voronoi,
Mikado) and their sweeps, where the factor of one point preconditions the next.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from warpfibre.errors import InputError
from warpfibre.model.network_model import build_model
from warpfibre.solve.assembly import DevicePattern, StiffnessPattern, pattern_key
from warpfibre.solve.direct import assemble_load, assemble_stiffness, factorize
from warpfibre.solve.factor import FactorCache, choose_method, have_cudss, solve_factored
from warpfibre.solve.operator import StiffnessOperator

GAMMA = 1e-5


def _voronoi(n=300, seed=1):
    from warpfibre.geometry.voronoi import voronoi

    return voronoi(n_seeds=n, width=1.0, seed=seed)


def _mikado(seed=2):
    from warpfibre.geometry.mikado import mikado, n_fibres_for

    return mikado(n_fibres_for(12.0, 2.5), 1.0, 2.5, seed=seed)


def _lc(net):
    return float(net.segment_lengths().mean())


def composite(kind: str, mu_i: float, k_ratio: float):
    """(network, μ, κ) of a stiff-inclusion composite (Voronoi l_b/l_c = 1e-3, Mikado 1e-4)."""
    if kind == "voronoi":
        net = _voronoi()
        kappa = (1e-3 * _lc(net)) ** 2
        return net.with_inclusion(length=0.6, angle=0.6, mu=mu_i, kappa=k_ratio * kappa), 1.0, kappa
    net = _mikado()
    kappa = (1e-4 * _lc(net)) ** 2
    return net.with_inclusion(length=1.5, angle=0.3, mu=mu_i, kappa=k_ratio * kappa), 1.0, kappa


def referee(model):
    """(Π*, H*) of the float64-assembled K: SuperLU refined with longdouble residuals and iterate."""
    op = StiffnessOperator(model)
    ke = op.element_matrices()
    k = assemble_stiffness(model, ke).tocsr()
    f = assemble_load(model, ke, GAMMA)
    fac = factorize(k.tocsc(), "superlu", coords=model.dof_coordinates())
    kl, fl = k.astype(np.longdouble), f.astype(np.longdouble)
    x = fac.solve(f).astype(np.longdouble)
    pis = []
    for _ in range(10):
        pis.append(0.5 * (x @ (kl @ x)) - fl @ x)
        if len(pis) > 1 and abs(pis[-1] - pis[-2]) <= 1e-18 * abs(pis[-1]):
            break
        x = x + fac.solve(np.asarray(fl - kl @ x, dtype=np.float64)).astype(np.longdouble)
    h = float(op.response(op.asarray(np.asarray(x, dtype=np.float64)), GAMMA)[1].sum())
    return kl, fl, pis[-1], h


def energy_error(ref, w) -> float:
    """(Π(w) − Π*) / H*: the relative energy error of w, evaluated in extended precision."""
    kl, fl, pi, h = ref
    w = np.asarray(w, dtype=np.longdouble)
    return float((0.5 * (w @ (kl @ w)) - fl @ w - pi) / h)


def float64_floor(ref) -> float:
    """1e-8 (the target) plus what float64 residuals can resolve of H: 1e-14·|Π*|/H* (the wall work makes
    |Π| ≫ H at stiff inclusions: |Π|/H ≈ 3e8 at μ_i/μ = 1e6)."""
    kl, fl, pi, h = ref
    return 1e-8 + 1e-14 * abs(float(pi)) / h


# ------------------------------------------------------------------ assembly
@pytest.mark.parametrize("boundary,joints", [("walls", "welded"), ("walls", "hinged"), ("lees_edwards", "welded")])
def test_device_assembled_k_equals_scipy_assembly(boundary, joints):
    net = _mikado() if joints == "hinged" else _voronoi()
    model = build_model(net, 1.0, 1e-6, boundary=boundary, joints=joints)
    op = StiffnessOperator(model)
    k_ref = assemble_stiffness(model, op.element_matrices()).tocsr()
    k_ref.sort_indices()
    pattern = StiffnessPattern.build(model)
    values = DevicePattern(pattern, "cpu").assemble(op.geom).numpy()
    assert np.array_equal(pattern.indptr, k_ref.indptr) and np.array_equal(pattern.indices, k_ref.indices)
    # the same sums in another order: equal to rounding of the largest entry of each row
    scale = np.repeat(np.abs(k_ref).max(axis=1).toarray().ravel(), np.diff(k_ref.indptr))
    assert np.all(np.abs(values - k_ref.data) <= 1e-14 * scale)
    k = pattern.to_scipy(values)
    assert abs(k - k.T).max() == 0.0  # symmetric bit for bit: the gather sums (i, j) and (j, i) alike


def test_pattern_key_tells_patterns_apart():
    comp, mu, kappa = composite("voronoi", 1e3, 1e8)
    a = build_model(comp, mu, kappa)
    b = build_model(dataclasses.replace(comp, mu=comp.mu * 7.0), mu, kappa)  # other values, same pattern
    c = build_model(_voronoi().with_inclusion(length=0.6, angle=1.2, mu=1e3, kappa=1.0), mu, kappa)
    assert pattern_key(a) == pattern_key(b) != pattern_key(c)


# ------------------------------------------------------------ fresh factors
@pytest.mark.parametrize("kind,mu_i,k_ratio", [("voronoi", 1e3, 1e11), ("voronoi", 1e6, 1e13),
                                               ("mikado", 1e3, 1e13)])
def test_fresh_factor_solve_is_referee_accurate(kind, mu_i, k_ratio):
    """Energy within 1e-8 of the referee (at μ_i/μ = 1e6, κ_i/κ = 1e13, H/|Π| ≈ 3e-9: float64 Π resolves ~1e-7·H)."""
    comp, mu, kappa = composite(kind, mu_i, k_ratio)
    model = build_model(comp, mu, kappa)
    ref = referee(model)
    w, info = solve_factored(StiffnessOperator(model), GAMMA, method="superlu")
    assert info["status"] == "converged" and info["iterations"] <= 4, info["iterations"]
    assert abs(energy_error(ref, w)) <= 1e-8
    assert info["factor"]["fresh_factor"] and info["method"] == "direct-superlu-nd"
    assert info.get("refinement_steps") == 1, info  # the refined solve was accepted, not the CG fallback
    # its estimate (the error of the unrefined w₁) bounds the refined answer's error, up to float64 rounding of Π
    bound = info["energy_error_estimate"] * info["energy_reference"] / ref[3] + 1e-14 * abs(float(ref[2])) / ref[3]
    assert energy_error(ref, w) <= bound


@pytest.mark.parametrize("factor_of", ["other-mu_i", "other-kappa_i"])
def test_refinement_check_refuses_a_factor_of_another_k(factor_of):
    """The refinement's acceptance test is not a formality: with the factor of another point's K (μ_i ×10 or
    κ_i ×1e-3) it must refuse, and the solve must then go on with CG to the referee's answer."""
    from warpfibre.solve.factor import _refined_solve, factor_preconditioner

    comp, mu, kappa = composite("voronoi", 1e3, 1e11)
    model = build_model(comp, mu, kappa)
    other = build_model(dataclasses.replace(comp, mu=np.where(comp.family == 1, comp.mu * 10.0, comp.mu))
                        if factor_of == "other-mu_i" else
                        dataclasses.replace(comp, kappa=np.where(comp.family == 1, comp.kappa * 1e-3, comp.kappa)),
                        mu, kappa)
    P = factor_preconditioner(StiffnessOperator(other), "superlu")
    op = StiffnessOperator(model)
    assert _refined_solve(op, P, GAMMA, 1e-8) is None
    cache = FactorCache(policy="never")
    solve_factored(StiffnessOperator(other), GAMMA, method="superlu", cache=cache)
    w, info = solve_factored(op, GAMMA, method="superlu", cache=cache)  # the stale factor: CG, not refinement
    assert "refinement_steps" not in info and not info["factor"]["fresh_factor"]
    assert abs(energy_error(referee(model), w)) <= 1e-8


@pytest.mark.parametrize("method", ["cholmod", "pardiso"])
def test_optional_host_factors_agree_with_the_referee(method):
    from warpfibre.solve import direct

    if not {"cholmod": direct.HAVE_CHOLMOD, "pardiso": direct.HAVE_PARDISO}[method]:
        pytest.skip(f"{method} is not installed (an optional extra)")
    comp, mu, kappa = composite("voronoi", 1e3, 1e11)
    model = build_model(comp, mu, kappa)
    w, info = solve_factored(StiffnessOperator(model), GAMMA, method=method)
    assert info["method"] == f"direct-{method}" and info["iterations"] <= 4
    assert abs(energy_error(referee(model), w)) <= 1e-8


def test_pardiso_factor_is_freed_when_its_solve_function_is_collected(monkeypatch):
    # pypardiso keeps each factor in MKL's memory until free_memory() is called: a sweep that drops its
    # factors must get that memory back (a stand-in solver records the calls; runs without MKL)
    import gc
    import types

    import scipy.sparse as sp

    from warpfibre.solve import direct

    freed = []

    class FakePardiso:
        def __init__(self, mtype):
            assert mtype == 2  # real symmetric positive definite

        def set_statistical_info_off(self):
            pass

        def factorize(self, upper):
            self.diag = upper.diagonal()

        def solve(self, upper, b):
            return b / self.diag

        def free_memory(self, everything=False):
            freed.append(everything)

    monkeypatch.setattr(direct, "pypardiso", types.SimpleNamespace(PyPardisoSolver=FakePardiso), raising=False)
    k = sp.diags([2.0, 4.0, 8.0]).tocsc()
    solve = direct._pardiso(k)
    assert np.allclose(solve(np.ones(3)), [0.5, 0.25, 0.125]) and freed == []  # alive: not freed
    del solve
    gc.collect()
    assert freed == [True]  # collected: the factor and MKL's work arrays are freed, once


def test_shear_direct_goes_through_the_engine():
    import warpfibre as wf

    comp, mu, kappa = composite("voronoi", 1e3, 1e8)
    res = wf.shear(comp, mu=mu, kappa=kappa, solver="direct")
    assert res.solver["method"].startswith("direct-") and res.solver["iterations"] <= 4
    assert res.solver["factor"]["choice"]  # the reason for the backend is in the result
    ref = referee(res.model)
    assert abs(res.energy.total - ref[3]) <= 1e-8 * ref[3]


# ------------------------------------------------------------ stale factors
@pytest.mark.parametrize("kind", ["voronoi", "mikado"])
def test_stale_factor_preconditions_a_mu_i_sweep(kind):
    """The factor of μ_i/μ = 1e3 preconditions μ_i/μ = 1e-2 … 1e6: CG converges to the referee's energy."""
    comp, mu, kappa = composite(kind, 1e3, 1e8)
    cache = FactorCache(policy="never")
    solve_factored(StiffnessOperator(build_model(comp, mu, kappa)), GAMMA, cache=cache, method="superlu")
    its = {}
    for mu_i in (1e-2, 1e1, 1e6):
        model = build_model(dataclasses.replace(comp, mu=comp.mu * (mu_i / 1e3)), mu, kappa)
        w, info = solve_factored(StiffnessOperator(model), GAMMA, cache=cache, method="superlu", rtol=1e-10)
        assert not info["factor"]["fresh_factor"]
        ref = referee(model)
        assert abs(energy_error(ref, w)) <= float64_floor(ref), (mu_i, info["iterations"])
        its[mu_i] = info["iterations"]
    assert cache.counts == {"analyses": 1, "factorisations": 1, "reuses": 3}
    assert max(its.values()) < 200, its


def test_stale_factor_preconditions_a_kappa_i_sweep():
    comp, mu, kappa = composite("voronoi", 1e3, 1e8)
    cache = FactorCache(policy="never")
    solve_factored(StiffnessOperator(build_model(comp, mu, kappa)), GAMMA, cache=cache, method="superlu")
    for k_ratio in (1e4, 1e12):
        model = build_model(dataclasses.replace(comp, kappa=comp.kappa * (k_ratio / 1e8)), mu, kappa)
        w, info = solve_factored(StiffnessOperator(model), GAMMA, cache=cache, method="superlu", rtol=1e-10)
        ref = referee(model)
        assert abs(energy_error(ref, w)) <= float64_floor(ref), (k_ratio, info["iterations"])


def test_a_stale_factor_that_needs_too_many_steps_is_replaced():
    """Mikado composite, factor of κ_i/κ = 1e12 reused at κ_i/κ = 1e4 (hundreds of CG steps, where CG's error
    estimate is least reliable): after STALE_MAX_STEPS the point is re-factored and solved again, says so,
    and meets the referee."""
    from warpfibre.solve.factor import STALE_MAX_STEPS

    comp, mu, kappa = composite("mikado", 1e3, 1e12)
    cache = FactorCache(policy="never")
    solve_factored(StiffnessOperator(build_model(comp, mu, kappa)), GAMMA, cache=cache, method="superlu")
    model = build_model(dataclasses.replace(comp, kappa=comp.kappa * 1e-8), mu, kappa)
    w, info = solve_factored(StiffnessOperator(model), GAMMA, cache=cache, method="superlu", rtol=1e-10)
    assert f"limit {STALE_MAX_STEPS}" in info["stale_factor_retry"] and info["stale_iterations"] <= STALE_MAX_STEPS
    assert info["factor"]["fresh_factor"] and info["iterations"] - info["stale_iterations"] <= 4
    assert cache.counts["factorisations"] == 2 and cache.policy == "never"
    ref = referee(model)
    assert abs(energy_error(ref, w)) <= float64_floor(ref)


def test_measured_policy_refactors_when_stale_steps_cost_more():
    cache = FactorCache(policy="measured", fresh_iterations=3)
    comp, mu, kappa = composite("voronoi", 1e3, 1e8)
    solve_factored(StiffnessOperator(build_model(comp, mu, kappa)), GAMMA, cache=cache, method="superlu")
    e = cache._last
    e.factor_seconds, e.step_seconds, e.stale = 1.0, 0.1, True
    cache.record(iterations=8, solve_seconds=0.8)  # 5 extra steps × 0.1 s < 1 s: keep the factor
    assert not cache.needs_refactor(e)
    cache.record(iterations=20, solve_seconds=2.0)  # 17 extra steps × 0.1 s > 1 s: re-factor
    assert cache.needs_refactor(e)


def test_a_new_pattern_gets_a_new_plan():
    cache = FactorCache(policy="never", max_patterns=1)
    comp, mu, kappa = composite("voronoi", 1e3, 1e8)
    solve_factored(StiffnessOperator(build_model(comp, mu, kappa)), GAMMA, cache=cache, method="superlu")
    other = build_model(_voronoi().with_inclusion(length=0.6, angle=1.2, mu=1e3, kappa=1e8 * kappa), mu, kappa)
    w, info = solve_factored(StiffnessOperator(other), GAMMA, cache=cache, method="superlu")
    assert info["factor"]["fresh_factor"] and cache.counts["analyses"] == 2
    assert abs(energy_error(referee(other), w)) <= 1e-8


# ------------------------------------------------------------ choices and errors
def test_method_choice_and_errors():
    assert choose_method("superlu", "cpu") == ("superlu", "requested")
    backend, reason = choose_method("auto", "cpu")
    assert backend in ("cholmod", "pardiso", "superlu") and reason.startswith("CPU")
    with pytest.raises(InputError, match="CUDA device"):
        choose_method("cudss", "cpu")
    with pytest.raises(InputError, match="method='lu'"):
        choose_method("lu", "cpu")
    comp, mu, kappa = composite("voronoi", 1e3, 1e8)
    with pytest.raises(InputError, match="float32"):
        solve_factored(StiffnessOperator(build_model(comp, mu, kappa)), GAMMA, method="superlu", precision="float32")
    with pytest.raises(InputError, match="policy"):
        FactorCache(policy="sometimes")


def _cuda():
    import warp as wp

    return wp.is_cuda_available()


@pytest.mark.skipif(not (_cuda() and have_cudss()), reason="needs a CUDA GPU and nvmath-python with cuDSS")
@pytest.mark.parametrize("kind", ["voronoi", "mikado"])
def test_cudss_factor_on_the_gpu(kind):
    comp, mu, kappa = composite(kind, 1e6, 1e13)
    model = build_model(comp, mu, kappa)
    ref = referee(model)
    cache = FactorCache(policy="always")
    op = StiffnessOperator(model, device="cuda:0")
    w, info = solve_factored(op, GAMMA, method="cudss", cache=cache)
    assert info["method"] == "direct-cudss" and info["iterations"] <= 4
    # at μ_i/μ = 1e6 |Π| ≫ H: the referee's Π resolves H only to float64_floor (measured on an H100: the
    # Mikado composite's cuDSS and CPU-SuperLU answers are both ~1.2e-8 off Π*, while their H agree to 4e-14)
    assert abs(energy_error(ref, w)) <= float64_floor(ref)
    # the same engine on the CPU (SciPy SuperLU factor, Warp CPU kernels): the same H
    cpu = StiffnessOperator(model)
    w_cpu, _ = solve_factored(cpu, GAMMA, method="superlu")
    h_gpu = float(op.response(op.asarray(w), GAMMA)[1].sum())
    h_cpu = float(cpu.response(cpu.asarray(w_cpu), GAMMA)[1].sum())
    assert abs(h_gpu - h_cpu) <= 1e-10 * h_cpu
    model2 = build_model(dataclasses.replace(comp, mu=comp.mu * 2.0), mu, kappa)  # re-factor on the same plan
    w2, info2 = solve_factored(StiffnessOperator(model2, device="cuda:0"), GAMMA, method="cudss", cache=cache)
    assert cache.counts["analyses"] == 1 and cache.counts["factorisations"] == 2
    ref2 = referee(model2)
    assert abs(energy_error(ref2, w2)) <= float64_floor(ref2)
    # our geometric nested dissection handed to cuDSS as its ordering: same answer
    w3, info3 = solve_factored(StiffnessOperator(model, device="cuda:0"), GAMMA, method="cudss", ordering="geometric")
    assert info3["iterations"] <= 4 and abs(energy_error(ref, w3)) <= float64_floor(ref)


@pytest.mark.skipif(not (_cuda() and have_cudss()), reason="needs a CUDA GPU and nvmath-python with cuDSS")
def test_cudss_float32_factor_is_accurate_or_refused():
    """A float32 factor is only a preconditioner: the float64 CG either certifies the energy to 1e-8, or stops
    with a ConvergenceError, or the float32 Cholesky breaks down and is refused naming the precision (as on
    both paper-scale composites, measured on an H100); it never returns a wrong answer."""
    from warpfibre.errors import ConvergenceError

    comp, mu, kappa = composite("voronoi", 1e3, 1e8)
    model = build_model(comp, mu, kappa)
    try:
        w, info = solve_factored(StiffnessOperator(model, device="cuda:0"), GAMMA, method="cudss",
                                 precision="float32", maxiter=500)
    except ConvergenceError:
        return
    except InputError as e:
        assert "precision='float32'" in str(e)
        return
    assert abs(energy_error(referee(model), w)) <= 1e-8


# ------------------------------------------------------------ the exact referee
@pytest.fixture(scope="module")
def issue_case():
    """The reliability issue's case: Voronoi composite at l_b/l_c = 3e-5, μ_i/μ = 1e6, κ_i/κ = 1e13
    (G_affine/G ≈ 3e11), with its exact (256-bit) solution."""
    from warpfibre.solve.referee import exact_solution

    net = _voronoi()
    kappa = (3e-5 * _lc(net)) ** 2
    model = build_model(net.with_inclusion(length=0.6, angle=0.6, mu=1e6, kappa=1e13 * kappa), 1.0, kappa)
    return model, exact_solution(model, GAMMA)


def test_direct_engine_at_its_float64_floor_beyond_the_trusted_range(issue_case):
    """At G_affine/G ≈ 3e11 (beyond the trusted range ρ ≤ 1e11, and flagged so) the Warp-operator solve sits
    on its float64 floor: 1.7–1.8e-8 of the exact H at rtol 1e-8, 1e-9 and 1e-10 alike (measured with
    numpy 2.4 / scipy 1.17; 2.2e-9 with the earlier SuperLU rounding), because CG's float64 residual
    cannot resolve more, while the Warp operator evaluates the exact w's H to 1e-15. A solve of the
    float64-assembled K is 1e4 times further off (its entries lose the fibres' bending stiffness at the
    inclusion to rounding): it is not a referee."""
    import warnings

    from warpfibre.solve.checks import ResultCheckWarning
    from warpfibre.solve.direct import solve_direct
    from warpfibre.solve.options import DirectOptions
    from warpfibre.solve.shear import solve_model

    model, exact = issue_case
    op = StiffnessOperator(model)
    w, info = solve_factored(op, GAMMA, method="superlu")
    assert abs(exact.energy_error(w)) <= 5e-8, exact.energy_error(w)
    h_warp = float(op.response(op.asarray(w), GAMMA)[1].sum())
    assert abs(h_warp - exact.H) <= 5e-8 * exact.H
    h_exact_w = float(op.response(op.asarray(exact.w), GAMMA)[1].sum())
    assert abs(h_exact_w - exact.H) <= 1e-13 * exact.H  # the operator is exact; the floor is the solve's
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResultCheckWarning)  # beyond the trusted range of the force moduli
        res = solve_model(model, GAMMA, solver=DirectOptions(method="superlu"), outputs=())
    assert res.solver["method"] == "direct-superlu-nd" and "beyond-trusted-range" in res.status
    assert abs(res.energy.total - exact.H) <= 5e-8 * exact.H
    ke = op.element_matrices()
    k, f = assemble_stiffness(model, ke), assemble_load(model, ke, GAMMA)
    w_assembled, _ = solve_direct(k, f, factor=factorize(k, "superlu", coords=model.dof_coordinates()))
    assert exact.energy_error(w_assembled) > 1e-5  # 3e-4 measured: the assembled problem is another problem


@pytest.mark.parametrize("name", ["voronoi_lb1e-3", "voronoi_lb1e-5", "incl_mu1e3_k1e11", "incl_mu1e6_k1e13",
                                  "short_segment", "mikado_hinged", "mikado_welded_incl", "lees_edwards"])
def test_hard_cases_direct_engine_within_1e8_of_the_exact_solution(name):
    """Every hard case (tests/solve/test_hard_cases.py): the direct engine's H within 1e-8 of the exact H."""
    from tests._helpers.hard_cases import case

    from warpfibre.solve.referee import exact_solution

    model = case(name)
    exact = exact_solution(model, GAMMA)
    op = StiffnessOperator(model)
    w, info = solve_factored(op, GAMMA, method="superlu")
    h = float(op.response(op.asarray(w), GAMMA)[1].sum())
    assert abs(exact.energy_error(w)) <= 1e-8 and abs(h - exact.H) <= 1e-8 * exact.H, (name, exact.energy_error(w))


def test_sweep_operator_shares_the_dof_map_and_matches_a_fresh_one():
    """FactorCache.operator: a with_materials model reuses the device DOF map and affine field, and applies
    exactly the K a freshly uploaded operator does; another geometry gets its own arrays."""
    from warpfibre.model.network_model import with_materials

    comp, mu, kappa = composite("voronoi", 1e3, 1e11)
    model = build_model(comp, mu, kappa)
    cache = FactorCache()
    op1 = cache.operator(model, "cpu")
    swept = with_materials(model, mu, kappa, (1e4 * mu, 1e9 * kappa))
    op2 = cache.operator(swept, "cpu")
    assert op2.dofs is op1.dofs and op2.affine is op1.affine and op2.geom is not op1.geom
    x = op1.asarray(np.random.default_rng(0).standard_normal(model.n_dof))
    fresh = StiffnessOperator(swept)
    assert np.array_equal(op2.matvec(x, op2.zeros()).numpy(), fresh.matvec(x, fresh.zeros()).numpy())
    assert np.array_equal(op2.residual(x, GAMMA).numpy(), fresh.residual(x, GAMMA).numpy())
    other = build_model(_voronoi(seed=3), mu, kappa)
    op3 = cache.operator(other, "cpu")
    assert op3.dofs is not op2.dofs and op3.n == other.n_dof


class _DenseOperator:
    """A dense SPD K on Warp's CPU device with the operator methods the refinement step uses (test double)."""

    device, precision = "cpu", "float64"

    def __init__(self, k: np.ndarray, f: np.ndarray, affine_energy: float):
        self.k, self.f, self.n, self.affine_energy = k, f, k.shape[0], affine_energy

    def zeros(self):
        import warp as wp

        return wp.zeros(self.n, dtype=wp.float64, device="cpu")

    def asarray(self, x):
        import warp as wp

        return wp.array(np.asarray(x, dtype=np.float64), dtype=wp.float64, device="cpu")

    def load(self, gamma):
        return self.asarray(gamma * self.f)

    def residual(self, x, gamma):
        return self.asarray(gamma * self.f - self.k @ x.numpy())

    def matvec(self, x, y):
        y.assign(self.k @ x.numpy())
        return y

    def response(self, x, gamma):
        return np.zeros((1, 6)), np.array([[self.affine_energy * gamma**2, 0.0, 0.0]])


class _DenseFactor:
    setup_seconds, factor = 0.0, None

    def __init__(self, k0: np.ndarray):
        self.k0inv = np.linalg.inv(k0)

    def apply(self, r, z):
        z.assign(self.k0inv @ r.numpy())


def test_refinement_refuses_a_factor_stiffer_than_k_in_a_soft_mode():
    """K₀ 100× stiffer than K in one soft mode (still SPD, the kind of error extreme contrast leaves in a
    factor): the energy of the correction then underestimates the error 100-fold and the residual barely
    grows, so only the step test (α = r₁·z / zᵀKz ≠ 1) can refuse; a factor of K itself is accepted."""
    from warpfibre.solve.factor import _refined_solve
    from warpfibre.solve.pcg import ShearEnergy

    rng = np.random.default_rng(5)
    q, _ = np.linalg.qr(rng.standard_normal((50, 50)))
    lam = np.geomspace(1.0, 1e3, 50)
    lam[0] = 1e-6  # the soft mode
    lam0 = lam.copy()
    lam0[0] = 1e-4  # the factor is 100× stiffer there
    k, k0 = (q * lam) @ q.T, (q * lam0) @ q.T
    f = q @ (np.r_[1e-6, np.ones(49)])  # a small load on the soft mode
    op = _DenseOperator(k, f, affine_energy=1e6)
    rtol = 1e-8
    # the checks without the step test would accept: the correction's energy is below rtol·E ...
    w_star = np.linalg.solve(k, GAMMA * f)
    x1 = np.linalg.solve(k0, GAMMA * f)
    r1 = GAMMA * f - k @ x1
    z = np.linalg.solve(k0, r1)
    pi_star = -0.5 * float(w_star @ (GAMMA * f))
    eref = ShearEnergy.of(op, GAMMA)(pi_star)
    assert 0.5 * r1 @ z <= rtol * eref
    assert np.linalg.norm(GAMMA * f - k @ (x1 + z)) <= 10.0 * np.linalg.norm(r1)
    # ... while the true error of the refined answer is far above it
    e = x1 + z - w_star
    assert 0.5 * e @ (k @ e) > 10.0 * rtol * eref
    assert _refined_solve(op, _DenseFactor(k0), GAMMA, rtol) is None
    w, info = _refined_solve(op, _DenseFactor(k), GAMMA, rtol)
    e = w - w_star
    assert 0.5 * e @ (k @ e) <= rtol * eref and info["energy_error_estimate"] <= rtol


def test_auto_picks_pcg_where_the_cuda_factor_would_not_fit(monkeypatch):
    """On a GPU with cuDSS, auto's choice follows the factor's estimated memory against the device's free
    memory (a stand-in device: the decision, not the GPU, is under test), and says why."""
    import types

    import warpfibre.solve.factor as factor_mod
    import warpfibre.solve.shear as shear_mod
    from warpfibre.solve.footprint import factor_bytes
    from warpfibre.solve.shear import DEVICE_FACTOR_SHARE, solver_choice

    comp, mu, kappa = composite("voronoi", 1e3, 1e11)
    model = build_model(comp, mu, kappa)
    need = factor_bytes(model.n_dof, "cudss", round(2.0 * model.n_segments / model.network.n_nodes))
    monkeypatch.setattr(factor_mod, "have_cudss", lambda: True)
    for free, expected in ((3.0 * need / DEVICE_FACTOR_SHARE, "direct"), (0.5 * need / DEVICE_FACTOR_SHARE, "pcg")):
        gpu = types.SimpleNamespace(is_cuda=True, free_memory=free)
        monkeypatch.setattr(shear_mod.wp, "get_device", lambda d, gpu=gpu: gpu)
        solver, why = solver_choice(model, "cuda:0")
        assert solver == expected, (free, why)
    assert "GB free on cuda:0" in why and f"{model.n_dof:,} DOF" in why
    monkeypatch.undo()
    assert solver_choice(model, "cpu") == ("direct", "the direct solve (float64)")
    assert solver_choice(model, "cpu", "float32")[0] == "pcg"


def test_an_order_carried_from_the_base_network_fits_the_composite():
    """carried_order: the base's elimination order mapped to the composite's DOFs (the inclusion's DOFs last)
    is a permutation, keeps the base DOFs in the base's relative order, and — used as the composite's fill
    order — gives a factor about as sparse as a fresh order of the composite (SuperLU as the measure)."""
    import scipy.sparse.linalg as spla

    from warpfibre.solve.ordering import carried_order, nested_dissection

    base = _voronoi(n=600)
    kappa = (1e-3 * _lc(base)) ** 2
    comp = base.with_inclusion(length=0.6, angle=0.6, mu=1e3, kappa=1e11 * kappa)
    bm, cm = build_model(base, 1.0, kappa), build_model(comp, 1.0, kappa)

    def k_of(m):
        return assemble_stiffness(m, StiffnessOperator(m).element_matrices()).tocsc()

    kb, kc = k_of(bm), k_of(cm)
    base_order = nested_dissection(bm.dof_coordinates(), kb)
    order = carried_order(bm, base_order, cm)
    assert np.array_equal(np.sort(order), np.arange(cm.n_dof))
    n_new = cm.n_dof - bm.n_dof
    assert n_new > 0
    # the first n_base entries are the base's DOFs in the base's order (same node positions), the added ones last
    cx, bx = cm.dof_coordinates()[order[:-n_new]], bm.dof_coordinates()[base_order]
    assert np.array_equal(cx, bx)

    def fill(k, p):
        kp = k[p][:, p].tocsc()
        lu = spla.splu(kp, permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        return lu.L.nnz + lu.U.nnz

    fresh = fill(kc, nested_dissection(cm.dof_coordinates(), kc))
    assert fill(kc, order) <= 1.5 * fresh, (fill(kc, order), fresh)
    with pytest.raises(InputError, match="base_order"):
        carried_order(bm, base_order[:-1], cm)


def test_device_assembled_tangent_equals_the_host_assembly():
    """The cuDSS tangent path's assembly, run on the CPU device: the segment tangents K_T,s at a sheared
    state gathered into K's CSR pattern, plus a shift σ diag(D), equal the host assembly of the symmetric
    parts (SciPy) to the rounding of each row's largest entry."""
    from warpfibre.solve.corotational import CorotationalOperator

    comp, mu, kappa = composite("voronoi", 1e3, 1e11)
    model = build_model(comp, mu, kappa)
    op = CorotationalOperator(model)
    x = 1e-3 * np.random.default_rng(3).standard_normal(model.n_dof)
    T = op.tangent(x, 0.05)
    d = np.abs(np.random.default_rng(4).standard_normal(model.n_dof)) + 0.1
    T.set_shift(1e-3, d)
    import scipy.sparse as sp
    import warp as wp

    ke = T.element_matrices()
    k_ref = (assemble_stiffness(model, 0.5 * (ke + ke.transpose(0, 2, 1))) + sp.diags(1e-3 * d)).tocsr()
    k_ref.sort_indices()
    dp = DevicePattern(StiffnessPattern.build(model), "cpu")
    values = dp.add_diagonal(dp.gather(wp.array(ke, dtype=wp.float64, device="cpu")), T.sigma, T.shift_diag).numpy()
    assert np.array_equal(dp.pattern.indptr, k_ref.indptr) and np.array_equal(dp.pattern.indices, k_ref.indices)
    scale = np.repeat(np.abs(k_ref).max(axis=1).toarray().ravel(), np.diff(k_ref.indptr))
    assert np.all(np.abs(values - k_ref.data) <= 1e-14 * scale)
    # the shift's diagonal given as T's device copy (what the cuDSS tangent path passes): the same values
    again = dp.add_diagonal(dp.gather(wp.array(ke, dtype=wp.float64, device="cpu")), T.sigma, T._diag).numpy()
    assert np.array_equal(again, values)


def test_a_direct_solve_frees_the_factor_it_made_and_keeps_a_sweeps(monkeypatch):
    """A solve given no FactorCache releases its own factor before returning (a cuDSS factor's device
    memory is released by nothing else: a study's base solves leaked 1.8 GB per worker on a GPU); a
    sweep's cache keeps its factor for the next point."""
    import warpfibre.solve.factor as F

    freed = []
    real = F.FactorCache.free
    monkeypatch.setattr(F.FactorCache, "free", lambda self: freed.append(len(self._entries)) or real(self))
    comp, mu, kappa = composite("voronoi", 1e3, 1e11)
    op = StiffnessOperator(build_model(comp, mu, kappa))
    w, _ = solve_factored(op, GAMMA, method="superlu")
    assert freed == [1]
    cache = FactorCache()
    w2, _ = solve_factored(op, GAMMA, method="superlu", cache=cache)
    assert freed == [1] and len(cache._entries) == 1
    np.testing.assert_array_equal(w, w2)


def test_a_cudss_factor_whose_analysis_fails_frees_its_solver(monkeypatch):
    """A cuDSS factor whose analysis (or first factorisation) raises — the device out of memory, say — frees
    the nvmath solver it made before the error propagates: no one else holds it, and nvmath-python releases
    device memory only in free(). CuPy, nvmath and the Warp stream are stand-ins here (no GPU)."""
    import contextlib
    import sys
    import types

    import warpfibre.solve.factor as F

    made = []

    class Solver:
        def __init__(self, a, b, options=None, stream=None):
            self.freed = False
            made.append(self)

        def plan(self, stream=None):
            raise RuntimeError("CUDSS_STATUS_ALLOC_FAILED")

        def free(self):
            self.freed = True

    enum = types.SimpleNamespace(SPD="spd", FULL="full")
    nvmath_adv = types.ModuleType("nvmath.sparse.advanced")
    nvmath_adv.DirectSolver = Solver
    nvmath_adv.DirectSolverOptions = lambda **kw: kw
    nvmath_adv.DirectSolverMatrixType = nvmath_adv.DirectSolverMatrixViewType = enum
    pool = types.SimpleNamespace(free_all_blocks=lambda: None)
    cupy = types.ModuleType("cupy")
    cupy.cuda = types.SimpleNamespace(ExternalStream=lambda ptr: contextlib.nullcontext())
    cupy.asarray = np.asarray
    cupy.zeros = np.zeros
    cupy.get_default_memory_pool = lambda: pool
    cupyx_sparse = types.ModuleType("cupyx.scipy.sparse")
    cupyx_sparse.csr_matrix = lambda args, shape: args
    for name, mod in {"cupy": cupy, "cupyx": types.ModuleType("cupyx"), "cupyx.scipy": types.ModuleType("cupyx.scipy"),
                      "cupyx.scipy.sparse": cupyx_sparse, "nvmath": types.ModuleType("nvmath"),
                      "nvmath.sparse": types.ModuleType("nvmath.sparse"), "nvmath.sparse.advanced": nvmath_adv}.items():
        monkeypatch.setitem(sys.modules, name, mod)
    monkeypatch.setattr(F.wp, "get_stream", lambda device: types.SimpleNamespace(cuda_stream=0))
    monkeypatch.setattr(F, "cudss_threading_lib", lambda: None)

    comp, mu, kappa = composite("voronoi", 1e3, 1e11)
    dp = DevicePattern.build(build_model(comp, mu, kappa), "cpu")
    values = dp.assemble(StiffnessOperator(build_model(comp, mu, kappa)).geom)
    with pytest.raises(RuntimeError, match="ALLOC_FAILED"):
        F.CudssFactor(dp, values)
    assert len(made) == 1 and made[0].freed
