"""Seed Fig. 2: angular nonaffinity Γ(r) = ⟨δθ²(r)⟩/γ² of base networks at several l_b/l_c.

Interior cross-link pairs (random pairs per r bin, minimum image in x), per
realisation; curves are realisation means ± s.e.m. Headline numbers: Γ at the
segment scale (r ≈ l_c) and at r = 2L (an inclusion twice the Mikado fibre
length), Mikado / Voronoi ratio, with G/G_aff of each network.

    python studies/paper/fig2_nonaffinity.py --scale small --out results/fig2
"""

from __future__ import annotations

import numpy as np

import _common as C


def delta_theta_hook(solve):
    """Γ(r) of one solve: interior cross-links, outputs.delta_theta_pairs random pairs in each r bin."""
    from warpfibre.analysis import angular_nonaffinity
    from warpfibre.scene import delta_theta_edges

    res, o = solve.result, solve.config["outputs"]
    net = res.model.network
    n_pairs = int(o["delta_theta_pairs"]) or None
    an = angular_nonaffinity(net, res.displacement, res.gamma, delta_theta_edges(o) * solve.scalars["l_c"],
                             n_pairs=n_pairs, seed=solve.seed, nodes=np.asarray(net.wall) == 0,
                             boundary=solve.config["loading"]["boundary"], per_bin=n_pairs is not None)
    return {"gamma_r": an.gamma_r, "counts": an.counts}


def main(argv=None):
    args = C.parse_args("fig2_nonaffinity", __doc__.splitlines()[0], argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from warpfibre.scene import delta_theta_edges

    scene = C.load(args)
    print(scene.summary())
    st, ds, _ = C.run(scene, args, hooks={"delta_theta": delta_theta_hook})
    wall = C.wall_seconds(st)
    cfgs = [scene.point_config(i) for i in range(scene.n_points)]
    e = delta_theta_edges(scene.data["outputs"])
    rc = np.sqrt(e[1:] * e[:-1])  # geometric bin centres, r / l_c
    g = np.full((scene.n_points, scene.n_realisations, len(rc)), np.nan)  # (point, realisation, r_bin)
    for (k, i), r in st.hook_results("delta_theta").items():
        g[i, k] = r["gamma_r"]
    m, s = C.mean_sem(g, axis=1)
    Gr = ds["G_over_affine"].values
    summary = {"wall_seconds": wall, "realisations": scene.n_realisations,
               "device": C.run_device(scene), "r_over_lc": rc, "points": []}
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    rows = []
    L_lc = None
    for i, c in enumerate(cfgs):
        kind = c["network_resolved"]["kind"]
        lb = c["materials"]["lb_over_lc"]
        lc = float(np.nanmean(ds["l_c"].values[i]))
        ga, ga_e = C.mean_sem(Gr[i], 0)
        if kind == "mikado":
            L_lc = c["network_resolved"]["length"] / lc
        ax = axes[0 if kind == "voronoi" else 1]
        ax.errorbar(rc, m[i], s[i], fmt="o-", ms=3, capsize=2, label=f"l_b/l_c={lb:g}, G/G_aff={ga:.2g}")
        i1 = int(np.argmin(np.abs(np.log(rc / 1.0))))
        i2 = int(np.argmin(np.abs(np.log(rc / (2 * 43.5 if L_lc is None else 2 * L_lc)))))
        summary["points"].append({"kind": kind, "lb_over_lc": lb, "G_over_Gaff": (ga, ga_e), "mean": m[i], "sem": s[i],
                                  "W_over_lc": c["network_resolved"]["width"] / lc,
                                  "Gamma_r_lc": (m[i][i1], s[i][i1]), "r_lc": rc[i1],
                                  "Gamma_r_2L": (m[i][i2], s[i][i2]), "r_2L": rc[i2]})
        rows.append([kind, f"{lb:g}", f"{ga:.3g}", f"{m[i][i1]:.3g} ± {s[i][i1]:.2g} (r={rc[i1]:.2g} l_c)",
                     f"{m[i][i2]:.3g} ± {s[i][i2]:.2g} (r={rc[i2]:.3g} l_c)", f"{c['network_resolved']['width'] / lc:.0f}"])
    for ax, kind in zip(axes, ("voronoi", "mikado")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("r / l_c")
        ax.set_title(f"{kind}, {scene.n_realisations} realisations" + (f", L/l_c={L_lc:.1f}" if kind == "mikado" and L_lc else ""))
        ax.legend(fontsize=7)
    if L_lc:
        axes[1].axvline(2 * L_lc, color="0.6", ls=":", lw=1)
        axes[0].axvline(2 * L_lc, color="0.6", ls=":", lw=1)
    axes[0].set_ylabel("⟨δθ²(r)⟩ / γ²")
    C.print_table("angular nonaffinity <dtheta^2>/gamma^2 (mean ± s.e.m. over realisations)",
                  ["network", "l_b/l_c", "G/G_aff", "Γ at r ≈ l_c", "Γ at r ≈ 2L", "W/l_c"], rows)
    # Mikado/Voronoi at r = 2L: the most nonaffine of each, and the pair with the closest G/G_aff
    pts = summary["points"]
    vor = [p for p in pts if p["kind"] == "voronoi"]
    mik = [p for p in pts if p["kind"] == "mikado"]
    if vor and mik:
        pv, pm = vor[0], mik[0]
        summary["ratio_2L_most_nonaffine"] = pm["Gamma_r_2L"][0] / pv["Gamma_r_2L"][0]
        best = min(((a, b) for a in vor for b in mik),
                   key=lambda ab: abs(np.log(ab[0]["G_over_Gaff"][0] / ab[1]["G_over_Gaff"][0])))
        summary["ratio_2L_matched_G"] = {"voronoi_lb": best[0]["lb_over_lc"], "mikado_lb": best[1]["lb_over_lc"],
                                         "ratio": best[1]["Gamma_r_2L"][0] / best[0]["Gamma_r_2L"][0]}
        summary["mikado_2L_over_voronoi_lc"] = pm["Gamma_r_2L"][0] / pv["Gamma_r_lc"][0]
        print(f"\nMikado/Voronoi Γ at r = 2L (l_b/l_c = {pm['lb_over_lc']:g} vs {pv['lb_over_lc']:g}): "
              f"{summary['ratio_2L_most_nonaffine']:.3g}; at matched G/G_aff ({best[1]['lb_over_lc']:g} vs "
              f"{best[0]['lb_over_lc']:g}): {summary['ratio_2L_matched_G']['ratio']:.3g}; "
              f"Mikado at 2L / Voronoi at l_c: {summary['mikado_2L_over_voronoi_lc']:.3g}")
    fig.tight_layout()
    C.save_figure(fig, args.out, "fig2_nonaffinity")
    C.write_analysis(st, "curves", {"r_over_lc": (("r_bin",), rc), "Gamma_mean": (("point", "r_bin"), m),
                                    "Gamma_sem": (("point", "r_bin"), s)})
    C.write_summary(args.out, "fig2_nonaffinity", summary)
    print(f"\nwall time {wall:.1f} s; store {st.path}; figure {args.out / 'fig2_nonaffinity.png'}")
    return summary


if __name__ == "__main__":
    main()
