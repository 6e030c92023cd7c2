"""Shared plumbing of the seed-paper studies: scene -> ensemble -> store -> figure.

Every study script is ``python studies/figN_*.py --scale tiny|small|paper --out DIR``.
It loads ``studies/scenes/<study>_<scale>.toml`` (a normal warpfibre scene,
:func:`warpfibre.scene.load_scene`), runs every (sweep point, realisation)
with :func:`run_scene`, writes the zarr results store
(:class:`warpfibre.store.ResultStore`, layout in docs/store.md) to
``DIR/<study>.zarr`` plus an ``analysis`` group with the study's derived
arrays (maps, curves, fits), and saves ``DIR/<study>.png`` / ``.pdf``.

Scene conventions used here (all in the scene schema):

* ``materials.lb_over_lc`` -> kappa = mu (l_b/l_c * l_c)^2 with the *measured*
  l_c of each realisation (:func:`warpfibre.geometry.network_stats`);
* ``inclusion.length_over_lc`` -> L_i = ratio * measured l_c;
* ``inclusion.mu_ratio`` -> mu_i = ratio * mu; ``inclusion.lb_ratio`` ->
  kappa_i = mu_i (ratio * l_b)^2; ``inclusion.kappa_ratio`` -> kappa_i = ratio * kappa;
* realisation k uses geometry seed ``base_seed + k`` at every sweep point, so
  each composite is paired with its own base network (H0 solved once per
  base network and material set, shared across the sweep).

The runner here is a thin serial loop; ``warpfibre.run`` (the package
runner) is used instead when it provides ``run_scene`` (see :func:`run_scene`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from pathlib import Path
from typing import Callable

import numpy as np

HERE = Path(__file__).resolve().parent
SCENES = HERE / "scenes"
SCALES = ("tiny", "small", "paper")


# ------------------------------------------------------------------ CLI
def parse_args(study: str, description: str, argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog=f"studies/{study}.py", description=description)
    p.add_argument("--scale", choices=SCALES, default="small",
                   help="tiny: seconds (smoke test); small: minutes on a CPU; paper: MODEL.md §4 sizes (GPU)")
    p.add_argument("--out", default=f"results/{study}", help="output folder (store + figures)")
    p.add_argument("--scene", default=None, help="scene TOML to use instead of studies/scenes/<study>_<scale>.toml")
    p.add_argument("--device", default=None, help="override solver.device of the scene (cpu, cuda, cuda:N)")
    p.add_argument("--realisations", type=int, default=None, help="override ensemble.realisations")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    a.study = study
    a.out = Path(a.out)
    a.out.mkdir(parents=True, exist_ok=True)
    return a


def scene_path(study: str, scale: str, part: str | None = None) -> Path:
    name = study if part is None else f"{study}_{part}"
    return SCENES / f"{name}_{scale}.toml"


def load(args, part: str | None = None):
    """The study's scene for ``args.scale`` (with the command-line overrides applied)."""
    from warpfibre.scene import load_scene

    path = Path(args.scene) if (args.scene and part is None) else scene_path(args.study, args.scale, part)
    scene = load_scene(path)
    if args.device or args.realisations:
        import tomllib

        raw = tomllib.loads(scene.text)
        if args.device:
            raw.setdefault("solver", {})["device"] = args.device
        if args.realisations:
            raw.setdefault("ensemble", {})["realisations"] = int(args.realisations)
        scene = load_scene(raw, source=str(path))
        object.__setattr__(scene, "text", scene.text or _to_toml_comment(raw))
    return scene


def _to_toml_comment(raw: dict) -> str:
    return "# scene given as a dict (command-line overrides)\n# " + json.dumps(raw)


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip() + f" ({os.cpu_count()} cores)"
    except OSError:
        pass
    return platform.processor() or platform.machine()


def device_name(device: str) -> str:
    if device.startswith("cuda"):
        try:
            import warp as wp

            return str(wp.get_device(device).name)
        except Exception:
            return device
    return cpu_model()


# ------------------------------------------------------------ realising
def build_base(net_cfg: dict, seed: int):
    """The base network of a resolved ``network`` section for one geometry seed."""
    import warpfibre as wf

    kind = net_cfg["kind"]
    if kind == "voronoi":
        return wf.voronoi(n_seeds=net_cfg["n_seeds"], width=net_cfg["width"], height=net_cfg["height"], seed=seed)
    if kind == "mikado":
        return wf.mikado(net_cfg["n_fibres"], net_cfg["length"], net_cfg["width"], net_cfg["height"], seed=seed)
    from warpfibre.geometry import load_network

    return load_network(net_cfg["path"])


def base_kappa(mat: dict, l_c: float) -> float:
    mu = float(mat["mu"])
    if mat.get("kappa") is not None:
        return float(mat["kappa"])
    lb = float(mat["lb"]) if mat.get("lb") is not None else float(mat["lb_over_lc"]) * l_c
    return mu * lb * lb


def inclusion_params(inc: dict, mu: float, kappa: float, l_c: float, net_cfg: dict):
    """(L_i, theta_i, mu_i, kappa_i) of an inclusion section."""
    from warpfibre.scene.scene import inclusion_angle, inclusion_length

    L_i = inclusion_length(inc, l_c, net_cfg)
    th = inclusion_angle(inc)
    mu_i = float(inc["mu"]) if inc.get("mu") is not None else float(inc["mu_ratio"]) * mu
    if inc.get("kappa") is not None:
        kap_i = float(inc["kappa"])
    elif inc.get("kappa_ratio") is not None:
        kap_i = float(inc["kappa_ratio"]) * kappa
    else:
        lb_i = float(inc["lb_ratio"]) * math.sqrt(kappa / mu)
        kap_i = mu_i * lb_i * lb_i
    return L_i, th, mu_i, kap_i


def _solve(net, cfg: dict, mu: float, kappa: float, outputs: tuple[str, ...]):
    import warpfibre as wf

    m, s = cfg["model"], cfg["solver"]
    opts = dict(s.get("options") or {})
    if s.get("rtol") is not None:
        opts["rtol"] = s["rtol"]
    return wf.shear(
        net, gamma=cfg["loading"]["gamma"], mu=mu, kappa=kappa, boundary=cfg["loading"]["boundary"],
        joints=m["joints"], element=m["element"], elements_per_segment=m["elements_per_segment"],
        shear_ratio=m["shear_ratio"], prune_floating=m["prune_floating"], solver=s["method"],
        device=s["device"], precision=s["precision"], outputs=outputs, **opts,
    )


def _energy_table(res) -> np.ndarray:
    e = res.energy
    rows = []
    for fam in (e, e.base, e.inclusion):
        rows.append([fam.stretch + fam.bend + fam.shear, fam.stretch, fam.bend, fam.shear])
    return np.array(rows)


def _delta_theta(res, cfg: dict, l_c: float, seed: int):
    from warpfibre.analysis import angular_nonaffinity
    from warpfibre.scene import delta_theta_edges

    net = res.model.network
    edges = delta_theta_edges(cfg["outputs"]) * l_c
    n_pairs = int(cfg["outputs"]["delta_theta_pairs"]) or None
    an = angular_nonaffinity(net, res.displacement, res.gamma, edges, n_pairs=n_pairs, seed=seed,
                             nodes=np.asarray(net.wall) == 0, boundary=cfg["loading"]["boundary"],
                             per_bin=n_pairs is not None)
    return an


# -------------------------------------------------------------- running
def run_scene(scene, out: Path, hook: Callable | None = None, quiet: bool = False, store_name: str | None = None):
    """Solve every (sweep point, realisation) of ``scene``; write the results store.

    hook(point, realisation, cfg, res, res0, info): called after each solve
    with the composite result ``res`` (or the base result when the scene has
    no inclusion), the paired base result ``res0`` (None without inclusion)
    and ``info`` (l_c, L_i, ...); studies accumulate maps there. Returns
    (store, xarray.Dataset of the root arrays, wall seconds).
    """
    from warpfibre.store import ResultStore

    store_path = Path(out) / f"{store_name or scene.name}.zarr"
    st = ResultStore.prepare(store_path, scene, overwrite=True)
    t_start = time.perf_counter()
    R, P = scene.n_realisations, scene.n_points
    base_cache: dict = {}
    solve_cache: dict = {}
    need = set(scene.outputs)
    for k in range(R):
        seed = scene.seed(k)
        base_cache.clear()
        solve_cache.clear()
        for i in range(P):
            t0 = time.perf_counter()
            cfg = scene.point_config(i)
            ncfg = cfg["network_resolved"]
            nkey = json.dumps(ncfg, sort_keys=True)
            if nkey not in base_cache:
                base = build_base(ncfg, seed)
                from warpfibre.geometry import network_stats

                base_cache[nkey] = (base, network_stats(base).l_c)
            base, l_c = base_cache[nkey]
            mu = float(cfg["materials"]["mu"])
            kappa = base_kappa(cfg["materials"], l_c)
            want = tuple(o for o in ("segment_energy", "displacement") if o in need or
                         (o == "displacement" and need & {"nonaffine", "delta_theta"}))
            if hook is not None:
                want = ("segment_energy", "displacement")
            skey = json.dumps([nkey, cfg["materials"], cfg["loading"], cfg["model"], cfg["solver"]], sort_keys=True)
            inc = cfg.get("inclusion")
            res0, base_s = None, float("nan")
            try:
                if inc is not None:
                    if skey not in solve_cache:
                        tb = time.perf_counter()
                        solve_cache[skey] = (_solve(base, cfg, mu, kappa, want), time.perf_counter() - tb)
                    res0, base_s = solve_cache[skey]
                    L_i, th, mu_i, kap_i = inclusion_params(inc, mu, kappa, l_c, ncfg)
                    net = base.with_inclusion(length=L_i, angle=th, mu=mu_i, kappa=kap_i)
                else:
                    L_i = th = mu_i = kap_i = float("nan")
                    net = base
                res = _solve(net, cfg, mu, kappa, want)
            except Exception as e:  # recorded, the study goes on
                st.write_failure(k, i, f"{type(e).__name__}: {e}")
                if not quiet:
                    print(f"  point {i} realisation {k}: FAILED {type(e).__name__}: {e}")
                continue
            mnet = res.model.network
            sc = {
                "H": res.energy.total, "G": res.G, "G_affine": res.G_affine, "G_over_affine": res.G / res.G_affine,
                "G_stress": res.G_stress, "G_wall": res.G_wall, "l_c": l_c, "kappa": kappa,
                "l_b": math.sqrt(kappa / mu), "n_nodes": mnet.n_nodes, "n_segments": mnet.n_segments,
                "n_dof": res.solver.get("n_dof", -1), "solver_iterations": res.solver.get("iterations", 0),
                "solver_residual": res.solver.get("relative_residual", float("nan")),
                "solver_seconds": res.solver.get("seconds", float("nan")),
            }
            if "energies" in need:
                sc["energy"] = _energy_table(res)
            if inc is not None:
                H0 = res0.energy.total
                sc.update(H0=H0, G0=res0.G, dH_over_H0=(res.energy.total - H0) / H0, L_i=L_i, angle_i=th,
                          mu_i=mu_i, kappa_i=kap_i, n_inclusion_segments=int(np.sum(mnet.family == 1)),
                          base_seconds=base_s)
                if "energies" in need:
                    sc["energy_H0"] = _energy_table(res0)[0]
            info = dict(l_c=l_c, L_i=L_i, angle=th, mu=mu, kappa=kappa, mu_i=mu_i, kappa_i=kap_i, seed=seed,
                        network=ncfg)
            if "nonaffine" in need:
                from warpfibre.analysis import nonaffine_displacement

                na = nonaffine_displacement(mnet, res.displacement, res.gamma, cfg["loading"]["boundary"])
                sc["nonaffine_mean"] = float(na.mean())
                sc["nonaffine_rms"] = float(np.sqrt(np.mean(na**2)))
            if "delta_theta" in need:
                an = _delta_theta(res, cfg, l_c, seed)
                sc["delta_theta"] = an.gamma_r
                sc["delta_theta_counts"] = an.counts
                info["delta_theta"] = an
            if hook is not None:
                hook(i, k, cfg, res, res0, info)
            sc["seconds"] = time.perf_counter() - t0
            st.write_point(k, i, sc)
            if not quiet:
                extra = f" dH/H0={sc['dH_over_H0']:.4g}" if inc is not None else f" G/G_aff={sc['G_over_affine']:.3g}"
                print(f"  r{k} p{i} [{scene.point_label(i)}] n_dof={sc['n_dof']}{extra} ({sc['seconds']:.2f} s)",
                      flush=True)
    wall = time.perf_counter() - t_start
    dev = scene.data["solver"]["device"]
    st.record_run({"runner": "studies/_common.run_scene", "device": dev, "device_name": device_name(dev),
                   "wall_seconds": wall, "finished": time.strftime("%Y-%m-%dT%H:%M:%S")})
    st.consolidate()
    return st, st.dataset(), wall


# -------------------------------------------------------- post-processing
def mean_sem(a, axis=-1):
    """Mean and standard error of the mean over ``axis`` (NaN = failed/missing ignored)."""
    a = np.asarray(a, dtype=np.float64)
    n = np.sum(np.isfinite(a), axis=axis)
    m = np.nanmean(a, axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.nanstd(a, axis=axis, ddof=1) / np.sqrt(n)
    return m, s


def write_analysis(store, group: str, data: dict, attrs: dict | None = None):
    """Write the study's derived arrays into ``<store>/analysis/<group>`` (an xarray group).

    data: name -> (dims, array) as for :class:`xarray.Dataset`.
    """
    import xarray as xr

    ds = xr.Dataset({k: (dims, np.asarray(arr)) for k, (dims, arr) in data.items()})
    ds.attrs.update(_jsonable(attrs or {}))
    ds.to_zarr(store.path, group=f"analysis/{group}", mode="w", consolidated=False)
    store.consolidate()
    return ds


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def save_figure(fig, out: Path, name: str, dpi: int = 110):
    out = Path(out)
    png, pdf = out / f"{name}.png", out / f"{name}.pdf"
    fig.savefig(png, dpi=dpi, bbox_inches="tight")
    fig.savefig(pdf, bbox_inches="tight")
    return png, pdf


def write_summary(out: Path, study: str, summary: dict):
    """``DIR/<study>_summary.json``: the headline numbers (read by docs/results.md tooling)."""
    p = Path(out) / f"{study}_summary.json"
    p.write_text(json.dumps(_jsonable(summary), indent=2))
    return p


def print_table(title: str, header: list[str], rows: list[list]):
    print(f"\n{title}")
    w = [max(len(str(h)), *(len(_cell(r[j])) for r in rows)) for j, h in enumerate(header)]
    print("  " + "  ".join(str(h).ljust(w[j]) for j, h in enumerate(header)))
    for r in rows:
        print("  " + "  ".join(_cell(v).ljust(w[j]) for j, v in enumerate(r)))


def _cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def sizes(ds, point=None) -> dict:
    """W/l_c, L_i/l_c, L/l_c (means over realisations) of the store's points."""
    import xarray as xr  # noqa: F401

    lc = ds["l_c"].values
    out = {"l_c": np.nanmean(lc, axis=1)}
    if "L_i" in ds:
        out["L_i_over_lc"] = np.nanmean(ds["L_i"].values / lc, axis=1)
    return out


# --------------------------------------------------- inclusion-frame regions
def inclusion_frame(net, points):
    """Positions in the inclusion frame (centre at its midpoint, x along its axis) and L_i."""
    from warpfibre.analysis import frame_positions

    inc = net.meta["inclusion"]
    return frame_positions(net, points, rotate=True), float(inc["length"])


def region_masks(p, L_i, tip_radius=0.1, body_half_width=0.05, body_half_length=0.3, far=0.35):
    """Boolean masks (tips, body, far field) of inclusion-frame points ``p``.

    tips: within tip_radius L_i of either end; body: |x| < body_half_length L_i and
    |y| < body_half_width L_i (the low-energy region along the inclusion);
    far: farther than ``far`` L_i from the inclusion segment.
    """
    x, y = p[:, 0], p[:, 1]
    h = 0.5 * L_i
    d_tip = np.minimum(np.hypot(x - h, y), np.hypot(x + h, y))
    d_seg = np.hypot(np.maximum(np.abs(x) - h, 0.0), y)
    return d_tip < tip_radius * L_i, (np.abs(x) < body_half_length * L_i) & (np.abs(y) < body_half_width * L_i), d_seg > far * L_i


def region_ratios(net, value, points, weight):
    """Per-unit-``weight`` density of ``value`` in the tip / body regions relative to the far field.

    value, weight: per point (e.g. base segment energy and length at segment
    midpoints, or nodal nonaffinity and 1 per node). Returns dict tips, body.
    """
    p, L_i = inclusion_frame(net, points)
    tips, body, far = region_masks(p, L_i)
    dens = lambda m: np.sum(value[m]) / max(np.sum(weight[m]), 1e-300)  # noqa: E731
    f = dens(far)
    return {"tips": dens(tips) / f, "body": dens(body) / f}
