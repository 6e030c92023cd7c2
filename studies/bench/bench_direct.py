"""Paper-scale direct solves on this CPU, against the speed bars of the brief.

One Mikado realisation (L/l_c ≈ 43.5, W = 8.3 L, l_b/l_c = 1e-4): the base
network plus five inclusion angles (L_i/l_c = 180, μ_i/μ = 1e3,
l_b^i/l_b = 1e5), and one paper-scale Voronoi solve (5·10⁴ seeds,
l_b/l_c = 1e-3). Times generation, model build, factorisation and the
response separately; prints a markdown table naming the CPU.

    python studies/bench_direct.py [--method auto|cholmod|superlu] [--repeat 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from warpfibre.geometry import mikado, n_fibres_for, network_stats, voronoi
from warpfibre.model import build_model
from warpfibre.solve.direct import factorize
from warpfibre.solve.shear import solve_model

from _bench import cpu_model


def mikado_realisation(method: str, seed: int = 1) -> dict:
    t0 = time.perf_counter()
    base = mikado(n_fibres=n_fibres_for(43.5, 8.3), length=1.0, width=8.3, seed=seed)
    lc = network_stats(base).l_c
    kappa = (1e-4 * lc) ** 2
    kappa_i = 1e3 * (1e5 * 1e-4 * lc) ** 2
    t_gen = time.perf_counter() - t0
    solves = []
    for angle in [None, 0.0, np.pi / 8, np.pi / 4, 3 * np.pi / 8, np.pi / 2]:
        net = base if angle is None else base.with_inclusion(length=180 * lc, angle=angle, mu=1e3, kappa=kappa_i)
        model = build_model(net, 1.0, kappa)
        res = solve_model(model, 1e-5, solver="direct", outputs=(), method=method)
        solves.append(res.solver["seconds"])
    return {"total": time.perf_counter() - t0, "generate": t_gen, "n_dof": model.n_dof,
            "n_segments": model.n_segments, "solve_median": float(np.median(solves)), "method": res.solver["method"]}


def voronoi_solve(method: str, seed: int = 1) -> dict:
    t0 = time.perf_counter()
    base = voronoi(n_seeds=50_000, width=1.0, seed=seed)
    lc = network_stats(base).l_c
    t1 = time.perf_counter()
    model = build_model(base, 1.0, (1e-3 * lc) ** 2)
    t2 = time.perf_counter()
    res = solve_model(model, 1e-5, solver="direct", outputs=(), method=method)
    return {"total": time.perf_counter() - t0, "generate": t1 - t0, "build": t2 - t1, "solve": res.solver["seconds"],
            "n_dof": model.n_dof, "method": res.solver["method"]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--method", default="auto")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    factorize  # noqa: B018 - imported for the method names
    mk = [mikado_realisation(args.method, seed=s + 1) for s in range(args.repeat)]
    vo = [voronoi_solve(args.method, seed=s + 1) for s in range(args.repeat)]
    print(f"CPU: {cpu_model()}; medians of {args.repeat} runs")
    print("| case | n_dof | method | generate s | solve s (median) | total s |")
    print("|---|---|---|---|---|---|")
    med = lambda rows, k: float(np.median([r[k] for r in rows]))  # noqa: E731
    print(f"| Mikado realisation (base + 5 angles) | {mk[0]['n_dof']} | {mk[0]['method']} | {med(mk, 'generate'):.2f} | "
          f"{med(mk, 'solve_median'):.2f} per solve | {med(mk, 'total'):.1f} |")
    print(f"| Voronoi 5e4 seeds | {vo[0]['n_dof']} | {vo[0]['method']} | {med(vo, 'generate'):.2f} | "
          f"{med(vo, 'solve'):.2f} | {med(vo, 'total'):.1f} |")


if __name__ == "__main__":
    main()
