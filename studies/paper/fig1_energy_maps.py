"""Seed Figs. 1 and 4: base-fibre energy H/H_total around a stiff inclusion at θ_i = π/4.

Fig. 1: total base energy maps, Voronoi and Mikado. Fig. 4: Mikado stretch and
bend maps. Maps are realisation-averaged, in the frame centred on the
inclusion (unrotated, positions in units of the measured l_c). Headline
numbers: the base energy per unit fibre length near the inclusion tips and
along its body, relative to the far field (> 0.35 L_i from the inclusion).

    python studies/paper/fig1_energy_maps.py --scale small --out results/fig1
"""

from __future__ import annotations

import functools

import numpy as np

import _common as C

PARTS = {"total": [0, 1, 2], "stretch": [0], "bend": [1]}


def energy_hook(solve, bins, extent):
    """Per solve: tip/body ratios and the binned base-energy map (sums, counts) of each part."""
    from warpfibre.analysis import segment_energy_map

    net, e = solve.network, solve.result.segment_energy
    base = net.family == 0
    mid, ell = net.segment_midpoints()[base], net.segment_lengths()[base]
    out = {}
    for part, cols in PARTS.items():
        r = C.region_ratios(net, e[base][:, cols].sum(axis=1), mid, ell)
        out[f"{part}_ratios"] = np.array([r["tips"], r["body"]])
        fm = segment_energy_map([(net, e)], bins=bins, extent=extent, part=part)
        out[f"{part}_sum"], out[f"{part}_counts"] = fm.total, fm.counts
    out["x_edges"], out["y_edges"] = fm.x_edges, fm.y_edges
    return out


def main(argv=None):
    args = C.parse_args("fig1_energy_maps", __doc__.splitlines()[0], argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    scene = C.load(args)
    print(scene.summary())
    hook = functools.partial(energy_hook, bins=C.map_bins(args), extent=C.map_extent(scene))
    st, ds, _ = C.run(scene, args, hooks={"energy_maps": hook})
    wall = C.wall_seconds(st)
    lc = float(np.nanmean(ds["l_c"].values))
    kind_of = [n["kind"] for n in scene.networks]
    per_kind = {}  # kind -> list of per-solve hook results
    for (k, i), r in st.hook_results("energy_maps").items():
        per_kind.setdefault(kind_of[i], []).append(r)
    maps = {(kind, part): C.combine_maps([(r["x_edges"], r["y_edges"], r[f"{part}_sum"], r[f"{part}_counts"])
                                          for r in rs], scale=lc)
            for kind, rs in per_kind.items() for part in PARTS}

    summary = {"wall_seconds": wall, "realisations": scene.n_realisations,
               "device": C.run_device(scene)}
    rows = []
    for kind in per_kind:
        sel = [i for i in range(scene.n_points) if kind_of[i] == kind]
        dh = ds["dH_over_H0"].values[sel].ravel()
        lci = ds["l_c"].values[sel].ravel()
        net = scene.point_config(sel[0])["network_resolved"]
        d = {"dH_H0": C.mean_sem(dh, 0), "W_over_lc": float(np.nanmean(net["width"] / lci)),
             "L_i_over_lc": float(np.nanmean(ds["L_i"].values[sel].ravel() / lci))}
        if kind == "mikado":
            d["L_over_lc"] = float(np.nanmean(net["length"] / lci))
        for part in ("total", "stretch", "bend"):
            for j, reg in enumerate(("tips", "body")):
                d[f"{part}_{reg}"] = C.mean_sem([r[f"{part}_ratios"][j] for r in per_kind[kind]], 0)
            rows.append([kind, part, "%.2f ± %.2f" % d[f"{part}_tips"], "%.3f ± %.3f" % d[f"{part}_body"]])
        summary[kind] = d
    C.print_table("base energy per fibre length, relative to the far field (mean ± s.e.m. over realisations)",
                  ["network", "part", "tips (r < 0.1 L_i)", "body (|x|<0.3 L_i, |y|<0.05 L_i)"], rows)

    # figure: Fig. 1 (total, both) + Fig. 4 (Mikado stretch, bend)
    panels = [(k, "total") for k in ("voronoi", "mikado") if k in per_kind] + [("mikado", "stretch"), ("mikado", "bend")]
    panels = [p for p in panels if p in maps]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.8), squeeze=False)
    for ax, (kind, part) in zip(axes[0], panels):
        fm = maps[kind, part]
        vmax = float(np.nanmax(fm.total))
        fm.plot(ax=ax, field="total", log=True, cmap="viridis", norm=LogNorm(vmax * 1e-3, vmax))
        inc_half = 0.5 * summary[kind]["L_i_over_lc"]
        c = np.cos(np.pi / 4) * inc_half
        ax.plot([-c, c], [-c, c], "w-", lw=0.8, alpha=0.7)
        ax.set_title(f"{kind}: {part} H/H_total per bin", fontsize=9)
        ax.set_xlabel("x / l_c")
        ax.set_ylabel("y / l_c")
        ax.set_aspect("equal")
    fig.suptitle(f"θ_i = π/4, {scene.n_realisations} realisations (Fig. 1: total; Fig. 4: Mikado stretch/bend)", fontsize=9)
    fig.tight_layout()
    C.save_figure(fig, args.out, "fig1_energy_maps")
    data = {}
    for (kind, part), fm in maps.items():
        data[f"{kind}_{part}_total"] = (("x", "y"), fm.total)
        data[f"{kind}_{part}_mean"] = (("x", "y"), fm.mean)
        data[f"{kind}_{part}_counts"] = (("x", "y"), fm.counts)
    fm = next(iter(maps.values()))
    data["x_centres_over_lc"] = (("x",), fm.x_centres)
    data["y_centres_over_lc"] = (("y",), fm.y_centres)
    C.write_analysis(st, "maps", data, {"field": "base segment energy / realisation total, summed per bin, "
                                                  "averaged over realisations", "frame": "inclusion centre, unrotated"})
    C.write_summary(args.out, "fig1_energy_maps", summary)
    print(f"\nwall time {wall:.1f} s; store {st.path}; figure {args.out / 'fig1_energy_maps.png'}")
    return summary


if __name__ == "__main__":
    main()
