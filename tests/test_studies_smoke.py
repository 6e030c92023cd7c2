"""Smoke test of the seed-paper studies: fig5 end to end at --scale tiny, resumed; fig1 (solve hooks) with overrides."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
STUDIES = ROOT / "studies"


def _finite(x) -> bool:
    if isinstance(x, dict):
        return all(_finite(v) for v in x.values())
    if isinstance(x, list):
        return all(_finite(v) for v in x)
    return x is None or isinstance(x, str) or math.isfinite(x)


def _study(script, *args, timeout=120):
    env = dict(os.environ, MPLBACKEND="Agg", WARPFIBRE_STORE_SYNC="0")
    proc = subprocess.run([sys.executable, str(STUDIES / script), *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def test_fig5_angle_tiny_end_to_end(tmp_path):
    proc = _study("fig5_angle.py", "--scale", "tiny", "--out", tmp_path, "--quiet")
    assert "dH/H0 vs theta_i" in proc.stdout  # the printed table
    for name in ("fig5_angle.png", "fig5_angle.pdf"):
        assert (tmp_path / name).stat().st_size > 1000
    import xarray as xr

    ds = xr.open_zarr(tmp_path / "fig5_angle.zarr")
    assert set(ds["status"].values.ravel()) == {1}  # every (point, realisation) solved
    dh = ds["dH_over_H0"].values
    assert dh.shape == (10, 2) and np.all(np.isfinite(dh))
    assert np.all(ds["H"].values > ds["H0"].values)  # a stiff inclusion only adds energy
    assert np.all(np.isfinite(ds["l_c"].values)) and np.all(ds["l_c"].values > 0)
    an = xr.open_zarr(tmp_path / "fig5_angle.zarr", group="analysis/fig5")
    assert np.all(np.isfinite(an["dH_over_H0_mean"].values))
    summary = json.loads((tmp_path / "fig5_angle_summary.json").read_text())
    s0 = summary["voronoi"]["dH_H0_pi4"]
    for kind in ("voronoi", "mikado"):
        s = summary[kind]
        assert _finite(s["dH_H0_pi4"]) and s["dH_H0_pi4"] > 0
        assert _finite(s["A_sin2"]) and _finite(s["beta"])
    # re-running into the same folder resumes: nothing is solved again, the same numbers come out
    again = _study("fig5_angle.py", "--scale", "tiny", "--out", tmp_path)
    assert "0 point solves" in again.stdout and "20 already finished" in again.stdout
    assert json.loads((tmp_path / "fig5_angle_summary.json").read_text())["voronoi"]["dH_H0_pi4"] == s0


def test_fig1_maps_from_solve_hooks_with_overrides(tmp_path):
    _study("fig1_energy_maps.py", "--scale", "small", "--realisations", "1", "--out", tmp_path, "--quiet")
    from warpfibre.store import open_store

    st = open_store(tmp_path / "fig1_energy_maps.zarr")
    assert st.attrs["scene_overrides"] == {"ensemble.realisations": 1} and st.scene.n_realisations == 1
    assert (st.status() == 1).all() and set(st.hook_results("energy_maps")) == {(0, 0), (0, 1)}
    assert not st.point_fields(0, 0).get("segment_energy")  # maps reduced in memory, no per-segment field stored
    assert st.analyses() == {"maps": True}
    maps = st.analysis("maps")
    tot = maps["voronoi_total_total"].values
    assert 0.5 < tot.sum() <= 1.0 + 1e-9 and maps["voronoi_total_counts"].values.sum() > 1000
    s = json.loads((tmp_path / "fig1_energy_maps_summary.json").read_text())
    assert s["voronoi"]["total_tips"][0] > 1.0 > s["voronoi"]["total_body"][0]


def test_every_study_has_small_and_paper_scenes():
    from warpfibre.scene import load_scene

    scenes = sorted((STUDIES / "scenes").glob("*.toml"))
    names = {p.stem for p in scenes}
    for study in ("fig1_energy_maps", "fig2_nonaffinity", "fig3_nonaffine_maps", "fig5_angle", "fig5_angle_wconv",
                  "fig6_length_voronoi", "fig6_length_mikado", "fig7_8_mu_sweep", "fig9_kappa_sweep"):
        for scale in ("small", "paper"):
            assert f"{study}_{scale}" in names
    for p in scenes:  # every scene validates (no compute)
        sc = load_scene(p)
        dev = sc.data["solver"]["device"]
        assert dev == ("cuda" if p.stem.endswith("_paper") else "cpu")
