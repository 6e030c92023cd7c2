"""Large-strain shear of base networks and their composites (a stiff inclusion): σ(γ), K'(γ), σ_yy(γ), energy split.

For each architecture (Voronoi, Mikado) and realisation, the base network and the same network
with a stiff inclusion are sheared between clamped walls through n strains, log-spaced from
γ_max/100 to γ_max, by the
co-rotational Newton–Krylov solver (docs/nonlinear.md). Reported per strain (mean ± s.e. over
realisations): the secant modulus σ_xy/γ and the differential modulus K' = dσ_xy/dγ (both in
units of the base network's linear modulus G₀), the normal-stress ratio σ_yy/σ_xy (tension
positive), the stretching fraction of the energy, the inclusion's effect on the stress,
δσ/σ = σ_composite/σ_base − 1 (at γ → 0 this is the linear study's δH/H₀), and the largest
segment rotation relative to its chord, max |θ_l| (the co-rotational element's validity
indicator: it must stay small). Snap-throughs are gone through (``allow_jumps``) and listed.

    python studies/large_strain.py --scale tiny|small --out results/large_strain

tiny: seconds (a smoke test); small: minutes on a CPU. --pieces N models every segment as N
co-rotated elements with real interior nodes (default 1: the linear model's condensed chain),
the refinement to use where max|θ_l| grows beyond a few tenths of a radian. Writes
large_strain.png/.pdf and large_strain_summary.json into --out.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

SCALES = {
    # Voronoi seeds, Mikado L/l_c (box width 2.2 L), realisations, γ_max, strain points
    "tiny": {"voronoi_seeds": 40, "mikado_l_over_lc": 10.0, "realisations": 1,
             "gamma_max": 0.1, "points": 4},
    "small": {"voronoi_seeds": 400, "mikado_l_over_lc": 10.0, "realisations": 4,
              "gamma_max": 0.5, "points": 20},
}
MATERIALS = {"lb_over_lc": 1e-2, "mu_ratio": 1e2, "kappa_ratio": 1e3}  # base l_b/l_c; inclusion μ_i/μ, κ_i/κ
INCLUSION = {"length_over_width": 0.5, "angle": 0.785}


def _networks(kind: str, scale: dict, seed: int):
    """(base network, its mean segment length l_c) of one realisation."""
    import warpfibre as wf
    from warpfibre.geometry.mikado import n_fibres_for

    if kind == "voronoi":
        net = wf.voronoi(n_seeds=scale["voronoi_seeds"], width=1.0, seed=seed)
    else:
        ratio = 2.2  # box width / fibre length
        net = wf.mikado(n_fibres=n_fibres_for(scale["mikado_l_over_lc"], ratio), length=1.0 / ratio, width=1.0,
                        seed=seed)
    return net, float(net.segment_lengths().mean())


def _path(net, kappa: float, gammas, composite: bool, kappa_i: float, mu_i: float, pieces: int):
    import warpfibre as wf
    from warpfibre.model.interior import explicit_interior_network

    if composite:
        net = net.with_inclusion(length=INCLUSION["length_over_width"] * net.width, angle=INCLUSION["angle"],
                                 mu=mu_i, kappa=kappa_i)
    element = {}
    if pieces > 1:  # every segment as `pieces` co-rotated elements with real interior nodes
        net = explicit_interior_network(net.cut_walls(), pieces)
        element = {"elements_per_segment": 1}
    lin = wf.shear(net, gamma=1e-6, mu=1.0, kappa=kappa, outputs=(), **element)
    # snap-throughs of single fibres happen in sparse networks: gone through and counted, not fatal
    res = wf.large_shear(net, gammas, mu=1.0, kappa=kappa, options=wf.PathOptions(allow_jumps=True, outputs=()),
                         **element)
    return res, lin.G


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(prog="studies/large_strain.py", description=__doc__.splitlines()[0])
    p.add_argument("--scale", choices=sorted(SCALES), default="small")
    p.add_argument("--out", default="results/large_strain", help="output folder (figure + summary)")
    p.add_argument("--pieces", type=int, default=1,
                   help="co-rotated elements per segment (real interior nodes; the b21 chain of the linear model "
                        "condensed otherwise): refine when max|θ_l| grows large")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scale = SCALES[args.scale]
    from warpfibre.solve.nonlinear import strain_steps

    gammas = strain_steps(scale["gamma_max"], scale["points"], gamma_min=scale["gamma_max"] / 100.0)
    t0 = time.perf_counter()
    if args.pieces < 1:
        p.error(f"--pieces {args.pieces}: must be >= 1")
    summary = {"scale": args.scale, "pieces": args.pieces, "gamma": gammas, "materials": MATERIALS, "inclusion": INCLUSION, "sets": {}}
    curves = {}
    for kind in ("voronoi", "mikado"):
        rows = {k: [] for k in ("secant", "tangent", "normal", "stretch", "secant_c", "tangent_c", "effect",
                                "local_rotation")}
        failed, jumps = [], []
        for r in range(scale["realisations"]):
            net, lc = _networks(kind, scale, seed=1 + r)
            kappa = (MATERIALS["lb_over_lc"] * lc) ** 2
            try:
                base, G0 = _path(net, kappa, gammas, False, 0.0, 0.0, args.pieces)
                comp, _ = _path(net, kappa, gammas, True, MATERIALS["kappa_ratio"] * kappa, MATERIALS["mu_ratio"],
                                args.pieces)
            except Exception as e:  # a path that ends (snap-through, mechanism) is reported, not averaged
                failed.append({"realisation": r, "error": f"{type(e).__name__}: {str(e)[:300]}"})
                continue
            rows["secant"].append(base.sigma_xy / gammas / G0)
            rows["tangent"].append(base.modulus / G0)
            rows["normal"].append(base.sigma_yy / base.sigma_xy)
            rows["stretch"].append(base.energy_parts()["stretch"] / base.energy_total)
            rows["secant_c"].append(comp.sigma_xy / gammas / G0)
            rows["tangent_c"].append(comp.modulus / G0)
            rows["effect"].append(comp.sigma_xy / base.sigma_xy - 1.0)
            rows["local_rotation"].append(np.maximum(base.local_rotation, comp.local_rotation))
            for which, res in (("base", base), ("composite", comp)):
                jumps += [{"realisation": r, "network": which, **j} for st in res.steps for j in st["jumps"]]
        stats = {}
        for k, v in rows.items():
            a = np.array(v)
            n = a.shape[0]
            stats[k] = (a.mean(axis=0) if n else np.full(gammas.size, np.nan),
                        a.std(axis=0, ddof=1) / np.sqrt(n) if n > 1 else np.zeros(gammas.size))
        curves[kind] = stats
        summary["sets"][kind] = {"realisations_ok": len(rows["secant"]), "failed": failed, "jumps": jumps,
                                 **{k: {"mean": m, "sem": s} for k, (m, s) in stats.items()}}
    summary["wall_seconds"] = time.perf_counter() - t0

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 4, figsize=(16, 3.6))
    for kind, st in curves.items():
        for key, style, lab in (("secant", "-", "σ/γ base"), ("tangent", "--", "K' base"),
                                ("secant_c", "-", "σ/γ composite"), ("tangent_c", "--", "K' composite")):
            m, s = st[key]
            axs[0].plot(gammas, m, style, marker="o" if key.endswith("_c") else None, ms=3, label=f"{kind}: {lab}")
        for ax, key in ((axs[1], "normal"), (axs[2], "stretch"), (axs[3], "effect")):
            m, s = st[key]
            ax.errorbar(gammas, m, s, fmt="o-", ms=3, capsize=2, label=kind)
    axs[0].set(xscale="log", yscale="log", xlabel="γ", ylabel="modulus / G₀", title="secant σ/γ and differential K'")
    axs[1].set(xscale="log", xlabel="γ", ylabel="σ_yy / σ_xy", title="normal stress (tension > 0)")
    axs[2].set(xscale="log", xlabel="γ", ylabel="stretch / W", title="stretching fraction of the energy")
    axs[3].set(xscale="log", xlabel="γ", ylabel="δσ/σ", title="inclusion effect on the stress")
    for ax in axs:
        ax.legend(fontsize=7)
    fig.tight_layout()
    for ext in ("png", "pdf"):
        fig.savefig(out / f"large_strain.{ext}", dpi=110, bbox_inches="tight")
    from warpfibre.checks import jsonable

    (out / "large_strain_summary.json").write_text(json.dumps(jsonable(summary), indent=2))
    if not args.quiet:
        print(f"large-strain shear ({args.scale}), {summary['wall_seconds']:.1f} s")
        print("  kind     γ      σ/(γG₀)   K'/G₀    σ_yy/σ_xy  stretch  δσ/σ      max|θ_l|")
        for kind, st in curves.items():
            for j in range(gammas.size):
                vals = [st[k][0][j] for k in ("secant", "tangent", "normal", "stretch", "effect", "local_rotation")]
                print(f"  {kind:8s} {gammas[j]:.3f}  " + "  ".join(f"{v:8.4g}" for v in vals))
            print(f"  {kind}: {len(summary['sets'][kind]['jumps'])} jump(s), "
                  f"{len(summary['sets'][kind]['failed'])} failed realisation(s)")
    return summary


if __name__ == "__main__":
    main()
