"""Smoke test of studies/large_strain.py at --scale tiny: runs, writes its figure and summary, and its
smallest strain is the linear limit (secant and differential moduli = the linear G₀)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def test_large_strain_study_tiny(tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, str(ROOT / "studies" / "large_strain.py"), "--scale", "tiny",
                           "--out", str(tmp_path)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "σ/(γG₀)" in proc.stdout
    for name in ("large_strain.png", "large_strain.pdf"):
        assert (tmp_path / name).stat().st_size > 1000
    summary = json.loads((tmp_path / "large_strain_summary.json").read_text())
    for kind in ("voronoi", "mikado"):
        st = summary["sets"][kind]
        assert st["realisations_ok"] == 1 and not st["failed"]
        secant, tangent = np.array(st["secant"]["mean"]), np.array(st["tangent"]["mean"])
        assert np.all(np.isfinite(secant)) and np.all(np.isfinite(tangent))
        # γ = 1e-3: the moduli are the linear one to the O(γ) geometric correction (measured 0.4 %, 1 %)
        assert abs(secant[0] - 1) < 0.02 and abs(tangent[0] - 1) < 0.03
        assert secant[-1] > 2 * secant[0]  # strain stiffening by γ = 0.1
        assert np.all(np.diff(st["stretch"]["mean"]) > 0)  # stretching takes over
        assert np.array(st["effect"]["mean"])[0] > 0  # the stiff inclusion stiffens
