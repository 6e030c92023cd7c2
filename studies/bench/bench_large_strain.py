"""A stress–strain curve to large shear on one device: wall time, Newton and CG work per step (not a test).

    python studies/bench/bench_large_strain.py --device cuda:0 --out DIR            # paper-scale Voronoi
    python studies/bench/bench_large_strain.py --device cpu --seeds 2000 --out DIR  # quick CPU check

The base network of the paper-scale Voronoi case (_cases.py: 5·10⁴ seeds, l_b/l_c = 1e-3, clamped walls),
no inclusion, sheared to γ_max = 0.5 through ``--strains`` stored strains (log-spaced from 1e-3) with
``large_shear`` (co-rotational beams, Newton–Krylov with the tangent's sparse factor as preconditioner:
cuDSS on a CUDA device, docs/nonlinear.md), going through single-fibre snap-throughs (``allow_jumps``, as the
study scenes do). Reported: the wall time of the path, and per stored strain
σ_xy, K′, the adaptive sub-steps, Newton iterations, CG iterations, factorisations and jumps it took, beside the
wall time of one linear direct solve of the same network on the same device. Writes DIR/bench_large_strain.json
and .md.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from _bench import cpu_model, fmt
from _cases import base_network, bending_stiffness


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--seeds", type=int, default=50_000, help="Voronoi seeds (paper scale: 5e4)")
    p.add_argument("--gamma-max", type=float, default=0.5)
    p.add_argument("--strains", type=int, default=12, help="stored strains, log-spaced from 1e-3 to --gamma-max")
    p.add_argument("--out", default="bench_large_strain")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from warpfibre.warp_runtime import init_warp

    init_warp()
    import warp as wp

    import warpfibre as wf
    from warpfibre.solve.nonlinear import PathOptions, large_shear

    net = base_network("voronoi", args.seeds, 1)
    kappa, lc = bending_stiffness(net, 1e-3)
    dev_name = wp.get_device(args.device).name if args.device.startswith("cuda") else cpu_model()
    rec = dict(device=args.device, device_name=dev_name, host=cpu_model(), seeds=args.seeds, l_c=lc, kappa=kappa,
               gamma_max=args.gamma_max, warp=wp.config.version)
    for rep in range(2):  # the first: kernel load and cuDSS handle; the second is reported
        t = time.perf_counter()
        lin = wf.shear(net, 1e-5, mu=1.0, kappa=kappa, device=args.device)
        rec["linear_solve_s"] = time.perf_counter() - t
    rec["n_dof"] = int(lin.solver.get("n_dof", -1))
    (out / "bench_large_strain.json").write_text(json.dumps(rec, indent=1, default=str))
    small = base_network("voronoi", 300, 2)  # compiles the co-rotational kernels outside the timing
    large_shear(small, [1e-3, 0.01], mu=1.0, kappa=bending_stiffness(small, 1e-3)[0], device=args.device)
    gammas = np.geomspace(1e-3, args.gamma_max, args.strains)
    # as the study scenes (studies/scenes/large_strain_*.toml): single fibres snap through on the way, and the
    # path goes through those jumps (counted per step) instead of ending at the first
    options = PathOptions(allow_jumps=True)
    t = time.perf_counter()
    try:
        res = large_shear(net, gammas, mu=1.0, kappa=kappa, device=args.device, options=options)
    except wf.ConvergenceError as e:  # the path ended early: report what was reached
        rec.update(path_s=time.perf_counter() - t, stopped=str(e)[:500])
        res = e.history.get("partial")
        if res is None:
            (out / "bench_large_strain.json").write_text(json.dumps(rec, indent=1, default=str))
            raise
    rec.setdefault("path_s", time.perf_counter() - t)
    rec["steps"] = [dict(gamma=float(g), sigma_xy=float(s), K_prime=float(k), **{
        key: st.get(key) for key in ("substeps", "cuts", "newton_iterations", "cg_iterations", "factorisations")},
        jumps=len(st.get("jumps") or []))
        for g, s, k, st in zip(res.gamma, res.sigma_xy, res.modulus, res.steps)]
    tot = {key: int(sum(st[key] or 0 for st in rec["steps"])) for key in
           ("substeps", "newton_iterations", "cg_iterations", "factorisations", "jumps")}
    rec["totals"] = tot
    (out / "bench_large_strain.json").write_text(json.dumps(rec, indent=1, default=str))
    reached = (f"path to γ = {args.gamma_max}" if "stopped" not in rec else
               f"path towards γ = {args.gamma_max}, stopped after γ = {fmt(float(res.gamma[-1]))},")
    lines = [f"# bench_large_strain — {dev_name} (host {rec['host']})", "",
             f"Voronoi {args.seeds} seeds, {rec['n_dof']} DOF, l_b/l_c = 1e-3, walls; {reached} in "
             f"{fmt(rec['path_s'])} s (to the last stored strain: {tot['substeps']} sub-steps, "
             f"{tot['newton_iterations']} Newton, {tot['cg_iterations']} CG iterations, "
             f"{tot['factorisations']} factorisations, {tot['jumps']} jumps); one linear direct solve "
             f"{fmt(rec['linear_solve_s'])} s.", "",
             "| γ | σ_xy | K′ | sub-steps | Newton | CG | factorisations | jumps |", "|---|---|---|---|---|---|---|---|"]
    for st in rec["steps"]:
        lines.append("| " + " | ".join(fmt(st[k]) for k in ("gamma", "sigma_xy", "K_prime", "substeps",
                                                            "newton_iterations", "cg_iterations", "factorisations",
                                                            "jumps")) + " |")
    (out / "bench_large_strain.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
