"""Ensemble execution: every (sweep point, realisation) of a scene, serially or on dask.distributed.

The unit of work is one *realisation*: its geometry is generated once (seed
``base_seed + k``, the same at every sweep point), its base network's H0 is
solved once per distinct base configuration and shared by every composite
(inclusion) point, and each pending point is solved and written to the store
(:mod:`warpfibre.store`) as soon as it is done. Only what the scene's
``outputs`` ask for is computed and stored.

    from warpfibre.run import run_scene
    summary = run_scene("examples/voronoi.toml", "RESULTS.zarr", workers=2)

Solve hooks let a study reduce each solve in memory without storing
per-segment fields (energy maps, nonaffine maps, <dθ²(r)> curves):

    def maps(solve):                       # a module-level function (picklable)
        net, e = solve.network, solve.result.segment_energy
        return {"hist": my_histogram(net, e)}           # small numeric arrays
    run_scene(scene, "RESULTS.zarr", hooks={"maps": maps})
    store = open_store("RESULTS.zarr")
    store.hook_results("maps")             # {(realisation, point): {"hist": ...}}

A hook receives a :class:`Solve` (realisation, point, seed, the point's
config, the composite :class:`~warpfibre.solve.shear.ShearResult` and its
paired base result, both with segment energies and displacements, and the
scalars stored for the point). What it returns (``None`` or ``{name:
numeric array}``) is written with the point, before the point's status marks
it complete, so it is resumable like any result: a re-run skips points that
hold every hook's results and re-solves finished points that lack one. Hooks
run where the solve runs: in this process for serial runs, in the dask
workers otherwise (the hook is pickled; side effects such as appending to a
list stay in the worker, so reduce through the return value). A hook that
raises stops the run (the point stays pending). Study-derived results go to
``analysis/<name>`` with :meth:`ResultStore.write_analysis`; scene overrides
(device, realisations, solver options) with :meth:`Scene.with_overrides` or
``run_scene(..., overrides={...})``.

Parallel runs use a ``dask.distributed`` LocalCluster of processes
(``workers=N``), one worker per GPU (``workers="gpu"``) or an existing
cluster (``scheduler="tcp://..."``). Workers write disjoint, preallocated
chunks of the same store, each with its own Warp kernel cache directory
(seeded from the main process's compiled cache).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import sys
import time
import traceback
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .scene.scene import (Scene, delta_theta_edges, inclusion_angle, inclusion_length, load_scene, path_options,
                          strain_path)
from .store.layout import FAILED, ResultStore, _rmdir_if_empty, check_target
from .store.lock import StoreLock, raise_if_held

__all__ = ["RunSummary", "Solve", "run_scene", "solve_realisation", "base_networks", "realisation_network", "point_result"]

DEVICE_ENV = "WARPFIBRE_DEVICE"  # set per worker by ``workers="gpu"``


# ------------------------------------------------------------- one point
def _new_cache(which: str):
    """A realisation's SymbolicCache (direct) or PreconditionerCache (PCG); imported only when one is made."""
    if which == "symbolic":
        from .solve.factor import FactorCache

        return FactorCache(policy="always")  # one plan per pattern; the policy is set per solve (_solve)
    from .solve.preconditioners.update import PreconditionerCache

    return PreconditionerCache()


@dataclass
class _RealisationCache:
    """What the points of one realisation share: geometry (per network config) and base solves."""

    seed: int
    networks: dict = field(default_factory=dict)
    bases: dict = field(default_factory=dict)
    symbolic: object = field(default_factory=lambda: _new_cache("symbolic"))  # direct: FactorCache, one plan per pattern
    precond: object = field(default_factory=lambda: _new_cache("precond"))  # PCG: P updated across μ_i, κ_i
    models: dict = field(default_factory=dict)  # role ("base", "composite") -> (geometry key, its last model)
    full: bool = False  # hooks: keep segment energies and displacements of every solve (base included)

    def free(self) -> None:
        """Release the device factors of this realisation now (the next one has other patterns)."""
        free = getattr(self.symbolic, "free", None)
        if free is not None:
            free()


@dataclass
class Solve:
    """One finished solve, as a hook sees it (in memory, in the process that solved it).

    result: the composite's ShearResult (the network itself without inclusion),
    with ``segment_energy`` and ``displacement``; base: the paired base
    network's ShearResult (same realisation and materials; ``None`` without
    inclusion); config: ``scene.point_config(point)``; scalars: the root
    values stored for this point (l_c, kappa, L_i, H0, dH_over_H0, ...).
    A scene with a large-strain path gives :class:`~warpfibre.solve.nonlinear.StrainPathResult` s
    instead, with ``segment_energy`` and ``displacement`` at every strain.
    """

    realisation: int
    point: int
    seed: int
    config: dict
    result: object
    base: object | None
    scalars: dict

    @property
    def network(self):
        """The solved composite network (walls cut, floating clusters pruned)."""
        return self.result.model.network

    @property
    def base_network(self):
        return None if self.base is None else self.base.model.network


def _generate(resolved: dict, seed: int):
    from .geometry import load_network, mikado, voronoi

    kind = resolved["kind"]
    if kind == "voronoi":
        return voronoi(n_seeds=resolved["n_seeds"], width=resolved["width"], height=resolved["height"], seed=seed)
    if kind == "mikado":
        return mikado(resolved["n_fibres"], resolved["length"], resolved["width"], resolved["height"], seed=seed)
    return load_network(resolved["path"])


def _base_network(resolved: dict, seed: int):
    """(network, measured l_c) of a resolved network section: what a realisation's points share."""
    net = _generate(resolved, seed)
    return net, _measured_lc(net)


def _measured_lc(net) -> float:
    from .geometry import network_stats

    return float(network_stats(net).l_c)


def _materials(cfg: dict, l_c: float) -> tuple[float, float]:
    m = cfg["materials"]
    mu = float(m["mu"])
    if m.get("kappa") is not None:
        kappa = float(m["kappa"])
    elif m.get("lb") is not None:
        kappa = mu * float(m["lb"]) ** 2
    else:
        kappa = mu * (float(m["lb_over_lc"]) * l_c) ** 2
    return mu, kappa


def _inclusion_material(inc: dict, mu: float, kappa: float) -> tuple[float, float]:
    mu_i = float(inc["mu"]) if inc.get("mu") is not None else float(inc["mu_ratio"]) * mu
    if inc.get("kappa") is not None:
        kappa_i = float(inc["kappa"])
    elif inc.get("kappa_ratio") is not None:
        kappa_i = float(inc["kappa_ratio"]) * kappa
    else:
        lb = math.sqrt(kappa / mu)
        kappa_i = mu_i * (float(inc["lb_ratio"]) * lb) ** 2
    return mu_i, kappa_i


def _model_kwargs(cfg: dict) -> dict:
    from .model.beam import BeamOptions

    m = cfg["model"]
    return dict(
        boundary=cfg["loading"]["boundary"],
        joints=m["joints"],
        beam=BeamOptions(element=m["element"], elements_per_segment=m["elements_per_segment"], shear_ratio=m["shear_ratio"]),
        prune_floating=m["prune_floating"],
    )


def _solve(net, mu: float, kappa: float, cfg: dict, outputs: tuple[str, ...], symbolic=None, precond=None,
           model=None):
    """Build the model (unless ``model`` is given: a callable that returns it) and solve it with the scene's
    solver settings.

    symbolic: the FactorCache the direct solver shares across one realisation's points (plans are
    reused; a stale numeric factor only with ``solver.options.factor_reuse = "measured"``, since then a
    point's answer depends, within the solver tolerance, on the points solved before it);
    precond: a PreconditionerCache the PCG path shares the same way.
    """
    from .model.network_model import build_model
    from .solve.options import solver_options
    from .solve.shear import choose_solver, solve_model
    from .warp_runtime import resolve_device

    model = model() if model is not None else build_model(net, mu, kappa, **_model_kwargs(cfg))
    s = cfg["solver"]
    device = resolve_device(os.environ.get(DEVICE_ENV) or s["device"])
    method = s["method"] if s["method"] != "auto" else choose_solver(model, device)
    options = solver_options(method, s.get("options"), s.get("rtol") if method == "pcg" else None)
    cache = None
    if method == "direct" and symbolic is not None:
        symbolic.policy = options.factor_reuse
        cache = symbolic
    if method == "pcg" and precond is not None:
        cache = precond
    return solve_model(model, cfg["loading"]["gamma"], solver=options, device=device, precision=s["precision"],
                       outputs=outputs, cache=cache)


def _solve_path(net, mu: float, kappa: float, cfg: dict, fields: tuple[str, ...], strains=None):
    """Build the model and follow the point's large-strain path (:func:`~warpfibre.solve.nonlinear.solve_strain_path`).

    fields: the per-strain fields to keep (``displacement``, ``segment_energy``); strains: the path
    (default: the point's ``[loading]`` path); the options from ``solver.options``
    (:func:`~warpfibre.scene.scene.path_options`).
    """
    from .model.network_model import build_model
    from .solve.nonlinear import solve_strain_path
    from .warp_runtime import resolve_device

    model = build_model(net, mu, kappa, **_model_kwargs(cfg))
    device = resolve_device(os.environ.get(DEVICE_ENV) or cfg["solver"]["device"])
    strains = strain_path(cfg["loading"]) if strains is None else strains
    return solve_strain_path(model, strains, path_options(cfg, fields), device=device)


def _path_fields(outputs: tuple[str, ...], full: bool) -> tuple[str, ...]:
    if full:
        return ("displacement", "segment_energy")
    return tuple(f for f in ("displacement", "segment_energy") if f in outputs)


def _mode_energies(parts) -> np.ndarray:
    """(k, 4) total, stretch, bend, shear of a sequence of EnergyParts."""
    return np.array([[p.total, p.stretch, p.bend, p.shear] for p in parts], dtype=np.float64)


def _remembered(table: dict, key: str, make):
    """``table[key]``, made by ``make()`` on first use. An exception is remembered too and raised again, so
    every point that shares the key (a realisation's geometry, a base network's solve) fails alike."""
    if key not in table:
        try:
            table[key] = make()
        except Exception as e:  # noqa: BLE001 - raised again below, and at every later use of the key
            if device_memory_error(e):  # a passing condition, not a property of the key: not remembered
                raise
            table[key] = e.with_traceback(None)  # the frames (and any device arrays in them) are not kept
    entry = table[key]
    if isinstance(entry, Exception):
        raise entry
    return entry


def _timed(fn, *args):
    """(fn(*args), its wall time in s)."""
    t = time.perf_counter()
    return fn(*args), time.perf_counter() - t


def _inclusion_spec(inc: dict, l_c: float, resolved: dict, mu: float, kappa: float, scalars: dict):
    """(L_i, angle, μ_i, κ_i) of the scene's ``[inclusion]`` table ``inc`` (absolute stiffnesses; also written
    into ``scalars`` as L_i, angle_i, mu_i, kappa_i)."""
    L_i = inclusion_length(inc, l_c, resolved)
    angle = inclusion_angle(inc)
    mu_i, kappa_i = _inclusion_material(inc, mu, kappa)
    scalars.update(L_i=L_i, angle_i=angle, mu_i=mu_i, kappa_i=kappa_i)
    return L_i, angle, mu_i, kappa_i


def _composite(base_net, inc: dict, l_c: float, resolved: dict, mu: float, kappa: float, scalars: dict):
    """The point's composite: ``base_net`` with the inclusion of the scene's ``[inclusion]`` table ``inc``
    (see :func:`_inclusion_spec`)."""
    L_i, angle, mu_i, kappa_i = _inclusion_spec(inc, l_c, resolved, mu, kappa, scalars)
    return base_net.with_inclusion(length=L_i, angle=angle, mu=mu_i, kappa=kappa_i)


def _model(cache: "_RealisationCache", role: str, gkey: str, build, mu: float, kappa: float, inclusion=None):
    """The point's NetworkModel: ``build()``, or — where the realisation's last ``role`` model has the same
    geometry ``gkey`` (network, inclusion length and angle, model and boundary options) — that model with this
    point's stiffnesses (:func:`~warpfibre.model.network_model.with_materials`, bit for bit what ``build()``
    gives): a μ_i, κ_i or l_b sweep then skips inclusion insertion, wall cutting, pruning and the DOF map."""
    from .model.network_model import with_materials

    last = cache.models.get(role)
    model = with_materials(last[1], mu, kappa, inclusion) if last is not None and last[0] == gkey else build()
    cache.models[role] = (gkey, model)
    return model


def _path_point(scene: Scene, cache: "_RealisationCache", cfg: dict, nkey: str, base_net, l_c: float, mu: float,
                kappa: float, scalars: dict, t0: float):
    """:func:`_point` for a scene with a large-strain path: per-strain stresses, modulus and energies."""
    outputs = scene.outputs
    resolved = cfg["network_resolved"]
    inc = cfg.get("inclusion")
    fields_kept = _path_fields(outputs, cache.full)
    base = None
    if inc is not None:
        bkey = _key("path", nkey, mu, kappa, cfg["model"], cfg["loading"], cfg["solver"])
        base_fields = _path_fields((), cache.full)  # hooks see the base's fields too
        base, base_seconds = _remembered(cache.bases, bkey,
                                         lambda: _timed(_solve_path, base_net, mu, kappa, cfg, base_fields))
        net = _composite(base_net, inc, l_c, resolved, mu, kappa, scalars)
        scalars.update(base_seconds=base_seconds, sigma_xy0=base.sigma_xy, K_prime0=base.modulus,
                       sigma_yy0=base.sigma_yy)
        if "energies" in outputs:
            scalars["strain_energy0"] = _mode_energies(base.energy)
    else:
        net = base_net
    ts = time.perf_counter()
    res = _solve_path(net, mu, kappa, cfg, fields_kept)
    solver_seconds = time.perf_counter() - ts
    solved = res.network
    steps = res.steps
    scalars.update(
        sigma_xy=res.sigma_xy, K_prime=res.modulus, sigma_yy=res.sigma_yy, local_rotation=res.local_rotation,
        n_nodes=solved.n_nodes, n_segments=solved.n_segments, n_dof=int(res.model.n_dof),
        newton_iterations=np.array([st["newton_iterations"] for st in steps], dtype=np.int64),
        cg_iterations=np.array([st["cg_iterations"] for st in steps], dtype=np.int64),
        factorisations=np.array([st["factorisations"] for st in steps], dtype=np.int64),
        substeps=np.array([st["substeps"] for st in steps], dtype=np.int64),
        step_cuts=np.array([st["cuts"] for st in steps], dtype=np.int64),
        jumps=np.array([len(st["jumps"]) for st in steps], dtype=np.int64),
        solver_seconds=solver_seconds,
    )
    if res.sigma_xy_wall is not None:
        scalars.update(sigma_xy_wall=res.sigma_xy_wall, sigma_yy_wall=res.sigma_yy_wall)
    if base is not None:
        scalars["dsigma_over_sigma0"] = res.sigma_xy / base.sigma_xy - 1.0
        scalars["n_inclusion_segments"] = int(np.sum(solved.family == 1))
    if "energies" in outputs:
        scalars["strain_energy"] = np.stack([_mode_energies(res.energy), _mode_energies([e.base for e in res.energy]),
                                             _mode_energies([e.inclusion for e in res.energy])], axis=1)
    fields: dict = {}
    if "segment_energy" in outputs:
        fields["segment_energy"] = (["strain", "segment", "energy_mode"], res.segment_energy)
    if "displacement" in outputs:
        fields["displacement"] = (["strain", "node", "dof"], res.displacement)
    geometry = solved if "geometry" in outputs else None
    scalars["seconds"] = time.perf_counter() - t0
    return scalars, fields, geometry, res, base


def _solver_outputs(outputs: tuple[str, ...]) -> tuple[str, ...]:
    need = []
    if "segment_energy" in outputs:
        need.append("segment_energy")
    if {"displacement", "nonaffine", "delta_theta"} & set(outputs):
        need.append("displacement")
    return tuple(need)


def _key(*parts) -> str:
    return json.dumps(parts, sort_keys=True, default=str)


def point_result(scene: Scene, point: int, cache: _RealisationCache):
    """Solve one sweep point of one realisation; returns (scalars, fields, geometry, result).

    Raises whatever the geometry / model / solver raise (the caller records it).
    """
    return _point(scene, point, cache)[:4]


def _point(scene: Scene, point: int, cache: _RealisationCache):
    """:func:`point_result` plus the paired base result (None without inclusion)."""
    t0 = time.perf_counter()
    cfg = scene.point_config(point)
    outputs = scene.outputs
    resolved = cfg["network_resolved"]
    nkey = _key(resolved)
    base_net, l_c = _remembered(cache.networks, nkey, lambda: _base_network(resolved, cache.seed))
    mu, kappa = _materials(cfg, l_c)
    inc = cfg.get("inclusion")
    scalars: dict = {"l_c": l_c, "kappa": kappa, "l_b": math.sqrt(kappa / mu)}
    if scene.strains is not None:
        return _path_point(scene, cache, cfg, nkey, base_net, l_c, mu, kappa, scalars, t0)
    from .model.network_model import build_model

    kw = _model_kwargs(cfg)
    gbase = _key(nkey, cfg["model"], cfg["loading"]["boundary"])

    def base_model():
        return _model(cache, "base", gbase, lambda: build_model(base_net, mu, kappa, **kw), mu, kappa)

    base = None
    if inc is not None:
        bkey = _key(nkey, mu, kappa, cfg["model"], cfg["loading"], cfg["solver"])
        base_out = ("segment_energy", "displacement") if cache.full else ()
        base, base_seconds = _remembered(cache.bases, bkey, lambda: _timed(
            lambda: _solve(base_net, mu, kappa, cfg, base_out, model=base_model)))
        L_i, angle, mu_i, kappa_i = _inclusion_spec(inc, l_c, resolved, mu, kappa, scalars)
        gkey = _key(gbase, L_i, angle)

        def composite_model():
            net = base_net.with_inclusion(length=L_i, angle=angle, mu=mu_i, kappa=kappa_i)
            return build_model(net, mu, kappa, **kw)

        def point_model():
            return _model(cache, "composite", gkey, composite_model, mu, kappa, (mu_i, kappa_i))

        scalars.update(base_seconds=base_seconds, H0=base.energy.total, G0=base.G)
        if "energies" in outputs:
            e0 = base.energy
            scalars["energy_H0"] = np.array([e0.total, e0.stretch, e0.bend, e0.shear])
    else:
        point_model = base_model
    need = ("segment_energy", "displacement") if cache.full else _solver_outputs(outputs)
    res = _solve(None, mu, kappa, cfg, need, cache.symbolic, cache.precond, model=point_model)
    solved = res.network
    e = res.energy
    scalars.update(
        H=e.total, G=res.G, G_affine=res.G_affine, G_over_affine=res.G / res.G_affine, G_stress=res.G_stress,
        n_nodes=solved.n_nodes, n_segments=solved.n_segments, n_dof=int(res.solver.get("n_dof", -1)),
        solver_iterations=int(res.solver.get("iterations", 0) or 0),
        solver_residual=float(res.solver.get("relative_residual", np.nan)),
        solver_seconds=float(res.solver.get("seconds", np.nan)),
        result_status=res.status,  # "ok" or the failed post-solve checks (warpfibre.solve.checks)
    )
    if res.G_wall is not None:
        scalars["G_wall"] = res.G_wall
    if base is not None:
        scalars["dH_over_H0"] = (e.total - base.energy.total) / base.energy.total
        scalars["n_inclusion_segments"] = int(np.sum(solved.family == 1))
    if "energies" in outputs:
        scalars["energy"] = np.array(
            [[p.total, p.stretch, p.bend, p.shear] for p in (e, e.base, e.inclusion)], dtype=np.float64
        )
    fields: dict[str, np.ndarray] = {}
    gamma = cfg["loading"]["gamma"]
    boundary = cfg["loading"]["boundary"]
    if "segment_energy" in outputs:
        fields["segment_energy"] = res.segment_energy
    if "displacement" in outputs:
        fields["displacement"] = res.displacement
    if "nonaffine" in outputs:
        from .analysis import nonaffine_displacement

        na = nonaffine_displacement(solved, res.displacement, gamma, boundary=boundary)
        fields["nonaffine"] = na
        scalars["nonaffine_mean"] = float(np.mean(na))
        scalars["nonaffine_rms"] = float(np.sqrt(np.mean(na**2)))
    if "delta_theta" in outputs:
        from .analysis import angular_nonaffinity

        o = cfg["outputs"]
        pairs = int(o["delta_theta_pairs"]) or None
        interior = np.flatnonzero(solved.wall == 0)
        dt = angular_nonaffinity(solved, res.displacement, gamma, delta_theta_edges(o) * l_c, n_pairs=pairs,
                                 seed=[cache.seed, _pair_seed(scene, point)], nodes=interior, boundary=boundary)
        scalars["delta_theta"] = dt.gamma_r
        scalars["delta_theta_counts"] = dt.counts.astype(np.int64)
    geometry = solved if "geometry" in outputs else None
    scalars["seconds"] = time.perf_counter() - t0
    return scalars, fields, geometry, res, base


def _pair_seed(scene: Scene, point: int) -> int:
    """The seed (with the realisation's) of sweep point ``point``'s random δθ² pair sample.

    Taken from the point's swept values (their exact JSON, as stores have always seeded it), not its
    number, so a point computes the same values whatever other points its scene sweeps: a store grown by
    inserting sweep points equals one computed with them from the start (docs/store.md).
    """
    exact = json.dumps(scene.points[point], sort_keys=True)
    return int.from_bytes(hashlib.sha256(exact.encode()).digest()[:8], "little")


def _reason(exc: BaseException) -> str:
    msg = f"{type(exc).__name__}: {exc}"
    return msg if len(msg) < 1500 else msg[:1500] + " ..."


def _check_hooks(hooks) -> dict:
    if hooks is None:
        return {}
    if callable(hooks):
        raise InputError("hooks: give a mapping {name: callable}, e.g. hooks={'maps': my_hook} (the name is where "
                         "its results are stored)")
    out = {}
    for name, fn in dict(hooks).items():
        if not isinstance(name, str) or not name or not all(c.isalnum() or c in "_-" for c in name):
            raise InputError(f"hooks: name {name!r} must be a non-empty string of letters, digits, '_' or '-'")
        if not callable(fn):
            raise InputError(f"hooks[{name!r}] = {fn!r}: must be callable (it receives a warpfibre.run.Solve)")
        out[name] = fn
    return out


def base_networks(scene: Scene, realisation: int, points) -> dict:
    """The base networks of ``points`` of one realisation, with their measured l_c, keyed as the runner keys
    them (what :func:`solve_realisation` generates first; a network that cannot be generated is kept as its
    exception, raised again where a point uses it). Depends on the realisation's seed alone, so it can run
    ahead of the solves, in another thread."""
    networks: dict = {}
    seed = scene.seed(realisation)
    for i in points:
        resolved = scene.point_config(i)["network_resolved"]
        nkey = _key(resolved)
        if nkey not in networks:
            try:
                networks[nkey] = _base_network(resolved, seed)
            except Exception as e:  # noqa: BLE001 - raised again by the point that uses it
                networks[nkey] = e
    return networks


def solve_realisation(scene: Scene, store: ResultStore | str | Path, realisation: int, points=None,
                      hooks=None, lock_token: str | None = None, progress=None, networks: dict | None = None) -> dict:
    """Solve and write the given (default: pending) points of one realisation.

    A failing point is written as failed with its reason and the others go on.
    hooks: ``{name: callable(Solve) -> None | {array: values}}`` (module docstring).
    lock_token: the token of the owning run's :class:`~warpfibre.store.StoreLock`
    (dask workers get it with ``store`` as a path): every write first checks
    that the store is still locked with it, so a worker never writes into a
    store another run has taken over.
    progress: ``callable(realisation, point, ok)`` called after each point is written (ok: bool);
    the runner's progress bar counts point solves with it (in dask workers: :func:`worker_progress`).
    networks: this realisation's :func:`base_networks`, if already generated.
    Returns ``{"realisation", "ok", "failed", "seconds", "reasons"}``.
    """
    t0 = time.perf_counter()
    scene = load_scene(scene)
    hooks = _check_hooks(hooks)
    if not isinstance(store, ResultStore):
        store = ResultStore(Path(store), mode="r+", lock_token=lock_token)
    if points is None:
        points = store.pending(hooks).get(int(realisation), [])
    cache = _RealisationCache(seed=scene.seed(realisation), full=bool(hooks), networks=dict(networks or {}))
    reasons: dict = {}
    checks: dict[str, int] = {}
    counts = [0, 0, 0]  # ok, failed, retries after the device ran out of memory
    try:
        _solve_points(scene, store, realisation, points, cache, hooks, progress, checks, reasons, counts)
    finally:
        _release(cache)  # the next realisation has other patterns: nothing of this one is kept
    ok, failed, retried = counts
    return {"realisation": int(realisation), "ok": ok, "failed": failed, "seconds": time.perf_counter() - t0,
            "reasons": reasons, "checks": checks, "device_memory_retries": retried}


# what a device that ran out of memory says (cuDSS, Warp, CuPy, the CUDA driver; a worker that cannot create
# its CUDA context on a full card gets "Failed to acquire primary context"). Workers that share one GPU see it
# when the others hold much at the same moment (measured on an 80 GB H100 with 12-15 study workers): worth one
# more try after releasing what this process holds.
DEVICE_MEMORY_ERRORS = ("ALLOC_FAILED", "Failed to allocate", "out of memory", "OutOfMemoryError",
                        "Failed to acquire primary context")
DEVICE_MEMORY_RETRIES = 2
DEVICE_MEMORY_WAIT = 2.0  # seconds before a retry: the other workers' solves finish and free their buffers


def device_memory_error(exc: BaseException) -> bool:
    """True when ``exc`` says a device ran out of memory (:data:`DEVICE_MEMORY_ERRORS`)."""
    text = f"{type(exc).__name__}: {exc}"
    return any(s in text for s in DEVICE_MEMORY_ERRORS)


def release_device_memory() -> None:
    """Collect Python garbage (device arrays held in reference cycles) and hand CuPy's cached blocks back to
    the device."""
    import gc

    gc.collect()
    cp = sys.modules.get("cupy")
    if cp is not None:
        try:
            cp.get_default_memory_pool().free_all_blocks()
        except Exception:  # noqa: BLE001 - no CUDA context to release from
            pass


def _release(cache) -> None:
    """``cache.free()`` and :func:`release_device_memory`; a device that cannot free (it is in an error state)
    is warned about, not raised, so the point's own error and the realisation's summary are what the run
    reports."""
    try:
        cache.free()
    except Exception as exc:  # noqa: BLE001 - reported, the run goes on
        import warnings

        warnings.warn(f"freeing the realisation's device factors failed: {_reason(exc)}", RuntimeWarning, stacklevel=2)
    release_device_memory()


def _solve_point(scene, point, cache, checks, counts):
    """:func:`_point` with up to :data:`DEVICE_MEMORY_RETRIES` retries after a device out-of-memory error, each
    after :func:`_release` of the realisation's factors; retries go to ``counts[2]``."""
    for attempt in range(DEVICE_MEMORY_RETRIES + 1):
        try:
            return _counted_checks(checks, _point, scene, point, cache)
        except Exception as exc:  # noqa: BLE001 - re-raised unless it is a device running out of memory
            if attempt == DEVICE_MEMORY_RETRIES or not device_memory_error(exc):
                raise
            _release(cache)
            time.sleep(DEVICE_MEMORY_WAIT * (attempt + 1))
            counts[2] += 1


def _solve_points(scene, store, realisation, points, cache, hooks, progress, checks, reasons, counts) -> None:
    """Solve and write ``points`` of one realisation; ``counts`` = [ok, failed, retries after the device ran
    out of memory] is updated in place."""
    for i in points:
        try:
            scalars, fields, geometry, res, base = _solve_point(scene, i, cache, checks, counts)
        except Exception as exc:  # noqa: BLE001 - recorded in the store, the run goes on
            if os.environ.get("WARPFIBRE_DEBUG"):
                traceback.print_exc()
            reasons[int(i)] = _reason(exc)
            store.write_failure(realisation, i, reasons[int(i)])
            counts[1] += 1
            if progress is not None:
                progress(int(realisation), int(i), False)
            continue
        outs = {}
        if hooks:  # a hook that raises is a bug in the study: stop, leaving the point pending
            solve = Solve(int(realisation), int(i), cache.seed, scene.point_config(i), res, base, dict(scalars))
            outs = {name: fn(solve) for name, fn in hooks.items()}
            for name, o in outs.items():
                if o is not None and not isinstance(o, dict):
                    raise InputError(f"hook {name!r} returned {type(o).__name__}; return None or a dict of arrays")
        if "result_status" not in store.group:  # a store laid out before the field existed
            scalars.pop("result_status", None)
        store.write_point(realisation, i, scalars, fields, geometry, hooks=outs)
        counts[0] += 1
        if progress is not None:
            progress(int(realisation), int(i), True)


def _counted_checks(counts: dict, fn, *args):
    """``fn(*args)``, with the post-solve check warnings that leave G trustworthy
    (:data:`~warpfibre.solve.checks.INFORMATIONAL`) counted into ``counts`` (status -> solves) instead of
    printed per solve; every other warning is passed on as it was raised. The store keeps each point's
    ``result_status`` either way."""
    import warnings

    from .solve.checks import INFORMATIONAL, ResultCheckWarning

    caught: list = []
    try:
        with warnings.catch_warnings(record=True) as caught:  # the caller's filters stay (an "error" filter raises)
            return fn(*args)
    finally:  # outside the recording block: a warning passed on is not recorded again
        for w in caught:
            status = getattr(w.message, "status", None)
            if issubclass(w.category, ResultCheckWarning) and status in INFORMATIONAL:
                counts[status] = counts.get(status, 0) + 1
            else:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


def realisation_network(scene: Scene, realisation: int, point: int = 0):
    """Recompute (realisation, point): returns the :class:`ShearResult` with segment energies and displacements
    (a scene with a large-strain path: the :class:`~warpfibre.solve.nonlinear.StrainPathResult`, with both per strain).

    Deterministic (same seed, same geometry), so it reproduces what a run
    stored, e.g. for ``warpfibre export`` when the scene did not store fields.
    """
    scene = load_scene(scene)
    data = dict(scene.data, outputs=dict(scene.data["outputs"], include=["energies", "segment_energy", "displacement"]))
    full = Scene(data=data, axes=scene.axes, points=scene.points, source=scene.source, text=scene.text,
                 base_dir=scene.base_dir, networks=scene.networks)
    _, _, _, res = point_result(full, point, _RealisationCache(seed=scene.seed(realisation)))
    return res


# ------------------------------------------------------------------- runs
@dataclass
class RunSummary:
    """What a run did: counts, failures, timings, the store path."""

    store: Path
    n_points: int
    n_realisations: int
    done: int = 0
    failed: int = 0
    skipped: int = 0
    seconds: float = 0.0
    workers: str = "serial"
    device: str = "cpu"
    reasons: dict = field(default_factory=dict)
    failed_before: int = 0  # points that failed in earlier runs and were not retried (no retry_failed)
    repaired: list = field(default_factory=list)  # Damage found on reopening (those points were recomputed)
    checks: dict = field(default_factory=dict)  # informational post-solve check causes -> number of solves
    device_memory_retries: int = 0  # point solves tried again after the device ran out of memory

    @property
    def failed_total(self) -> int:
        """Failed points in the store after this run (this run's and earlier runs')."""
        return self.failed + self.failed_before

    def __str__(self) -> str:
        total = self.n_points * self.n_realisations
        earlier = f" ({self.failed_before} of them failed in an earlier run)" if self.failed_before else ""
        lines = []
        if self.repaired:
            pts = sorted({(d.realisation, d.point) for d in self.repaired})
            lines.append(f"verification: {len(self.repaired)} damaged chunk(s) in {len(pts)} finished point(s); "
                         "recomputed:")
            lines += [f"  {d}" for d in self.repaired[:10]]
            if len(self.repaired) > 10:
                lines.append(f"  ... and {len(self.repaired) - 10} more")
        lines += [
            f"{self.done + self.failed} point solves in {self.seconds:.1f} s ({self.workers}, {self.device}): "
            f"{self.done} ok, {self.failed} failed, {self.skipped} already finished{earlier}, of {total}",
            f"results: {self.store}",
        ]
        for (k, i), r in list(self.reasons.items())[:5]:
            lines.append(f"  failed: realisation {k}, point {i}: {r}")
        if len(self.reasons) > 5:
            lines.append(f"  ... and {len(self.reasons) - 5} more (see the store's `reason` array)")
        if self.failed_total:
            lines.append(f"{self.failed_total} of {total} point(s) failed "
                         f"(`warpfibre show {self.store}` lists the reasons)")
        if self.device_memory_retries:
            lines.append(f"{self.device_memory_retries} point solve(s) were tried again after the device ran out of "
                         "memory (workers sharing one GPU: fewer workers avoid it)")
        for status, n in sorted(self.checks.items()):
            lines.append(f"{n} solve(s) {status}: G (the energy) is trustworthy, G_wall and G_stress are less "
                         "accurate than 1e-6 (each point's `result_status`; docs/solver.md, 'Trustworthy range')")
        return "\n".join(lines)


PROGRESS_TOPIC = "warpfibre-progress"  # dask event topic: one event per finished point solve


class _PointProgress:
    """The run's progress bar: one step per point solve (ok or failed), with elapsed time and ETA.

    Points are reported as they finish (:meth:`point`: serially by :func:`solve_realisation`, from dask
    workers as events on :data:`PROGRESS_TOPIC`) and again when their realisation's result arrives
    (:meth:`realisation`), which counts any whose event was lost or is late; each point counts once.
    Thread-safe (dask delivers events on the client's event-loop thread).
    """

    def __init__(self, total: int, enabled: bool):
        import threading

        from tqdm.auto import tqdm

        self._bar = tqdm(total=total, unit="point", desc="point solves", disable=not enabled, dynamic_ncols=True,
                         bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}, {rate_fmt}]{postfix}")
        self._seen: set[tuple[int, int]] = set()
        self._failed = 0
        self._lock = threading.Lock()

    @property
    def n(self) -> int:
        return len(self._seen)

    def point(self, realisation: int, point: int, ok: bool = True) -> None:
        with self._lock:
            key = (int(realisation), int(point))
            if key in self._seen:
                return
            self._seen.add(key)
            if not ok:
                self._failed += 1
                self._bar.set_postfix_str(f"{self._failed} failed", refresh=False)
            self._bar.update(1)

    def event(self, event) -> None:
        """A dask event ``(timestamp, {"realisation", "point", "ok"})`` from :func:`worker_progress`."""
        msg = event[1] if isinstance(event, (tuple, list)) and len(event) == 2 else event
        try:
            self.point(msg["realisation"], msg["point"], bool(msg.get("ok", True)))
        except (KeyError, TypeError):  # not ours
            pass

    def realisation(self, result: dict, points) -> None:
        """Count the points of a finished realisation that were not reported yet."""
        failed = set(result.get("reasons", {}))
        for i in points:
            self.point(result["realisation"], int(i), int(i) not in failed)

    def close(self) -> None:
        self._bar.close()


def worker_progress(realisation: int, point: int, ok: bool) -> None:
    """:func:`solve_realisation`'s ``progress`` in a dask worker: an event the runner's bar counts."""
    from distributed import get_worker

    try:
        get_worker().log_event(PROGRESS_TOPIC, {"realisation": int(realisation), "point": int(point), "ok": bool(ok)})
    except Exception:  # noqa: BLE001 - progress is best effort; the realisation's result counts the point anyway
        pass


def _warm_kernels(scene: Scene) -> None:
    """Compile the kernel variants the scene uses into this process's cache (before workers copy it)."""
    import warnings

    from .geometry import mikado

    net = mikado(60, 1.0, 2.5, seed=0)
    seen = set()
    for i in range(scene.n_points):
        cfg = scene.point_config(i)
        key = _key(cfg["model"], cfg["loading"]["boundary"], cfg["solver"])
        if key in seen:
            continue
        seen.add(key)
        # only a warm-up on a throwaway network: its warnings and errors are not about the user's scene
        # (the real solves report theirs)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                if scene.strains is not None:  # the co-rotational kernels: one small strain is enough
                    _solve_path(net, 1.0, 1e-4, cfg, ("segment_energy", "displacement"), strains=[1e-3])
                else:
                    _solve(net, 1.0, 1e-4, cfg, ("segment_energy", "displacement"))
            except Exception:  # noqa: BLE001
                pass


def _cache_root() -> Path | None:
    env = os.environ.get("WARP_CACHE_PATH")
    if env:
        return Path(env)
    try:
        import warp as wp

        from .warp_runtime import init_warp

        init_warp()
        return Path(wp.config.kernel_cache_dir).parent
    except Exception:  # noqa: BLE001
        return None


class _WorkerSetupMixin:
    """dask WorkerPlugin: a private Warp kernel cache per worker (seeded from ``seed_cache``) and,
    for ``workers='gpu'``, device ``cuda:<worker index>``; with ``one_line_warnings`` (workers this run
    started), Python warnings are printed as one line each, without the source line."""

    name = "warpfibre-worker-setup"

    def __init__(self, cache_dir: str, seed_cache: str | None, gpus: int = 0, one_line_warnings: bool = False):
        self.cache_dir = cache_dir
        self.seed_cache = seed_cache
        self.gpus = gpus
        self.one_line_warnings = one_line_warnings

    def setup(self, worker):
        wid = str(worker.name).replace("/", "_").replace(":", "_")
        d = Path(self.cache_dir) / f"worker-{wid}"
        if not d.exists() and self.seed_cache and Path(self.seed_cache).is_dir():
            shutil.copytree(self.seed_cache, d, dirs_exist_ok=True, ignore=shutil.ignore_patterns("workers"))
        d.mkdir(parents=True, exist_ok=True)
        os.environ["WARP_CACHE_PATH"] = str(d)
        if self.gpus:
            try:
                index = int(worker.name) % self.gpus
            except (TypeError, ValueError):  # named workers: a stable hash (str hash is salted per process)
                index = zlib.crc32(str(worker.name).encode()) % self.gpus
            os.environ[DEVICE_ENV] = f"cuda:{index}"
        if getattr(self, "one_line_warnings", False):
            import warnings

            def show(message, category, filename, lineno, file=None, line=None):
                print(f"warpfibre: worker {worker.name}: {category.__name__}: {message}", file=sys.stderr, flush=True)

            warnings.showwarning = show


_worker_setup_class = None


def __getattr__(name):  # WorkerSetup subclasses distributed's WorkerPlugin, imported only when used
    global _worker_setup_class
    if name == "WorkerSetup":
        if _worker_setup_class is None:
            from distributed.diagnostics.plugin import WorkerPlugin

            _worker_setup_class = type("WorkerSetup", (_WorkerSetupMixin, WorkerPlugin), {"__module__": __name__})
        return _worker_setup_class
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _gpu_count() -> int:
    from .warp_runtime import init_warp

    init_warp()
    import warp as wp

    return int(wp.get_cuda_device_count())


def run_scene(
    scene,
    out,
    *,
    resume: bool = True,
    overwrite: bool = False,
    workers: int | str | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    hooks=None,
    overrides: dict | None = None,
    retry_failed: bool = False,
) -> RunSummary:
    """Run every pending (point, realisation) of ``scene`` into the store ``out``.

    resume: reuse an existing store written by the same scene, skipping
    finished work (a store of another scene raises
    :class:`~warpfibre.store.StoreMismatch` unless ``overwrite``). A
    reopened store is verified first: finished points with missing or
    unreadable chunks are recomputed (``summary.repaired`` lists them).
    overwrite only ever replaces a warpfibre results store (scene
    fingerprint present, no foreign files in it, not the working or home
    directory or the scene's folder); anything else is refused
    (:func:`~warpfibre.store.check_target`). The run holds the store's lock
    (:class:`~warpfibre.store.StoreLock`) throughout: a second run on the
    same store is refused with :class:`~warpfibre.store.StoreLocked`.
    resume=False with an existing store of the same scene also needs
    ``overwrite`` (it is never silently discarded). workers: ``None``/``1``
    serial, ``N`` a LocalCluster of N processes, ``"gpu"`` one worker per
    CUDA device; scheduler: address of an existing dask scheduler.
    hooks: ``{name: callable(Solve)}`` run after every solve, their returned
    arrays stored with the point (module docstring; read with
    ``open_store(out).hook_results(name)``); they run in the dask workers
    for parallel runs. overrides: dotted-path scene overrides
    (``{"solver.device": "cuda", "ensemble.realisations": 20}``) applied
    with :meth:`Scene.with_overrides`; the overridden scene is what the store
    records (and its fingerprint is what resume compares). retry_failed:
    solve the points an earlier run recorded as failed again (e.g. after
    running out of device memory); by default they count as finished work.
    """
    scene = load_scene(scene)
    if overrides:
        scene = scene.with_overrides(overrides)
    hooks = _check_hooks(hooks)
    out = Path(out)
    if not resume and not overwrite and out.exists():
        raise InputError(f"--out {str(out)!r}: exists; pass --resume to continue it or --overwrite to replace it")
    workers, gpus = _resolve_workers(workers)  # every argument is checked before the store is touched
    raise_if_held(out)  # a store another run is still creating is busy, not foreign
    check_target(out, scene, overwrite=overwrite)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        lock = StoreLock.acquire(out)  # held for the whole run: a second writer is refused
    except BaseException:
        if created:
            _rmdir_if_empty(out)
        raise
    try:
        return _run_locked(scene, out, lock, overwrite, workers, gpus, scheduler, progress, hooks, retry_failed)
    finally:
        lock.release()


def _resolve_workers(workers) -> tuple[int | None, int]:
    """(number of workers or None for serial, GPUs used) from ``workers`` (None, N, "N" or "gpu")."""
    if workers == "gpu":
        gpus = _gpu_count()
        if gpus == 0:
            raise InputError("--workers gpu: no CUDA device is available (use --workers N for CPU processes)")
        return gpus, gpus
    if workers is None:
        return None, 0
    try:
        n = int(workers)
    except (TypeError, ValueError):
        raise InputError(f"--workers {workers!r}: must be a positive integer or 'gpu'") from None
    if n < 1:
        raise InputError(f"--workers {workers!r}: must be a positive integer or 'gpu'")
    return n, 0


def _run_locked(scene, out: Path, lock: StoreLock, overwrite, workers, gpus, scheduler, progress, hooks,
                retry_failed: bool = False) -> RunSummary:
    store = ResultStore.prepare(out, scene, overwrite=overwrite, lock=lock)
    P, R = scene.n_points, scene.n_realisations
    todo = store.pending(hooks, realisations=R, failed=retry_failed)
    summary = RunSummary(store=out, n_points=P, n_realisations=R, repaired=list(store.repaired))
    summary.skipped = P * R - sum(len(v) for v in todo.values())
    summary.failed_before = int(sum(1 for i, k in zip(*np.nonzero(store.status() == FAILED))
                                    if int(i) not in todo.get(int(k), ())))
    from .warp_runtime import resolve_device

    if os.environ.get(DEVICE_ENV):  # a worker placed by ``workers="gpu"`` (and what it solves on)
        device = os.environ[DEVICE_ENV]
    elif gpus:
        device = "cuda (one per worker)"
    elif todo:
        device = resolve_device(scene.data["solver"]["device"])
    else:  # nothing left to solve: a finished GPU study can be read back and analysed on a machine without one
        device = "none (nothing to solve)"
    summary.device = device
    started = time.time()
    t0 = time.perf_counter()
    bar = _PointProgress(sum(len(v) for v in todo.values()), progress and bool(todo))

    def account(r):
        for status, n in r.get("checks", {}).items():
            summary.checks[status] = summary.checks.get(status, 0) + n
        summary.done += r["ok"]
        summary.failed += r["failed"]
        summary.device_memory_retries += r.get("device_memory_retries", 0)
        for i, why in r["reasons"].items():
            summary.reasons[(r["realisation"], int(i))] = why
        bar.realisation(r, todo[r["realisation"]])

    try:
        if todo and scheduler is None and (workers is None or workers == 1):
            summary.workers = "serial"
            # the next realisation's networks are generated in a thread while this one solves (the solves
            # release the GIL in Warp and the factorisations; on a GPU they would otherwise wait for it)
            from concurrent.futures import ThreadPoolExecutor

            items = list(todo.items())
            pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="warpfibre-networks")
            try:
                ahead = pool.submit(base_networks, scene, *items[0]) if items else None
                for j, (k, pts) in enumerate(items):
                    nets = ahead.result()
                    ahead = pool.submit(base_networks, scene, *items[j + 1]) if j + 1 < len(items) else None
                    account(solve_realisation(scene, store, k, pts, hooks, progress=bar.point, networks=nets))
            finally:
                pool.shutdown(wait=False, cancel_futures=True)
        elif todo:
            # what an interrupted run records too (the label _run_dask returns names the cluster it made)
            summary.workers = f"dask scheduler {scheduler}" if scheduler else f"dask, {workers} worker(s)"
            summary.workers = _run_dask(scene, store, todo, workers, scheduler, gpus, account, hooks, lock.token,
                                        bar)
    finally:
        bar.close()
        summary.seconds = time.perf_counter() - t0
        store.record_run({
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(started)),
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "workers": summary.workers, "device": summary.device, "ok": summary.done, "failed": summary.failed,
            "skipped": summary.skipped, "seconds": summary.seconds, "argv": sys.argv,
            "device_memory_retries": summary.device_memory_retries,
            "hooks": {n: getattr(f, "__qualname__", repr(f)) for n, f in hooks.items()},
        })
        store.consolidate()
    return summary


def _run_dask(scene, store, todo, workers, scheduler, gpus, account, hooks=None, lock_token=None, bar=None) -> str:
    """Solve ``todo`` on dask; the workers write their chunks under the caller's lock (``lock_token``).

    bar: a :class:`_PointProgress`; the workers report each point solve to it as a dask event.
    """
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        client = Client(scheduler)
        label = f"dask scheduler {scheduler}"
    else:
        _warm_kernels(scene)
        cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=40)
        client = Client(cluster)
        label = f"dask LocalCluster, {workers} worker(s)" + (" (one per GPU)" if gpus else "")
    try:
        root = _cache_root()
        cache_dir = root / "workers" if root else Path.home() / ".cache" / "warpfibre" / "warp-workers"
        client.register_plugin(__getattr__("WorkerSetup")(str(cache_dir), str(root) if root else None, gpus,
                                                          one_line_warnings=cluster is not None))
        if bar is not None:
            client.subscribe_topic(PROGRESS_TOPIC, bar.event)
        futures = [client.submit(solve_realisation, scene, str(store.path), k, pts, hooks or None, lock_token,
                                 worker_progress if bar is not None else None, key=f"realisation-{k}", pure=False)
                   for k, pts in todo.items()]
        for fut in as_completed(futures):
            account(fut.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return label
