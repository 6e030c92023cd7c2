"""Seed Fig. 3: nonaffine displacement |U − U_aff|/(γW) maps for θ_i = 0, π/8, π/4, 3π/8.

Realisation-averaged maps of the base-network cross-links in the frame centred
on the inclusion. Headline numbers per angle: the nodal nonaffinity near the
inclusion tips relative to the far field, and the mean nonaffinity within
0.6 L_i of the inclusion centre, with and without the inclusion (same base
network).

    python studies/paper/fig3_nonaffine_maps.py --scale small --out results/fig3
"""

from __future__ import annotations

import functools

import numpy as np

import _common as C


def nonaffine_hook(solve, bins, extent):
    """Per solve: [tips/far field, mean within 0.6 L_i, same without inclusion] and the binned map."""
    from warpfibre.analysis import nonaffine_displacement, nonaffine_map

    res, res0 = solve.result, solve.base
    bc = solve.config["loading"]["boundary"]
    net = res.model.network
    na = nonaffine_displacement(net, res.displacement, res.gamma, bc)
    keep = np.zeros(net.n_nodes, bool)
    keep[net.segments[net.family == 0].ravel()] = True
    keep &= np.asarray(net.wall) == 0
    r = C.region_ratios(net, na[keep], net.nodes[keep], np.ones(keep.sum()))
    p, L_i = C.inclusion_frame(net, net.nodes[keep])
    near = np.hypot(p[:, 0], p[:, 1]) < 0.6 * L_i
    n0 = res0.model.network
    na0 = nonaffine_displacement(n0, res0.displacement, res0.gamma, bc)
    p0, _ = C.inclusion_frame(net, n0.nodes)  # same centre and angle as the composite
    near0 = (np.hypot(p0[:, 0], p0[:, 1]) < 0.6 * L_i) & (np.asarray(n0.wall) == 0)
    fm = nonaffine_map([(net, res.displacement, res.gamma, bc)], bins=bins, extent=extent, exclude_walls=True)
    return {"stats": np.array([r["tips"], na[keep][near].mean(), na0[near0].mean()]),
            "sum": fm.total, "counts": fm.counts, "x_edges": fm.x_edges, "y_edges": fm.y_edges}


def main(argv=None):
    args = C.parse_args("fig3_nonaffine_maps", __doc__.splitlines()[0], argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scene = C.load(args)
    print(scene.summary())
    hook = functools.partial(nonaffine_hook, bins=C.map_bins(args), extent=C.map_extent(scene))
    st, ds, _ = C.run(scene, args, hooks={"nonaffine_maps": hook})
    wall = C.wall_seconds(st)
    samples, stats = {}, {}
    for (k, i), r in st.hook_results("nonaffine_maps").items():
        samples.setdefault(i, []).append((r["x_edges"], r["y_edges"], r["sum"], r["counts"]))
        stats.setdefault(i, []).append(r["stats"])
    lc = float(np.nanmean(ds["l_c"].values))
    cfgs = [scene.point_config(i) for i in range(scene.n_points)]
    kinds = sorted({c["network_resolved"]["kind"] for c in cfgs}, key=["voronoi", "mikado"].index)
    angles = sorted({float(c["inclusion"]["angle_deg"]) for c in cfgs})
    fig, axes = plt.subplots(len(kinds), len(angles), figsize=(3.6 * len(angles), 3.3 * len(kinds)), squeeze=False)
    summary = {"wall_seconds": wall, "realisations": scene.n_realisations,
               "device": C.run_device(scene)}
    rows, data = [], {}
    for r_, kind in enumerate(kinds):
        pts = [i for i, c in enumerate(cfgs) if c["network_resolved"]["kind"] == kind]
        maps = {i: C.combine_maps(samples[i], scale=lc) for i in pts}
        vmax = max(float(np.nanpercentile(m.mean, 99)) for m in maps.values())
        summary[kind] = {"angle_deg": [], "tips_over_far": [], "near_mean": [], "near_mean_base": []}
        for c_, i in enumerate(sorted(pts, key=lambda i: cfgs[i]["inclusion"]["angle_deg"])):
            a = float(cfgs[i]["inclusion"]["angle_deg"])
            s = np.array(stats[i])
            m, e = C.mean_sem(s, axis=0)
            summary[kind]["angle_deg"].append(a)
            summary[kind]["tips_over_far"].append((m[0], e[0]))
            summary[kind]["near_mean"].append((m[1], e[1]))
            summary[kind]["near_mean_base"].append((m[2], e[2]))
            rows.append([kind, f"{a:g}", f"{m[0]:.2f} ± {e[0]:.2f}", f"{m[1]:.3g} ± {e[1]:.2g}", f"{m[2]:.3g} ± {e[2]:.2g}"])
            ax = axes[r_, c_]
            maps[i].plot(ax=ax, field="mean", vmin=0.0, vmax=vmax, cmap="magma")
            hl = 0.5 * float(np.nanmean(ds["L_i"].values[i] / ds["l_c"].values[i]))
            t = np.radians(a)
            ax.plot([-hl * np.cos(t), hl * np.cos(t)], [-hl * np.sin(t), hl * np.sin(t)], "c-", lw=0.8)
            ax.set_title(f"{kind}, θ_i = {a:g}°", fontsize=9)
            ax.set_aspect("equal")
            ax.set_xlabel("x / l_c")
            ax.set_ylabel("y / l_c")
            data[f"{kind}_{a:g}deg_mean"] = (("x", "y"), maps[i].mean)
            data[f"{kind}_{a:g}deg_counts"] = (("x", "y"), maps[i].counts)
        summary[kind]["W_over_lc"] = float(np.nanmean([cfgs[i]["network_resolved"]["width"] / ds["l_c"].values[i] for i in pts]))
        summary[kind]["L_i_over_lc"] = float(np.nanmean([ds["L_i"].values[i] / ds["l_c"].values[i] for i in pts]))
    C.print_table("|U - U_aff|/(gamma W) of base cross-links (mean ± s.e.m. over realisations)",
                  ["network", "θ_i (deg)", "tips / far field", "mean within 0.6 L_i", "same, no inclusion"], rows)
    fig.suptitle(f"|U − U_aff|/(γW), {scene.n_realisations} realisations", fontsize=9)
    fig.tight_layout()
    C.save_figure(fig, args.out, "fig3_nonaffine_maps", dpi=90)
    C.write_analysis(st, "maps", data, {"field": "|U - U_aff|/(gamma W) of base cross-links, mean per bin",
                                        "frame": "inclusion centre, unrotated, units of l_c"})
    C.write_summary(args.out, "fig3_nonaffine_maps", summary)
    print(f"\nwall time {wall:.1f} s; store {st.path}; figure {args.out / 'fig3_nonaffine_maps.png'}")
    return summary


if __name__ == "__main__":
    main()
