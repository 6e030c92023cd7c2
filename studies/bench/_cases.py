"""The benchmark networks: one builder for the composites every benchmark script solves (not a test).

Named cases (:func:`build_composite`, :func:`build_case`): the paper-scale composites of the seed study
(docs/model.md, "Paper-scale sizes") and their small versions. Lengths in units of the box (Voronoi) or
of the fibre length L = 1 (Mikado); μ = 1; κ = μ (l_b/l_c · l_c)² from the *measured* l_c of the base
network; one stiff inclusion through the box centre at θ_i = π/4, L_i = min(L_i/l_c · l_c, 0.45 W),
μ_i/μ = 1e3:

========  =============================================  ========  =======  =========
name      base network (small version)                   l_b/l_c   κ_i/κ    L_i/l_c
========  =============================================  ========  =======  =========
voronoi   5·10⁴ seeds in a unit box (2,000)               1e-3      1e11     170
mikado    L/l_c = 43.5, W = 8.3 L (W = 2.2 L)             1e-4      1e13     180
========  =============================================  ========  =======  =========

``size`` overrides the seed count (Voronoi) or W/L (Mikado). Scripts that need other parameters build
their networks with :func:`base_network` and :func:`composite`, the same two steps.
"""

from __future__ import annotations

import time

import numpy as np

#: name -> (kind, paper size, small size, l_b/l_c, κ_i/κ, L_i/l_c) of the named cases
NAMED = {
    "voronoi": ("voronoi", 50_000, 2_000, 1e-3, 1e11, 170.0),
    "mikado": ("mikado", 8.3, 2.2, 1e-4, 1e13, 180.0),
}


def base_network(kind: str, size: float, seed: int = 1, width: float = 1.0, l_over_lc: float = 43.5):
    """A periodic base network: ``voronoi`` with ``size`` seeds in a box of side ``width``, or ``mikado`` with
    fibres of length 1 in a box of side W = ``size`` (W/L) at the line density that gives L/l_c = ``l_over_lc``."""
    from warpfibre.geometry import mikado, n_fibres_for, voronoi

    if kind == "voronoi":
        return voronoi(n_seeds=int(size), width=width, seed=seed)
    if kind == "mikado":
        wl = float(size)
        return mikado(n_fibres_for(l_over_lc, wl), length=1.0, width=wl, seed=seed)
    raise SystemExit(f"unknown network kind {kind!r} (voronoi, mikado)")


def bending_stiffness(net, lb_over_lc: float, mu: float = 1.0) -> tuple[float, float]:
    """(κ, l_c): the base bending stiffness κ = μ (l_b/l_c · l_c)² from the measured mean segment length l_c."""
    from warpfibre.geometry import network_stats

    lc = network_stats(net).l_c
    return mu * (lb_over_lc * lc) ** 2, lc


def composite(base, lb_over_lc: float, kappa_i_over_kappa: float, li_over_lc: float = np.inf,
              li_max: float = np.inf, mu_i_over_mu: float = 1e3, angle: float = np.pi / 4,
              l_c: float | None = None):
    """(composite, μ, κ, info): ``base`` with one stiff inclusion of length min(``li_over_lc`` l_c, ``li_max``)
    at ``angle`` (radians) through the box centre; μ = 1, κ from :func:`bending_stiffness` (``l_c`` given:
    that l_c instead of measuring it again)."""
    mu = 1.0
    if l_c is None:
        kappa, lc = bending_stiffness(base, lb_over_lc, mu)
    else:
        lc = float(l_c)
        kappa = mu * (lb_over_lc * lc) ** 2
    li = min(li_over_lc * lc, li_max)
    comp = base.with_inclusion(length=li, angle=angle, mu=mu_i_over_mu * mu, kappa=kappa_i_over_kappa * kappa)
    info = dict(l_c=lc, W_over_lc=base.width / lc, L_i_over_lc=li / lc, kappa_i_over_kappa=kappa_i_over_kappa,
                mu_i_over_mu=mu_i_over_mu, lb_over_lc=lb_over_lc)
    return comp, mu, kappa, info


def build_composite(name: str, small: bool, seed: int = 1, size: float | None = None):
    """(composite, μ, κ, info) of the named case ``name`` (table above), or of its small version."""
    if name not in NAMED:
        raise SystemExit(f"--cases: unknown case {name!r} ({', '.join(NAMED)})")
    kind, paper, small_size, lbr, k_ratio, li_lc = NAMED[name]
    t = time.perf_counter()
    base = base_network(kind, size if size else (small_size if small else paper), seed)
    comp, mu, kappa, info = composite(base, lbr, k_ratio, li_over_lc=li_lc, li_max=0.45 * base.width)
    info = dict(case=name, **info, build_seconds=time.perf_counter() - t)
    return comp, mu, kappa, info


def build_case(name: str, small: bool, seed: int = 1, size: float | None = None):
    """(model, info) of :func:`build_composite`'s case, with n_dof and n_segments in info."""
    from warpfibre.model import build_model

    comp, mu, kappa, info = build_composite(name, small, seed, size)
    t = time.perf_counter()
    model = build_model(comp, mu, kappa)
    info.update(n_dof=model.n_dof, n_segments=model.n_segments,
                build_seconds=info["build_seconds"] + time.perf_counter() - t)
    return model, info
