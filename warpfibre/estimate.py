"""Estimates of one solve before any compute (``warpfibre validate``): DOFs, memory, time.

Every number here is an *estimate* from closed forms and a per-DOF cost
model; a run records what it really took (the store's ``n_dof``,
``solver_seconds`` and ``seconds``).

DOFs (:func:`network_size`), from the resolved network section:

* Voronoi, M seeds: a periodic Voronoi tessellation has 2M vertices and 3M
  edges, so 2M cross-links of 3 DOF (u_x, u_y, θ);
* Mikado, N fibres of length L in a W x H box: two random segments cross
  with probability 2L²/(πWH), so X = N²L²/(πWH) cross-links; 3 DOF each,
  4 with hinged joints (each of the two fibres keeps its rotation);
* a network file: its node count (the file is read);
* an inclusion of length L_i adds the (2/π)·L_i·ρ_L nodes where it crosses
  the network (ρ_L: fibre length per area, 3M·l_c/(WH) or NL/(WH)), 3 DOF each.

The beam elements inside a segment are condensed onto its cross-links, so
they add no DOF. Walls fix the DOFs of the wall nodes, a fraction
O(1/√n) of them, which the count leaves in.

Memory of the direct solve: K in CSR (12 bytes a non-zero, 12 non-zeros per
DOF at 3 neighbours, 15 at 4) and the factor, nnz ≈ c·n·log₂n for a nested-
dissection order of a planar network (c for SuperLU's L+U twice that of the
one triangle CHOLMOD, PARDISO and cuDSS keep; :data:`~warpfibre.solve.footprint.FACTOR_FILL`), plus a few
vectors of n. PCG (two-level Schwarz) keeps patch factors instead, taken as
linear in n.

Time: ``t(n) = t_lin·(n/n_ref) + t_factor·(n/n_ref)^1.5`` per backend, the
linear part (assembly, CG steps, response) and the factorisation (whose flop
count grows as n^1.5 for nested dissection of a planar graph) anchored at one
measured solve each (:data:`TIME_ANCHORS`, from BENCHMARKS.md); PCG as
``t_ref·(n/n_ref)^1.2`` (the measured growth of Schwarz setup + solve). The
anchors were measured on particular machines (named in each anchor); on
another machine the time scales with its speed, and small solves are
dominated by fixed overheads the model leaves out. cuDSS's analysis (host
reordering + symbolic factorisation) is counted in its linear part: it grew
about linearly from 1e4 to 1e6 DOF on an H100. A backend with no measured
anchor gets no time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .solve.footprint import FACTOR_FILL, factor_bytes

__all__ = ["SolveEstimate", "network_size", "estimate_solve", "TIME_ANCHORS"]


@dataclass(frozen=True)
class TimeAnchor:
    """One measured solve a backend's time model is scaled from."""

    n_dof: int
    linear_s: float  # assembly + CG + response (s); for pcg: setup + solve
    factor_s: float  # factorisation (s); 0 for pcg
    exponent: float  # growth of factor_s (direct) or of linear_s (pcg) with n
    where: str  # machine and BENCHMARKS.md section


# Fresh solves of the paper-scale Voronoi composite (300,387 DOF) unless said otherwise; BENCHMARKS.md.
TIME_ANCHORS: dict[tuple[str, str], TimeAnchor] = {
    ("cpu", "superlu"): TimeAnchor(300_387, 0.29 + 0.23 + 0.006, 4.66, 1.5,
                                   "AMD EPYC 2 vCPU, BENCHMARKS.md 'The direct solve' (SuperLU-ND)"),
    ("cpu", "pardiso"): TimeAnchor(300_387, 0.28 + 0.22 + 0.010, 1.40, 1.5,
                                   "AMD EPYC 2 vCPU, BENCHMARKS.md 'The direct solve' (PARDISO)"),
    ("cpu", "cholmod"): TimeAnchor(300_387, 0.29 + 0.23 + 0.006, 1.27, 1.5,
                                   "AMD EPYC 2 cores, BENCHMARKS.md 'Direct solves at paper scale' (CHOLMOD + "
                                   "OpenBLAS), with the SuperLU row's assembly and refinement step"),
    ("cpu", "pcg"): TimeAnchor(300_441, 6.74 + 13.9, 0.0, 1.2,
                               "AMD EPYC 2 cores, BENCHMARKS.md 'Time vs size' (pcg-schwarz setup + solve)"),
    ("cuda", "pcg"): TimeAnchor(300_387, 4.07 + 0.37, 0.0, 1.2,
                                "one H100, BENCHMARKS.md 'The direct solve' (device Schwarz PCG, fresh: setup + solve)"),
    # upload + pattern + assembly + analysis + refined solve + energies; the numeric factor grew about
    # linearly over 3e5-3e6 DOF, the host analysis a little faster (1.1 s per 1e6 DOF at 1e6, 1.4 s at 3e6)
    ("cuda", "cudss"): TimeAnchor(300_387, 0.011 + 0.006 + 0.0004 + 0.299 + 0.016 + 0.004, 0.0095, 1.0,
                                  "one H100, BENCHMARKS.md 'The direct solve' (cuDSS float64, fresh)"),
}
_PCG_BYTES_PER_DOF = 3.7e3  # Schwarz patch factors: ≈ 1.1 GB at 3e5 DOF (BENCHMARKS.md, 'patch GB')


@dataclass(frozen=True)
class SolveEstimate:
    """What one solve of one sweep point is estimated to take (all estimates; see the module doc).

    network: its kind (voronoi, mikado, file); n_nodes, n_dof: cross-links and free DOFs;
    memory_bytes: peak memory of the solve (bytes);
    seconds: wall time of one fresh solve (None: no measured basis); backend: the factor (or
    ``pcg``) the solve would use; basis: what the numbers rest on, in words.
    """

    network: str
    n_nodes: int
    n_dof: int
    memory_bytes: float
    seconds: float | None
    backend: str
    basis: str


def network_size(resolved: dict, joints: str = "welded", inclusion: dict | None = None) -> tuple[int, int, str]:
    """(nodes, DOFs, basis) of a resolved network section (+ an inclusion section), by the closed forms above."""
    from .scene.scene import inclusion_length, nominal_lc

    kind = resolved["kind"]
    area = resolved.get("width", 0.0) * resolved.get("height", 0.0)
    if kind == "voronoi":
        m = resolved["n_seeds"]
        nodes, per_node = 2 * m, 3
        rho_l = 3 * m * nominal_lc(resolved) / area
        basis = f"Voronoi: 2M = {2 * m:,} vertices x 3 DOF"
    elif kind == "mikado":
        n, L = resolved["n_fibres"], resolved["length"]
        nodes = int(round(n * n * L * L / (math.pi * area)))
        per_node = 4 if joints == "hinged" else 3
        rho_l = n * L / area
        basis = f"Mikado: X = N²L²/(πWH) = {nodes:,} crossings x {per_node} DOF"
    else:
        from .geometry import load_network

        net = load_network(resolved["path"])
        nodes, per_node = net.n_nodes, 3
        rho_l = float(net.segment_lengths().sum()) / area if area else 0.0
        basis = f"network file: {nodes:,} nodes x 3 DOF"
    n_dof = nodes * per_node
    if inclusion is not None:
        li = inclusion_length(inclusion, nominal_lc(resolved), resolved)
        extra = int(round(2.0 / math.pi * li * rho_l))
        nodes += extra
        n_dof += 3 * extra
        basis += f" + {extra:,} inclusion crossings (2/π·L_i·ρ_L) x 3"
    return int(nodes), int(n_dof), basis


def estimate_solve(n_dof: int, n_nodes: int, kind: str, method: str, device: str, backend: str,
                   basis: str = "") -> SolveEstimate:
    """Memory and time of one solve of ``n_dof`` DOFs with ``method`` ("direct" or "pcg") on ``device``
    ("cpu" or "cuda[:N]") using ``backend`` (the factor: superlu, cholmod, pardiso, cudss; ignored for pcg)."""
    dev = "cuda" if device.startswith("cuda") else "cpu"
    nb = 4 if kind == "mikado" else 3
    notes = [basis] if basis else []
    if method == "pcg":
        backend = "pcg"
        mem = _PCG_BYTES_PER_DOF * n_dof + 20 * 8.0 * n_dof
        notes.append("memory: Schwarz patch factors ≈ 1.1 GB per 3e5 DOF (BENCHMARKS.md)")
    else:
        mem = factor_bytes(n_dof, backend, nb)
        notes.append(f"memory: K + factor of ≈ {FACTOR_FILL.get(backend, 10.0):g}·n·log₂n non-zeros")
    anchor = TIME_ANCHORS.get((dev, backend)) or (TIME_ANCHORS.get(("cpu", backend)) if backend != "cudss" else None)
    seconds = None
    if anchor is not None:
        x = n_dof / anchor.n_dof
        if method == "pcg":
            seconds = anchor.linear_s * x ** anchor.exponent
        else:
            seconds = anchor.linear_s * x + anchor.factor_s * x ** anchor.exponent
        host = " (host factor)" if dev == "cuda" and method != "pcg" else ""
        notes.append(f"time: scaled from {anchor.n_dof:,} DOF{host}, {anchor.where}")
    else:
        notes.append(f"time: not estimated (no measured solve of {backend} on {dev} in BENCHMARKS.md)")
    return SolveEstimate(kind, n_nodes, n_dof, mem, seconds, backend, "; ".join(notes))


@dataclass(frozen=True)
class SceneEstimate:
    """Estimates for every point of a scene on one device.

    device, method, backend, why: what the solves would run on and why (the factor choice);
    points: one (point indices, SolveEstimate) per distinct network size, in point order;
    base: the same for the base networks of a scene with an inclusion (one solve per realisation
    and distinct base configuration); n_solves: point and base solves of the whole scene;
    serial_seconds: their total time in one process (None if a time is not estimated).
    """

    device: str
    method: str
    backend: str
    why: str
    points: list
    base: list
    n_solves: int
    serial_seconds: float | None


def scene_estimates(scene, device: str | None = None) -> SceneEstimate:
    """:class:`SceneEstimate` of ``scene`` (a :class:`~warpfibre.scene.Scene`) on ``device`` (default: its own)."""
    import json

    from .solve.factor import choose_method
    from .warp_runtime import resolve_device

    s = scene.data["solver"]
    device = resolve_device(device or s["device"])
    method = s["method"] if s["method"] != "auto" else ("pcg" if s["precision"] != "float64" else "direct")
    if method == "pcg":
        backend, why = "pcg", "two-level Schwarz PCG"
    else:
        backend, why = choose_method(str((s.get("options") or {}).get("method", "auto")), device)

    def group(items):
        out: dict = {}
        for i, cfg, inc in items:
            nodes, n_dof, basis = network_size(cfg["network_resolved"], cfg["model"]["joints"], inc)
            kind = cfg["network_resolved"]["kind"]
            if (kind, n_dof) not in out:
                out[(kind, n_dof)] = ([], estimate_solve(n_dof, nodes, kind, method, device, backend, basis))
            out[(kind, n_dof)][0].append(i)
        return list(out.values())

    cfgs = [scene.point_config(i) for i in range(scene.n_points)]
    bases: dict[str, tuple] = {}
    for i, cfg in enumerate(cfgs):
        if cfg.get("inclusion") is not None:  # the runner solves each base configuration once per realisation
            key = json.dumps({k: v for k, v in cfg.items() if k != "inclusion"}, sort_keys=True, default=str)
            bases.setdefault(key, (len(bases), cfg, None))
    points = group((i, cfg, cfg.get("inclusion")) for i, cfg in enumerate(cfgs))
    base = group(bases.values())
    R = scene.n_realisations
    times = [(len(idx), e.seconds) for idx, e in points + base]
    serial = None if any(t is None for _, t in times) else R * sum(n * t for n, t in times)
    return SceneEstimate(device, method, backend, why, points, base, R * (len(cfgs) + len(bases)), serial)
