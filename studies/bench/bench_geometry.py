"""Benchmark paper-scale network generation (one core, numpy/scipy).

Times (median of 3 runs):
* Poisson-Voronoi with 5e4 seeds (the seed's W/l_c ~ 335 size);
* Mikado at L/l_c ~ 43.5 with W = 8.3 L (~4,600 fibres, ~190k segments);
* inserting an inclusion of L_i = 180 l_c at pi/4 into that Mikado network;
* cutting the Mikado network at the walls.

Run: ``python studies/bench/bench_geometry.py``
"""

from __future__ import annotations

import platform
import statistics
import time

import numpy as np

from _bench import cpu_model

from warpfibre.geometry import cut_walls, insert_inclusion, mikado, n_fibres_for, network_stats, voronoi


def median_time(fn, repeats: int = 3):
    times, out = [], None
    for k in range(repeats):
        t0 = time.perf_counter()
        out = fn(k)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main() -> None:
    print(f"CPU: {cpu_model()}  python {platform.python_version()}  numpy {np.__version__}")
    t, vor = median_time(lambda k: voronoi(50_000, 1.0, seed=k))
    st = network_stats(vor)
    print(f"voronoi 5e4 seeds: {t:.2f} s  nodes={vor.n_nodes} segments={vor.n_segments} W/l_c={1.0 / st.l_c:.1f}")

    L, w_over_l = 1.0, 8.3
    n = n_fibres_for(43.5, w_over_l)
    t, mk = median_time(lambda k: mikado(n, L, w_over_l * L, seed=k))
    st = network_stats(mk)
    print(
        f"mikado N={n} W=8.3L: {t:.2f} s  nodes={mk.n_nodes} segments={mk.n_segments} "
        f"L/l_c={L / st.l_c:.2f} W/l_c={w_over_l * L / st.l_c:.1f}"
    )
    li = min(180 * st.l_c, 0.95 * w_over_l * L)
    t, inc = median_time(lambda k: insert_inclusion(mk, li, np.pi / 4, 1e3, 1e5))
    print(f"insert_inclusion L_i={li / st.l_c:.0f} l_c: {t:.3f} s  crossings={inc.meta['inclusion']['n_crossings']}")
    t, cw = median_time(lambda k: cut_walls(inc))
    print(f"cut_walls: {t:.3f} s  wall nodes={int(np.sum(cw.wall != 0))}")


if __name__ == "__main__":
    main()
