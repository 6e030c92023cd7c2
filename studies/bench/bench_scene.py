"""Benchmark: a lean scene (energies only) against the same study with every output switched on.

    python studies/bench/bench_scene.py [--realisations 4] [--width-over-lc 60]

Same geometry, same sweep, same solves; the difference is what a scene asks
for: per-segment energies, displacements, the nonaffine field, the angular
nonaffinity <dtheta^2(r)> (pair sampling) and geometry dumps. Prints wall
time and store size of each.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from warpfibre.run import run_scene
from warpfibre.scene import load_scene

SCENE = """
name = "bench-{label}"
[network]
kind = "voronoi"
[network.voronoi]
width_over_lc = {wl}
[inclusion]
length_over_lc = {li}
angle_deg = 0.0
mu_ratio = 1e3
lb_ratio = 1e4
[materials]
lb_over_lc = 1e-3
[outputs]
include = {outputs}
delta_theta_r_over_lc = {{start = 0.5, stop = {rmax}, num = 12, log = true}}
delta_theta_pairs = 200000
[ensemble]
realisations = {n}
[sweep]
"inclusion.angle_deg" = [0.0, 22.5, 45.0, 67.5, 90.0]
"""

ALL = ["energies", "segment_energy", "displacement", "nonaffine", "delta_theta", "geometry"]


def size_of(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realisations", type=int, default=4)
    ap.add_argument("--width-over-lc", type=float, default=60.0)
    a = ap.parse_args()
    wl = a.width_over_lc
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, outputs in (("lean", ["energies"]), ("everything", ALL)):
            text = SCENE.format(label=label, wl=wl, li=wl / 2, rmax=wl / 2.5, n=a.realisations,
                                outputs=str(outputs).replace("'", '"'))
            scene = load_scene(text)
            out = Path(tmp) / f"{label}.zarr"
            t0 = time.perf_counter()
            s = run_scene(scene, out, progress=False)
            dt = time.perf_counter() - t0
            rows.append((label, len(outputs), s.done, dt, size_of(out) / 1e6))
    print(f"Voronoi W/l_c = {wl:g}, 5 angles x {a.realisations} realisations, {os.cpu_count()} CPU(s)")
    print(f"{'scene':>12} {'outputs':>8} {'solves':>7} {'seconds':>9} {'store MB':>9}")
    for label, n, done, dt, mb in rows:
        print(f"{label:>12} {n:>8} {done:>7} {dt:>9.2f} {mb:>9.2f}")
    print(f"lean saves {100 * (1 - rows[0][3] / rows[1][3]):.0f} % time and {100 * (1 - rows[0][4] / rows[1][4]):.0f} % storage")


if __name__ == "__main__":
    main()
