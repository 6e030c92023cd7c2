"""Scenes: load a TOML study description, validate it before any compute, expand its sweep.

:func:`load_scene` returns a :class:`Scene`: the validated document with
defaults filled in (``scene.data``), its sweep expanded into
``scene.points`` (one dict ``{"inclusion.angle": 0.3, ...}`` per sweep
point) and :meth:`Scene.point_config` giving the full configuration of one
point. Every problem is reported at once, one line per problem, each naming
the key path and the offending value (:class:`SceneError`).
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import hashlib
import itertools
import json
import math
import os
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .schema import NETWORK_KINDS, ONE_OF, OUTPUT_NAMES, REQUIRED, SCHEMA, STRAIN_PATH_KEYS, Param, scalar_paths

__all__ = [
    "Scene",
    "SceneError",
    "load_scene",
    "default_scene",
    "default_scene_text",
    "device_problems",
    "resolve_network",
    "nominal_lc",
    "override_scene",
    "path_options",
    "strain_path",
    "to_toml",
]

DEFAULT_STRAIN_STEPS = 20  # strains a path stores when loading.gamma_max is given without strain_steps
#: outputs a large-strain path can store (the others are defined by the linear solve's one small strain)
PATH_OUTPUTS = ("energies", "segment_energy", "displacement", "geometry")


class SceneError(InputError):
    """A scene is invalid; ``problems`` lists one message per problem."""

    def __init__(self, problems: list[str], source: str | None = None):
        self.problems = list(dict.fromkeys(problems))  # de-duplicated, ordered
        head = f"invalid scene {source}" if source else "invalid scene"
        n = len(self.problems)
        super().__init__(f"{head} ({n} problem{'s' if n != 1 else ''}):\n  " + "\n  ".join(self.problems))


# ------------------------------------------------------------------ helpers
def _fmt(v) -> str:
    return json.dumps(v) if isinstance(v, str) else repr(v)


def _suggest(key: str, known) -> str:
    m = difflib.get_close_matches(key, list(known), n=1, cutoff=0.6)
    return f"; did you mean {m[0]!r}?" if m else f"; known keys: {', '.join(sorted(known))}"


def _check_value(path: str, p: Param, v) -> tuple[Any, str | None]:
    """(normalised value, problem or None) of ``v`` for parameter ``p``."""
    t = p.type
    if t == "float":
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return v, f"{path} = {_fmt(v)}: must be a number, got {type(v).__name__}"
        v = float(v)
        if not math.isfinite(v):
            return v, f"{path} = {v!r}: must be finite"
    elif t == "int":
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        if isinstance(v, bool) or not isinstance(v, int):
            return v, f"{path} = {_fmt(v)}: must be an integer, got {type(v).__name__}"
    elif t == "bool":
        if not isinstance(v, bool):
            return v, f"{path} = {_fmt(v)}: must be true or false, got {type(v).__name__}"
        return v, None
    elif t == "str":
        if not isinstance(v, str):
            return v, f"{path} = {_fmt(v)}: must be a string, got {type(v).__name__}"
        if p.choices and v not in p.choices:
            return v, f"{path} = {_fmt(v)}: must be {p.describe_range()}" + _suggest(v, p.choices).replace("known keys", "choices")
        return v, None
    elif t == "str_list":
        if isinstance(v, str):
            v = [v]
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            return v, f"{path} = {_fmt(v)}: must be a list of strings"
        for x in v:
            if p.choices and x not in p.choices:
                return v, f"{path}: unknown entry {x!r}" + _suggest(x, p.choices).replace("known keys", "choices")
        return list(dict.fromkeys(v)), None
    elif t == "float_list":
        if not isinstance(v, list) or not v or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v):
            return v, f"{path} = {_fmt(v)}: must be a non-empty list of numbers"
        v = [float(x) for x in v]
        for x in v:
            lo_bad = p.lo is not None and (x <= p.lo if p.lo_open else x < p.lo)
            hi_bad = p.hi is not None and (x >= p.hi if p.hi_open else x > p.hi)
            if not math.isfinite(x) or lo_bad or hi_bad:
                return v, (f"{path} = {_fmt(v)}: entry {x!r} must be finite and {p.describe_range()}"
                           + (f" ({p.hint})" if p.hint else ""))
        return v, None
    elif t == "table":
        if not isinstance(v, dict) or not all(isinstance(x, (int, float, str, bool)) for x in v.values()):
            return v, f"{path} = {_fmt(v)}: must be a table of scalars"
        return dict(v), None
    elif t == "range":
        try:
            edges = _range_values(path, v)
        except SceneError as e:
            return v, e.problems[0]
        if len(edges) < 2 or any(b <= a for a, b in zip(edges, edges[1:])) or edges[0] < 0:
            return v, f"{path} = {_fmt(v)}: must give >= 2 strictly increasing non-negative values"
        return v, None
    lo_bad = p.lo is not None and (v <= p.lo if p.lo_open else v < p.lo)
    hi_bad = p.hi is not None and (v >= p.hi if p.hi_open else v > p.hi)
    if lo_bad or hi_bad:
        return v, f"{path} = {v!r}: must be {p.describe_range()}" + (f" ({p.hint})" if p.hint else "")
    return v, None


def _range_values(path: str, spec) -> list:
    """A list, or ``{start, stop, num, log}`` (linspace / geomspace), as a list of values."""
    if isinstance(spec, list):
        if not spec:
            raise SceneError([f"{path} = []: needs at least one value"])
        return spec
    if not isinstance(spec, dict):
        raise SceneError([f"{path} = {_fmt(spec)}: must be a list or a table {{start, stop, num[, log]}}"])
    known = {"start", "stop", "num", "log"}
    for k in spec:
        if k not in known:
            raise SceneError([f"{path}.{k}: unknown key" + _suggest(k, known)])
    missing = [k for k in ("start", "stop", "num") if k not in spec]
    if missing:
        raise SceneError([f"{path} = {_fmt(spec)}: a range needs start, stop and num (missing {', '.join(missing)})"])
    a, b, n, log = spec["start"], spec["stop"], spec["num"], spec.get("log", False)
    if any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in (a, b)) or not all(
        math.isfinite(x) for x in (a, b)
    ):
        raise SceneError([f"{path} = {_fmt(spec)}: start and stop must be finite numbers"])
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise SceneError([f"{path}.num = {_fmt(n)}: must be an integer >= 1"])
    if not isinstance(log, bool):
        raise SceneError([f"{path}.log = {_fmt(log)}: must be true or false"])
    if log and (a <= 0 or b <= 0):
        raise SceneError([f"{path} = {_fmt(spec)}: a log range needs start > 0 and stop > 0"])
    vals = np.geomspace(a, b, n) if log else np.linspace(a, b, n)
    return [float(x) for x in vals]  # their last bits may differ between NumPy versions: see point_key


def _key_value(v):
    """``v`` as it enters :meth:`Scene.point_key`: floats rounded to 12 significant digits."""
    if isinstance(v, float):
        return float(f"{v:.12g}")
    if isinstance(v, (list, tuple)):
        return [_key_value(x) for x in v]
    return v


# --------------------------------------------------------- derived geometry
def nominal_lc(net: dict) -> float:
    """The expected mean segment length l_c of a resolved network section (before generation)."""
    if net["kind"] == "voronoi":
        lam = net["n_seeds"] / (net["width"] * net["height"])
        return 2.0 / (3.0 * math.sqrt(lam))
    if net["kind"] == "mikado":
        from ..geometry.mikado import expected_l_over_lc

        nu = 2.0 * net["n_fibres"] * net["length"] ** 2 / (math.pi * net["width"] * net["height"])
        return net["length"] / expected_l_over_lc(nu) if nu > 0 else float("inf")
    return float(net.get("l_c", float("nan")))


def resolve_network(section: dict, base_dir: Path | None = None) -> dict:
    """Generator arguments of a validated ``network`` section: kind, sizes, counts, nominal l_c.

    Voronoi: ``n_seeds`` (from width_over_lc: M = (2 W/(3 l_c))^2), ``width``
    (default: nominal l_c = 1), ``height``. Mikado: ``n_fibres`` (from
    l_over_lc and W/L, Buffon), ``length``, ``width``, ``height``. File:
    ``path`` (absolute), ``width``, ``height`` and ``l_c`` read from the file.
    """
    kind = section["kind"]
    sub = section.get(kind, {})
    out: dict[str, Any] = {"kind": kind}
    if kind == "voronoi":
        if sub.get("n_seeds") is not None:
            M = int(sub["n_seeds"])
            W = sub.get("width") or 1.5 * math.sqrt(M)
            H = sub.get("height") or W
        else:
            wl = float(sub["width_over_lc"])
            W = sub.get("width") or wl
            H = sub.get("height") or W
            lc = W / wl
            M = max(3, int(round(4.0 * W * H / (9.0 * lc * lc))))
        out.update(n_seeds=M, width=float(W), height=float(H))
    elif kind == "mikado":
        from ..geometry.mikado import n_fibres_for

        L = sub.get("length") or float(sub.get("l_over_lc") or 1.0)
        W = sub.get("width") or float(sub["width_over_length"]) * L
        H = sub.get("height") or W
        if sub.get("n_fibres") is not None:
            N = int(sub["n_fibres"])
        else:
            N = n_fibres_for(float(sub["l_over_lc"]), W / L, H / W)
        out.update(n_fibres=N, length=float(L), width=float(W), height=float(H))
    else:
        p = Path(os.path.expanduser(sub["path"]))
        if not p.is_absolute() and base_dir is not None:
            p = base_dir / p
        out["path"] = str(p.resolve())
        try:
            from ..geometry.io import load_network

            net = load_network(out["path"])
        except InputError as e:
            raise SceneError([f"network.file.path = {_fmt(sub['path'])}: {e}"]) from None
        from ..geometry.network import BASE

        out.update(
            width=float(net.width), height=float(net.height), periodic=list(net.periodic),
            l_c=float(net.segment_lengths()[net.family == BASE].mean()),
        )
    out["l_c_nominal"] = nominal_lc(out)
    return out


def inclusion_length(inc: dict, l_c: float, net: dict) -> float:
    """L_i of an inclusion section for a network with mean segment length ``l_c``."""
    if inc.get("length") is not None:
        return float(inc["length"])
    if inc.get("length_over_lc") is not None:
        return float(inc["length_over_lc"]) * l_c
    if inc.get("length_over_L") is not None:
        return float(inc["length_over_L"]) * net["length"]
    return float(inc["length_over_width"]) * net["width"]


def inclusion_angle(inc: dict) -> float:
    return float(inc["angle"]) if inc.get("angle") is not None else math.radians(float(inc["angle_deg"]))


# ------------------------------------------------------- large-strain path
def strain_path(loading: dict) -> np.ndarray | None:
    """The stored strains (k,) of a validated ``[loading]`` section's large-strain path; None: a linear scene.

    ``strains`` as given, else ``strain_steps`` (default 20) strains from ``gamma_min`` to
    ``gamma_max``, log-spaced (default; gamma_min defaults to gamma_max/1000) or linearly spaced
    (``strain_spacing = "linear"``; gamma_min defaults to gamma_max/strain_steps). One step stores
    gamma_max alone.
    """
    if loading.get("strains") is not None:
        return np.asarray(loading["strains"], dtype=np.float64)
    if loading.get("gamma_max") is None:
        return None
    g_max = float(loading["gamma_max"])
    n = int(loading.get("strain_steps") or DEFAULT_STRAIN_STEPS)
    if n == 1:
        return np.array([g_max])
    if (loading.get("strain_spacing") or "log") == "log":
        g_min = float(loading.get("gamma_min") or g_max * 1e-3)
        return np.geomspace(g_min, g_max, n)
    g_min = float(loading.get("gamma_min") or g_max / n)
    return np.linspace(g_min, g_max, n)


def _is_path(loading: dict) -> bool:
    return any(loading.get(k) is not None for k in STRAIN_PATH_KEYS)


def path_options(cfg: dict, outputs: tuple[str, ...] = ()):
    """The :class:`~warpfibre.solve.nonlinear.PathOptions` of a strain-path point's configuration.

    ``solver.options`` may set any scalar field of PathOptions (``max_step``, ``allow_jumps``, ...)
    and of NewtonOptions (``rtol``, ``max_iterations``, ``method`` = the factor of K_T, ``policy``,
    ...), by name. ``policy`` defaults to ``"always"`` (a fresh factor of K_T at every Newton
    iteration), so that a point's result depends on its own computation alone and is reproduced bit
    for bit; ``"measured"`` reuses factors where the measured timings say it pays, so the last digits
    then depend on the machine's speed. outputs: the per-strain fields to keep
    (``displacement``, ``segment_energy``). Raises InputError naming ``solver.options.<key>``.
    """
    import dataclasses as dc

    from ..solve.newton import NewtonOptions
    from ..solve.nonlinear import PathOptions

    newton_keys = {f.name for f in dc.fields(NewtonOptions)}
    path_keys = {f.name for f in dc.fields(PathOptions)} - {"newton", "outputs"}
    opts = dict(cfg["solver"].get("options") or {})
    for k, v in opts.items():
        if k not in newton_keys | path_keys:
            raise InputError(f"solver.options.{k} = {_fmt(v)}: not an option of the large-strain solver"
                             + _suggest(k, newton_keys | path_keys).replace("known keys", "options"))
    newton = {"policy": "always", **{k: v for k, v in opts.items() if k in newton_keys}}
    try:
        return PathOptions(newton=NewtonOptions(**newton), outputs=tuple(outputs),
                           **{k: v for k, v in opts.items() if k in path_keys})
    except InputError as e:
        raise InputError(f"solver.options: {e}") from None


def _path_problems(cfg: dict) -> list[str]:
    """What makes no sense in a strain-path point's configuration (one message per problem)."""
    problems: list[str] = []
    loading, solver = cfg["loading"], cfg["solver"]
    if loading.get("strains") is not None:
        for k in ("strain_steps", "gamma_min", "strain_spacing"):
            if loading.get(k) is not None:
                problems.append(f"loading.{k} = {_fmt(loading[k])}: only with loading.gamma_max "
                                "(loading.strains lists the strains itself)")
        g = loading["strains"]
        if any(b <= a for a, b in zip(g, g[1:])):
            problems.append(f"loading.strains = {_fmt(g)}: must be strictly increasing (the path loads from "
                            "the unstressed state at gamma = 0)")
    elif loading.get("gamma_max") is None:
        for k in ("strain_steps", "gamma_min", "strain_spacing"):
            if loading.get(k) is not None:
                problems.append(f"loading.{k} = {_fmt(loading[k])}: needs loading.gamma_max (the largest strain of "
                                "the path), or give the strains as loading.strains = [...]")
    else:
        g_max, n = loading["gamma_max"], loading.get("strain_steps") or DEFAULT_STRAIN_STEPS
        if n == 1:
            for k in ("gamma_min", "strain_spacing"):
                if loading.get(k) is not None:
                    problems.append(f"loading.{k} = {_fmt(loading[k])}: has no effect with loading.strain_steps = 1 "
                                    "(the path stores gamma_max alone)")
        if loading.get("gamma_min") is not None and loading["gamma_min"] >= g_max:
            problems.append(f"loading.gamma_min = {loading['gamma_min']!r}: must be below loading.gamma_max = {g_max!r}")
    for o in cfg["outputs"]["include"]:
        if o not in PATH_OUTPUTS:
            problems.append(f"outputs.include: {o!r} is an output of the linear solve (normalised by its one small "
                            f"strain); a large-strain path stores {', '.join(PATH_OUTPUTS)}")
    if solver["method"] != "auto":
        problems.append(f"solver.method = {_fmt(solver['method'])}: a large-strain path solves every step by "
                        "Newton-Krylov (PCG preconditioned by a sparse factor of the tangent); leave method = "
                        "\"auto\" (the factor: solver.options.method)")
    if solver.get("rtol") is not None:
        problems.append(f"solver.rtol = {solver['rtol']!r}: the linear PCG tolerance; a large-strain path's Newton "
                        "tolerance is solver.options.rtol")
    if solver["precision"] != "float64":
        problems.append(f"solver.precision = {_fmt(solver['precision'])}: the large-strain solver is float64 only")
    if not problems:
        try:
            path_options(cfg)
        except InputError as e:
            problems.append(str(e))
    return problems


# ------------------------------------------------------------------- Scene
@dataclass(frozen=True, eq=False)
class Scene:
    """A validated scene.

    data: the document with defaults filled in (no ``sweep``); axes: the sweep
    as a list of axes, each ``{path: [values]}`` (zipped within an axis,
    product across axes); points: one ``{path: value}`` per sweep point (row
    major over the axes); source: the file it came from; text: the TOML text.
    """

    data: dict
    axes: list[dict[str, list]]
    points: list[dict[str, Any]]
    source: str | None = None
    text: str | None = None
    base_dir: Path | None = field(default=None, repr=False)
    networks: list[dict] = field(default_factory=list, repr=False)
    overrides: dict = field(default_factory=dict)

    # ---------------------------------------------------------------- views
    @property
    def name(self) -> str:
        return self.data.get("name", "scene")

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def n_realisations(self) -> int:
        return int(self.data["ensemble"]["realisations"])

    @property
    def outputs(self) -> tuple[str, ...]:
        return tuple(self.data["outputs"]["include"])

    @property
    def sweep_paths(self) -> list[str]:
        return [p for ax in self.axes for p in ax]

    @property
    def has_inclusion(self) -> bool:
        return self.data.get("inclusion") is not None

    @property
    def strains(self) -> np.ndarray | None:
        """The stored strains (k,) of the scene's large-strain path (every point's); None: a linear scene."""
        return strain_path(self.data["loading"])

    def seed(self, realisation: int) -> int:
        """The geometry seed of realisation ``k``: base_seed + k (same for every sweep point)."""
        return int(self.data["ensemble"]["base_seed"]) + int(realisation)

    def point_config(self, i: int) -> dict:
        """The full configuration of sweep point ``i`` (overrides applied, network resolved)."""
        cfg = _apply(self.data, self.points[i])
        cfg["network_resolved"] = self.networks[i]
        return cfg

    def with_overrides(self, overrides: dict | None = None, **kw) -> "Scene":
        """This scene with dotted-path overrides applied (see :func:`override_scene`)."""
        return override_scene(self, dict(overrides or {}, **kw))

    def point_label(self, i: int) -> str:
        return ", ".join(f"{k}={_short(v)}" for k, v in self.points[i].items()) or "(no sweep)"

    def as_dict(self) -> dict:
        """The full document (defaults filled in) including the sweep, JSON-ready."""
        d = copy.deepcopy(self.data)
        if self.axes:
            d["sweep"] = {"axis": copy.deepcopy(self.axes)}
        return d

    @property
    def fingerprint(self) -> str:
        """sha256 of everything that changes results (not name/description)."""
        return self._digest(self._result_dict())

    @property
    def fingerprint_of_earlier_stores(self) -> str:
        """:attr:`fingerprint` as stores written while the device was part of it hold it for this scene (its
        ``solver.device`` included): a stored scene reproduces its store with either."""
        return self._digest(self._document_for_results())

    @property
    def ensemble_fingerprint_of_earlier_stores(self) -> str:
        """:attr:`ensemble_fingerprint` as stores written while the device was part of it hold it."""
        return self._ensemble_digest(self._document_for_results())

    @property
    def ensemble_fingerprint(self) -> str:
        """sha256 of everything that changes results except the number of realisations.

        Two scenes with the same ensemble fingerprint compute the same values for
        every realisation both have (realisation k always uses seed base_seed + k),
        so a store of one can be grown to the other (:meth:`ResultStore.prepare`).
        """
        return self._ensemble_digest(self._result_dict())

    def _ensemble_digest(self, d: dict) -> str:
        """The digest of the result document ``d`` without the number of realisations."""
        d["ensemble"].pop("realisations", None)
        return self._digest(d)

    @property
    def unswept_fingerprint(self) -> str:
        """sha256 of everything that changes results except the sweep values and the number of realisations.

        The base values of swept parameters are left out too (every point overrides them). Two scenes
        with the same unswept fingerprint and the same swept parameters compute the same values at every
        sweep point (:meth:`point_key`) and realisation both have, whatever other points either sweeps,
        so a store of one can be grown to the other (:meth:`ResultStore.prepare`).
        """
        d = self._result_dict()
        d["ensemble"].pop("realisations", None)
        d.pop("sweep", None)
        for path in self.sweep_paths:
            *head, last = path.split(".")
            t = d
            for h in head:
                t = t.get(h) if isinstance(t, dict) else None
            if isinstance(t, dict):
                t.pop(last, None)
        return self._digest(d)

    def point_key(self, i: int) -> str:
        """What identifies sweep point ``i`` among the points of any scene: its swept values, as canonical JSON
        (floats to 12 significant digits: a value computed on another machine may differ in its last bits)."""
        return json.dumps({k: _key_value(v) for k, v in self.points[i].items()}, sort_keys=True)

    def _document_for_results(self) -> dict:
        """The document without what only names it (name, description), a network file by its path."""
        d = self.as_dict()
        d.pop("name", None)
        d.pop("description", None)
        if d.get("network", {}).get("kind") == "file" or "file" in d.get("network", {}):
            d["network"]["file"] = dict(d["network"]["file"], path=str(self.networks[0].get("path", "")))
        return d

    def _result_dict(self) -> dict:
        d = self._document_for_results()
        # where a point is solved is not what it is: every device's solver certifies the same energy
        # tolerance, so a study stopped on a GPU machine resumes on a CPU one and back (each run's device is
        # in the store's ``runs``)
        d.get("solver", {}).pop("device", None)
        return d

    @staticmethod
    def _digest(d: dict) -> str:
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()

    def summary(self) -> str:
        kinds = sorted({n["kind"] for n in self.networks})
        lines = [
            f"scene {self.name!r}: {'/'.join(kinds)} network, "
            f"{'inclusion' if self.has_inclusion else 'no inclusion'}, "
            f"{self.n_points} sweep point(s) x {self.n_realisations} realisation(s) = "
            f"{self.n_points * self.n_realisations} solves (+ base solves)",
            f"  outputs: {', '.join(self.outputs)}",
        ]
        g = self.strains
        if g is not None:
            lines[0] = lines[0].replace(" solves (+ base solves)", " strain paths (+ base paths)")
            lines.insert(1, f"  large-strain path: {g.size} stored strain(s), gamma = {_short(float(g[0]))} ... "
                            f"{_short(float(g[-1]))} (co-rotational Newton-Krylov, docs/nonlinear.md)")
        for ax in self.axes:
            lines.append("  sweep axis: " + "; ".join(f"{k} = [{', '.join(_short(v) for v in vs)}]" for k, vs in ax.items()))
        return "\n".join(lines)


def _short(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _apply(data: dict, overrides: dict) -> dict:
    cfg = copy.deepcopy(data)
    for path, v in overrides.items():
        *head, last = path.split(".")
        d = cfg
        for h in head:
            if d.get(h) is None:
                d[h] = {}
            d = d[h]
        d[last] = v
    return cfg


# ---------------------------------------------------------------- loading
def default_scene_text() -> str:
    return resources.files("warpfibre.scene").joinpath("default.toml").read_text()


def default_scene() -> Scene:
    """The built-in default scene (``warpfibre/scene/default.toml``)."""
    return load_scene(default_scene_text(), source="<built-in default scene>")


def load_scene(scene, source: str | None = None, base_dir: Path | None = None) -> Scene:
    """A validated :class:`Scene` from a path, TOML text, a dict or a Scene.

    base_dir: where relative paths (``network.file.path``) are resolved
    (default: the scene file's folder, else the working directory).
    Raises :class:`SceneError` listing every problem (key path and value).
    """
    if isinstance(scene, Scene):
        return scene
    base_dir = Path(base_dir) if base_dir is not None else Path.cwd()
    text = None
    if isinstance(scene, dict):
        raw = copy.deepcopy(scene)
    else:
        if isinstance(scene, os.PathLike) or (isinstance(scene, str) and "\n" not in scene and "=" not in scene):
            p = Path(scene)
            if not p.is_file():
                raise SceneError([f"scene file {str(p)!r} does not exist"], source=str(p))
            text = p.read_text()
            source = source or str(p)
            base_dir = p.resolve().parent
        else:
            text = str(scene)
        try:
            raw = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise SceneError([f"not valid TOML: {e}"], source=source) from None
    data, axes, problems = _validate_document(raw)
    if problems:
        raise SceneError(problems, source=source)
    points = _expand(axes)
    networks, problems = [], []
    for i, pt in enumerate(points):
        cfg = _apply(data, pt)
        where = f" (sweep point {i}: {', '.join(f'{k}={_short(v)}' for k, v in pt.items())})" if pt else ""
        net, probs = _check_point(cfg, base_dir)
        networks.append(net)
        problems += [p + where for p in probs]
    if problems:
        raise SceneError(problems, source=source)
    return Scene(data=data, axes=axes, points=points, source=source, text=text, base_dir=base_dir, networks=networks)


def override_scene(scene, overrides: dict) -> Scene:
    """A new, re-validated :class:`Scene`: ``scene`` with ``overrides`` applied.

    overrides: ``{"solver.device": "cuda", "ensemble.realisations": 20,
    "solver.options": {"preconditioner": "schwarz"}}`` (dotted key paths; a
    value ``None`` removes the key). The result's ``text`` is TOML of the
    overridden document (so ``scene_toml`` in a store parses back to the scene
    that ran), headed by a comment naming the original source and the
    overrides; ``source`` is kept, ``overrides`` accumulates what was changed,
    and ``fingerprint`` is that of the overridden scene. Overriding a swept
    parameter is refused (the sweep would replace it at every point).
    """
    scene = load_scene(scene)
    if not overrides:
        return scene
    problems = []
    swept = set(scene.sweep_paths)
    for path in overrides:
        if not isinstance(path, str) or not path or path.startswith("sweep"):
            problems.append(f"override {path!r}: must be a dotted key path outside [sweep]")
        elif path in swept:
            problems.append(f"override {path!r}: is swept by this scene (the sweep sets it at every point)")
    if problems:
        raise SceneError(problems, source=scene.source)
    raw = tomllib.loads(scene.text) if scene.text else scene.as_dict()
    raw = copy.deepcopy(raw)
    for path, v in overrides.items():
        *head, last = path.split(".")
        d = raw
        for h in head:
            if not isinstance(d.get(h), dict):
                d[h] = {}
            d = d[h]
        if v is None:
            d.pop(last, None)
        else:
            d[last] = copy.deepcopy(v)
    merged = {**scene.overrides, **overrides}
    head = [f"# {scene.source or 'scene'} with overrides:"]
    head += [f"#   {k} = {_toml_value(v) if v is not None else '(removed)'}" for k, v in merged.items()]
    text = "\n".join(head) + "\n" + to_toml(raw)
    new = load_scene(text, source=scene.source, base_dir=scene.base_dir)
    return dataclasses.replace(new, overrides=merged)


def _toml_key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise InputError(f"cannot write {v!r} ({type(v).__name__}) as TOML")


def to_toml(doc: dict) -> str:
    """TOML text of a scene document (nested tables; dicts inside lists as inline tables)."""
    lines: list[str] = []

    def table(d: dict, prefix: list[str]):
        scal = {k: v for k, v in d.items() if not isinstance(v, dict)}
        subs = {k: v for k, v in d.items() if isinstance(v, dict)}
        if prefix and (scal or not subs):
            lines.append(f"\n[{'.'.join(_toml_key(p) for p in prefix)}]")
        for k, v in scal.items():
            if v is not None:
                lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        for k, v in subs.items():
            table(v, prefix + [k])

    table(doc, [])
    return "\n".join(lines).lstrip("\n") + "\n"


def _validate_table(path: str, table, schema: dict, problems: list) -> dict:
    """Type/range-check ``table`` against ``schema``; fill defaults; report unknown keys."""
    if not isinstance(table, dict):
        problems.append(f"{path} = {_fmt(table)}: must be a table")
        return {}
    out = {}
    for k, v in table.items():
        kp = f"{path}.{k}" if path else k
        if k not in schema:
            problems.append(f"{kp}: unknown key" + _suggest(k, schema))
            continue
        p = schema[k]
        if isinstance(p, dict):
            continue  # sub-tables are handled by the caller
        val, prob = _check_value(kp, p, v)
        if prob:
            problems.append(prob)
        out[k] = val
    for k, p in schema.items():
        if isinstance(p, Param) and k not in out:
            if p.default is REQUIRED:
                if not any(pr.startswith(f"{path}.{k}") for pr in problems):
                    problems.append(f"{path}.{k}: missing (required; {p.describe_range() or p.doc})")
            elif p.default is not None:
                out[k] = copy.deepcopy(p.default)
    return out


_SECTIONS = ("network", "inclusion", "materials", "loading", "model", "solver", "outputs", "ensemble", "sweep")


def _validate_document(raw: dict) -> tuple[dict, list, list]:
    problems: list[str] = []
    known_top = set(_SECTIONS) | set(SCHEMA[""])
    for k in raw:
        if k not in known_top:
            problems.append(f"{k}: unknown section" + _suggest(k, known_top))
    data = _validate_table("", {k: v for k, v in raw.items() if k in SCHEMA[""]}, SCHEMA[""], problems)
    if "network" not in raw:
        problems.append("network: missing section (kind = 'voronoi', 'mikado' or 'file' and its parameters)")
    if "materials" not in raw:
        problems.append("materials: missing section (mu and one of kappa, lb, lb_over_lc)")
    for sec in _SECTIONS[:-1]:
        if sec == "inclusion" and sec not in raw:
            data[sec] = None
            continue
        schema = SCHEMA[sec]
        table = raw.get(sec, {})
        data[sec] = _validate_table(sec, table, schema, problems)
        if sec == "network" and isinstance(table, dict):
            for kind in NETWORK_KINDS:
                if kind in table:
                    data[sec][kind] = _validate_table(f"network.{kind}", table[kind], schema[kind], problems)
    axes = _parse_sweep(raw.get("sweep"), problems)
    raw_loading = raw.get("loading") if isinstance(raw.get("loading"), dict) else {}
    if _is_path(data["loading"]):  # a strain path replaces the single small strain of the linear solve
        data["loading"].pop("gamma", None)
        if "gamma" in raw_loading:
            problems.append(f"loading.gamma = {_fmt(raw_loading['gamma'])}: a scene with a large-strain path "
                            "(loading.gamma_max or loading.strains) stores every strain of the path; leave gamma out")
        if any("loading.gamma" in ax for ax in axes):
            problems.append("sweep: 'loading.gamma' is the strain of the linear solve; a scene with a large-strain "
                            "path (loading.gamma_max or loading.strains) stores every strain of the path")
    return data, axes, problems


def _flatten_sweep(prefix: str, table: dict, out: dict):
    for k, v in table.items():
        path = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict) and not ({"start", "stop", "num"} & set(v)):
            _flatten_sweep(path, v, out)
        else:
            out[path] = v


def _parse_sweep(sweep, problems: list) -> list[dict[str, list]]:
    if sweep is None:
        return []
    if not isinstance(sweep, dict):
        problems.append(f"sweep = {_fmt(sweep)}: must be a table")
        return []
    mode = sweep.get("mode", "product")
    if mode not in ("product", "zip"):
        problems.append(f"sweep.mode = {_fmt(mode)}: must be 'product' or 'zip'")
        mode = "product"
    groups: list[tuple[str, dict]] = []
    flat: dict = {}
    _flatten_sweep("", {k: v for k, v in sweep.items() if k not in ("mode", "axis")}, flat)
    if flat:
        if mode == "zip":
            groups.append(("sweep", flat))
        else:
            groups += [("sweep", {k: v}) for k, v in flat.items()]
    axis = sweep.get("axis", [])
    if isinstance(axis, dict):
        axis = [axis]
    if not isinstance(axis, list):
        problems.append(f"sweep.axis = {_fmt(axis)}: must be an array of tables ([[sweep.axis]])")
        axis = []
    for n, ax in enumerate(axis):
        if not isinstance(ax, dict):
            problems.append(f"sweep.axis[{n}] = {_fmt(ax)}: must be a table")
            continue
        f: dict = {}
        _flatten_sweep("", ax, f)
        groups.append((f"sweep.axis[{n}]", f))
    known = scalar_paths(sweepable_only=True)
    allpaths = scalar_paths()
    axes, seen = [], set()
    for where, g in groups:
        ax: dict[str, list] = {}
        for path, spec in g.items():
            kp = f"{where}.{path}" if where != "sweep" else f"sweep.{path!r}" if "." in path else f"sweep.{path}"
            if path in seen:
                problems.append(f"{kp}: swept twice")
                continue
            seen.add(path)
            if path not in known:
                if path.startswith("loading.") and path.split(".", 1)[1] in STRAIN_PATH_KEYS:
                    problems.append(f"{kp}: {path!r} cannot be swept: every sweep point runs the same strain path "
                                    "(the store's strain dimension)")
                elif path in allpaths:
                    problems.append(f"{kp}: {path!r} cannot be swept (only scalar physics/model/solver parameters)")
                else:
                    problems.append(f"{kp}: unknown parameter {path!r}" + _suggest(path, known).replace("known keys", "sweepable parameters"))
                continue
            try:
                values = _range_values(kp, spec)
            except SceneError as e:
                problems += e.problems
                continue
            checked = []
            for v in values:
                val, prob = _check_value(f"{kp} value", known[path], v)
                if prob:
                    problems.append(prob)
                checked.append(val)
            ax[path] = checked
        if not ax:
            continue
        lens = {len(v) for v in ax.values()}
        if len(lens) > 1:
            problems.append(
                f"{where}: zipped parameters need lists of one length, got "
                + ", ".join(f"{k} ({len(v)})" for k, v in ax.items())
            )
            continue
        axes.append(ax)
    return axes


def _expand(axes: list[dict[str, list]]) -> list[dict]:
    if not axes:
        return [{}]
    per_axis = [[{k: vs[i] for k, vs in ax.items()} for i in range(len(next(iter(ax.values()))))] for ax in axes]
    return [{k: v for d in combo for k, v in d.items()} for combo in itertools.product(*per_axis)]


def _check_point(cfg: dict, base_dir: Path) -> tuple[dict, list[str]]:
    """Consistency checks of one fully specified point; returns (resolved network, problems)."""
    problems: list[str] = []
    net = cfg["network"]
    kind = net.get("kind")
    for sec, keys, required in ONE_OF:
        parts = sec.split(".")
        if parts[0] == "network" and parts[1] != kind:
            continue
        table = cfg.get(parts[0]) if len(parts) == 1 else (cfg.get(parts[0]) or {}).get(parts[1])
        if table is None:
            continue
        given = [k for k in keys if table.get(k) is not None]
        if len(given) > 1:
            problems.append(f"{sec}: give only one of {', '.join(keys)}, got " + ", ".join(f"{k} = {table[k]!r}" for k in given))
        elif not given and required:
            problems.append(f"{sec}: give one of {', '.join(keys)}")
    if kind not in NETWORK_KINDS:
        return {}, problems
    if kind not in net:
        problems.append(f"network.{kind}: missing table with the parameters of kind {kind!r}")
        return {"kind": kind}, problems
    if problems:
        return {"kind": kind}, problems
    sub = net[kind]
    if kind == "mikado":
        L = sub.get("length") or sub.get("l_over_lc") or 1.0
        W = sub.get("width") or (sub["width_over_length"] * L)
        H = sub.get("height") or W
        if L >= 0.5 * min(W, H):
            problems.append(
                f"network.mikado: fibre length L = {L:g} must be < min(width, height)/2 = {0.5 * min(W, H):g} "
                "(fibres would cross twice through the periodic images)"
            )
            return {"kind": kind}, problems
    try:
        resolved = resolve_network(net, base_dir)
    except SceneError as e:
        return {"kind": kind}, problems + e.problems
    except InputError as e:
        return {"kind": kind}, problems + [f"network.{kind}: {e}"]
    W, H, lc = resolved["width"], resolved["height"], resolved["l_c_nominal"]
    model, loading, solver = cfg["model"], cfg["loading"], cfg["solver"]
    if model["joints"] == "hinged" and kind == "voronoi":
        problems.append("model.joints = \"hinged\": hinged cross-links need a mikado (or file) network; Voronoi vertices are welded")
    if _is_path(loading):
        problems += _path_problems(cfg)
    elif loading["gamma"] == 0.0:
        problems.append("loading.gamma = 0.0: must be non-zero")
    elif abs(loading["gamma"]) > 0.1:
        problems.append(f"loading.gamma = {loading['gamma']!r}: the model is linear (small shear); use |gamma| <= 0.1 "
                        "(larger strains: a large-strain path, loading.gamma_max)")
    if loading["boundary"] == "lees_edwards" and kind == "file" and not all(resolved.get("periodic", (True, True))):
        problems.append(f"loading.boundary = \"lees_edwards\": the network file is not periodic in x and y ({resolved['periodic']})")
    if solver["precision"] == "float32" and solver["method"] != "pcg":
        problems.append(f"solver.precision = \"float32\": needs solver.method = \"pcg\" (the direct solver is float64), got method = {solver['method']!r}")
    if solver.get("rtol") is not None and solver["method"] == "direct":
        problems.append(f"solver.rtol = {solver['rtol']!r}: only used by method = \"pcg\" (method is \"direct\")")
    if solver["precision"] == "float32" and solver.get("rtol") is not None:
        from ..solve.pcg import FLOAT32_MIN_RTOL

        if solver["rtol"] < FLOAT32_MIN_RTOL:
            problems.append(f"solver.rtol = {solver['rtol']!r}: precision = \"float32\" reaches at best rtol "
                            f"{FLOAT32_MIN_RTOL:g} (its default when rtol is not given); use float64 for a tighter one")
    dev = solver["device"]
    if not (dev in ("cpu", "cuda", "auto") or (dev.startswith("cuda:") and dev[5:].isdigit())):
        problems.append(f"solver.device = {_fmt(dev)}: must be 'cpu', 'cuda', 'cuda:N' or 'auto'")
    inc = cfg.get("inclusion")
    if inc is not None:
        if inc.get("length_over_L") is not None and kind != "mikado":
            problems.append(f"inclusion.length_over_L = {inc['length_over_L']!r}: needs a mikado network (L is the Mikado fibre length)")
        else:
            Li = inclusion_length(inc, lc, resolved)
            th = inclusion_angle(inc)
            ext_x, ext_y = abs(Li * math.cos(th)), abs(Li * math.sin(th))
            key = next(k for k in ("length", "length_over_lc", "length_over_L", "length_over_width") if inc.get(k) is not None)
            if ext_x > W * (1 + 1e-12) or ext_y > H * (1 + 1e-12):
                problems.append(
                    f"inclusion.{key} = {inc[key]!r}: the inclusion (L_i = {Li:.4g} at nominal l_c = {lc:.4g}, "
                    f"angle {th:.4g} rad) is longer than the box {W:.4g} x {H:.4g}"
                )
            elif math.isfinite(lc) and Li < lc:
                problems.append(
                    f"inclusion.{key} = {inc[key]!r}: the inclusion (L_i = {Li:.4g}) is shorter than one cell "
                    f"(nominal l_c = {lc:.4g}): it would cross fewer than two segments on average and add no "
                    f"inclusion segment; give L_i >= l_c (length_over_lc >= 1)"
                )
    out = cfg["outputs"]
    if "delta_theta" in out["include"]:
        edges = _range_values("outputs.delta_theta_r_over_lc", out["delta_theta_r_over_lc"])
        if edges[-1] * lc > 0.5 * min(W, H):
            problems.append(
                f"outputs.delta_theta_r_over_lc: largest r = {edges[-1]:g} l_c = {edges[-1] * lc:.4g} exceeds half the box "
                f"({0.5 * min(W, H):.4g})"
            )
    return resolved, problems


def _cuda_device_count() -> int:
    from ..warp_runtime import init_warp

    init_warp()
    import warp as wp

    return int(wp.get_cuda_device_count()) if wp.is_cuda_available() else 0


def device_problems(scene) -> tuple[list[str], list[str]]:
    """(problems, notes) of ``solver.device`` on *this* machine (``warpfibre validate``).

    :func:`load_scene` checks only the form of the device string (a store's scene must load anywhere);
    this checks that the device exists here: ``"cuda"`` / ``"cuda:N"`` without such a CUDA device is a
    problem (a run here would fail), ``"auto"`` without one is a note (the solves would run on the CPU).
    """
    scene = load_scene(scene)
    dev = scene.data["solver"]["device"]
    if dev == "cpu":
        return [], []
    n = _cuda_device_count()
    if dev == "auto":
        return [], ([] if n else ['solver.device = "auto": no CUDA device on this machine; the solves would run on the CPU'])
    index = 0 if dev == "cuda" else int(dev[5:])
    if n == 0:
        return [f"solver.device = {_fmt(dev)}: no CUDA device is available on this machine (a run here would fail); "
                f"use 'cpu', or 'auto' (CUDA if available, else CPU)"], []
    if index >= n:
        return [f"solver.device = {_fmt(dev)}: this machine has {n} CUDA device(s) (cuda:0 to cuda:{n - 1})"], []
    return [], []


def delta_theta_edges(outputs: dict) -> np.ndarray:
    return np.asarray(_range_values("outputs.delta_theta_r_over_lc", outputs["delta_theta_r_over_lc"]), dtype=np.float64)

