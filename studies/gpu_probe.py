"""Paper-scale solves on one GPU: K·u cost vs the bandwidth floor, PCG variants vs direct.

Run on the GPU machine (see BENCHMARKS.md for the recipe)::

    python studies/gpu_probe.py --out OUT_DIR [--cases voronoi,mikado] [--preconditioners block_jacobi,schwarz]

For each paper-scale case (Voronoi 5·10⁴ seeds, l_b/l_c = 1e-3, inclusion
L_i/l_c ≈ 170, μ_i/μ = 1e3, l_b^i/l_b = 1e4; Mikado L/l_c ≈ 43.5, W = 8.3 L,
l_b/l_c = 1e-4, L_i/l_c = 180, l_b^i/l_b = 1e5) it times, side by side in one
run: network generation, model build, the direct solve on this machine's CPU
(the referee, and the ratio), the Warp K·u product in float64 and float32 on
the GPU (median of many launches) against the copy-bandwidth floor, and PCG
with each preconditioner (setup and solve separately; iterations; the energy
error judged by the total potential Π against the direct answer). Writes
``gpu_probe.json`` and ``gpu_probe.md`` to OUT_DIR.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from _bench import cpu_model, median_time
from bench_gpu_schwarz import build_case, direct_reference, potential


def run_case(name: str, preconditioners: list[str], rtol: float, device: str, max_seconds: float,
             small: bool = False) -> dict:
    import warp as wp

    from warpfibre.solve.direct import assemble_load, assemble_stiffness
    from warpfibre.solve.operator import StiffnessOperator
    from warpfibre.solve.pcg import solve_pcg
    from warpfibre.solve.preconditioners import build_preconditioner

    model, info = build_case(name, small=small)  # the cases of bench_gpu_schwarz (same parameters)
    gamma = 1e-5

    # direct referee on this machine's CPU (nested dissection for SuperLU, CHOLMOD where installed)
    op_cpu = StiffnessOperator(model, device=device)  # element matrices on the device (no CPU compiler there)
    ke = op_cpu.element_matrices()
    k = assemble_stiffness(model, ke).tocsr()
    f = assemble_load(model, ke, gamma)
    _, pi_d = direct_reference(k, f, info, model.dof_coordinates())
    print(f"[{name}] n_dof={model.n_dof} direct {info['direct']['method']} {info['direct']['seconds']:.2f}s", flush=True)

    # K·u on the GPU vs bandwidth floor
    sync = lambda: wp.synchronize_device(device)  # noqa: E731
    big = wp.zeros((4 if small else 64) * 1024 * 1024 // 8, dtype=wp.float64, device=device)
    big2 = wp.zeros_like(big)
    t_copy = median_time(lambda: wp.copy(big2, big), 20, sync)
    bandwidth = 2 * big.size * 8 / t_copy
    info["copy_bandwidth_GBps"] = bandwidth / 1e9
    info["matvec"] = {}
    for prec, nbytes in (("float64", 8), ("float32", 4)):
        op = StiffnessOperator(model, device=device, precision=prec)
        x = op.asarray(np.random.default_rng(0).standard_normal(model.n_dof))
        y = op.zeros()
        op.matvec(x, y)
        t_mv = median_time(lambda: op.matvec(x, y), 20 if small else 200, sync)
        m = model.n_segments
        # bytes: dofs (6 int32) + geom (6 T) per segment, gather 6 T, atomic scatter 6 T read+write, y zeroing
        bytes_mv = m * (6 * 4 + 6 * nbytes + 6 * nbytes + 12 * nbytes) + 2 * model.n_dof * nbytes
        info["matvec"][prec] = dict(seconds=t_mv, bytes=bytes_mv, floor_seconds=bytes_mv / bandwidth,
                                    ratio_to_floor=t_mv / (bytes_mv / bandwidth))
        print(f"[{name}] K·u {prec}: {t_mv * 1e6:.1f} us (floor {bytes_mv / bandwidth * 1e6:.1f} us)", flush=True)

    # PCG variants
    info["pcg"] = {}
    op = StiffnessOperator(model, device=device)
    for pre in preconditioners:
        rec: dict = {}
        try:
            t = time.perf_counter()
            P = build_preconditioner(op, pre)
            sync()
            rec["setup_seconds"] = time.perf_counter() - t
            t = time.perf_counter()
            w, pinfo = solve_pcg(op, gamma, rtol=rtol, precond=P,
                                 maxiter=int(max_seconds / 5e-5))
            sync()
            rec["solve_seconds"] = time.perf_counter() - t
            rec["iterations"] = pinfo.get("iterations")
            rec["energy_error_estimate"] = pinfo.get("energy_error_estimate")
            pi = potential(k, f, w)
            rec["potential_gap_rel"] = (pi - pi_d) / abs(pi_d)
            rec["per_iteration_us"] = rec["solve_seconds"] / max(1, rec["iterations"] or 1) * 1e6
        except Exception as e:  # record and go on: the probe must report every variant
            rec["error"] = f"{type(e).__name__}: {str(e)[:300]}"
        info["pcg"][pre] = rec
        print(f"[{name}] pcg {pre}: {rec}", flush=True)
    return info


def to_markdown(results: list[dict], device_name: str, cpu: str) -> str:
    lines = [f"GPU: {device_name}; host CPU: {cpu}", ""]
    lines.append("| case | n_dof | direct (CPU) s | K·u f64 µs (floor) | K·u f32 µs | PCG variant | setup s | solve s | iters | Π gap |")
    lines.append("|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        mv = r["matvec"]
        for pre, p in r["pcg"].items():
            lines.append(
                f"| {r['case']} | {r['n_dof']} | {r['direct']['seconds']:.2f} ({r['direct']['method']}) | "
                f"{mv['float64']['seconds'] * 1e6:.0f} ({mv['float64']['floor_seconds'] * 1e6:.0f}) | "
                f"{mv['float32']['seconds'] * 1e6:.0f} | {pre} | {p.get('setup_seconds', float('nan')):.3f} | "
                f"{p.get('solve_seconds', float('nan')):.3f} | {p.get('iterations', '-')} | "
                f"{p.get('potential_gap_rel', p.get('error', '-'))} |"
            )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/gpu_probe")
    ap.add_argument("--cases", default="voronoi,mikado")
    ap.add_argument("--preconditioners", default="block_jacobi,schwarz")
    ap.add_argument("--rtol", type=float, default=1e-8)
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--small", action="store_true", help="small networks (a quick check of the script)")
    ap.add_argument("--max-seconds", type=float, default=60.0, help="iteration budget per PCG variant (at 50 µs/it)")
    args = ap.parse_args()
    import warp as wp

    from warpfibre.solve.operator import init_warp

    init_warp()
    dev = wp.get_device(args.device)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for case in args.cases.split(","):
        results.append(run_case(case, args.preconditioners.split(","), args.rtol, args.device, args.max_seconds,
                                small=args.small))
        (out / "gpu_probe.json").write_text(json.dumps({"device": dev.name, "cpu": cpu_model(), "results": results},
                                                       indent=1, default=str))
    md = to_markdown(results, dev.name, cpu_model())
    (out / "gpu_probe.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
