"""The results store: one zarr v3 group per study (layout in docs/store.md).

Root arrays are preallocated when the store is created, so concurrent workers
only ever write disjoint chunks (chunk = one sweep point x one realisation):

* coordinates: ``point``, ``realisation``, ``seed`` (per realisation), one
  array per swept parameter path over ``point`` (e.g. ``inclusion.angle_deg``),
  ``family`` / ``mode`` labels, ``r_over_lc`` (delta_theta bins);
* ``status`` (0 pending, 1 ok, 2 failed) and ``reason`` per (point, realisation);
* scalar results (energies, moduli, dH/H0, solver record ...) per
  (point, realisation[, family, mode | r_bin]).

Ragged data lives in ``realisations/r{k:05d}/p{i:04d}/`` (segment_energy,
displacement, nonaffine, geometry arrays), one realisation at a time.
A point's ``status`` chunk is written last, after its data has been flushed
to disk, so ``status == 1`` means the point's data is complete and durable.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import uuid
import platform
import shutil
import subprocess
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from ..errors import InputError
from .durable import DurableStore, remove_partial_files
from ..checks import jsonable as _jsonable

__all__ = [
    "PENDING",
    "OK",
    "FAILED",
    "FAMILIES",
    "MODES",
    "Var",
    "ResultStore",
    "StoreMismatch",
    "variables",
    "open_store",
    "provenance",
]

PENDING, OK, FAILED = 0, 1, 2
STATUS_MEANINGS = {PENDING: "pending", OK: "ok", FAILED: "failed"}
FAMILIES = ("all", "base", "inclusion")
MODES = ("total", "stretch", "bend", "shear")
STORE_FORMAT = 1
REALISATIONS_GROUP = "realisations"
ANALYSIS_GROUP = "analysis"
HOOKS_GROUP = "hooks"
_TMP_PREFIX = "_tmp_"


class StoreMismatch(InputError):
    """The store exists and was written by a different scene (or is not a warpfibre store)."""


@dataclass(frozen=True)
class Var:
    """One root array over (point, realisation, *extra)."""

    name: str
    dtype: str = "float64"
    extra: tuple[tuple[str, int], ...] = ()
    fill: Any = float("nan")
    long_name: str = ""
    units: str = ""


def variables(scene) -> list[Var]:
    """The root result arrays a scene stores (only what it asks for)."""
    inc = scene.has_inclusion
    outs = scene.outputs
    walls = any(scene.point_config(i)["loading"]["boundary"] == "walls" for i in range(scene.n_points))
    v = [
        Var("status", "int8", fill=PENDING, long_name="0 pending, 1 ok, 2 failed"),
        Var("reason", "str", fill="", long_name="failure reason (empty if ok)"),
        Var("result_status", "str", fill="", long_name="post-solve checks: ok, or the failed causes joined by +"),
        Var("H", long_name="total energy H (with inclusion if any)", units="force x length"),
        Var("G", long_name="shear modulus 2H/(gamma^2 A)", units="force / length"),
        Var("G_affine", long_name="affine modulus of the solved network", units="force / length"),
        Var("G_over_affine", long_name="G / G_affine"),
        Var("G_stress", long_name="G from the virial stress", units="force / length"),
        Var("l_c", long_name="measured mean base segment length l_c", units="length"),
        Var("kappa", long_name="base bending stiffness used", units="force x length^2"),
        Var("l_b", long_name="base bending length sqrt(kappa/mu)", units="length"),
        Var("n_nodes", "int64", fill=-1, long_name="nodes of the solved network"),
        Var("n_segments", "int64", fill=-1, long_name="segments of the solved network"),
        Var("n_dof", "int64", fill=-1, long_name="free degrees of freedom"),
        Var("solver_iterations", "int64", fill=-1, long_name="solver iterations (0: direct)"),
        Var("solver_residual", long_name="final relative residual"),
        Var("solver_seconds", long_name="solve time", units="s"),
        Var("seconds", long_name="wall time of this point (model + solve + outputs)", units="s"),
    ]
    if walls:
        v.append(Var("G_wall", long_name="G from the top-wall reaction", units="force / length"))
    if inc:
        v += [
            Var("H0", long_name="energy of the base network without inclusion (same realisation)", units="force x length"),
            Var("G0", long_name="shear modulus of the base network", units="force / length"),
            Var("dH_over_H0", long_name="relative energy increase (H - H0)/H0"),
            Var("L_i", long_name="inclusion length", units="length"),
            Var("angle_i", long_name="inclusion angle theta_i", units="rad"),
            Var("mu_i", long_name="inclusion stretching stiffness", units="force"),
            Var("kappa_i", long_name="inclusion bending stiffness", units="force x length^2"),
            Var("n_inclusion_segments", "int64", fill=-1, long_name="segments of the inclusion"),
            Var("base_seconds", long_name="wall time of the shared base solve", units="s"),
        ]
    if "energies" in outs:
        v.append(Var("energy", extra=(("family", 3), ("mode", 4)), long_name="energy by family and mode", units="force x length"))
        if inc:
            v.append(Var("energy_H0", extra=(("mode", 4),), long_name="base network energy by mode", units="force x length"))
    if "nonaffine" in outs:
        v += [
            Var("nonaffine_mean", long_name="mean |U - U_aff| / (gamma W_y) over nodes"),
            Var("nonaffine_rms", long_name="rms |U - U_aff| / (gamma W_y) over nodes"),
        ]
    if "delta_theta" in outs:
        from ..scene.scene import delta_theta_edges

        nb = len(delta_theta_edges(scene.data["outputs"])) - 1
        v += [
            Var("delta_theta", extra=(("r_bin", nb),), long_name="<dtheta^2(r)>/gamma^2 over interior node pairs"),
            Var("delta_theta_counts", "int64", extra=(("r_bin", nb),), fill=0, long_name="pairs per r bin"),
        ]
    return v


# -------------------------------------------------------------- provenance
def _git_revision() -> str | None:
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
        if rev.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=5)
        return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def provenance() -> dict:
    """Package version, git revision, library versions and host of this process."""
    from .. import __version__

    vers = {"python": platform.python_version(), "numpy": np.__version__, "zarr": zarr.__version__}
    try:
        import warp

        vers["warp"] = warp.config.version
    except Exception:  # pragma: no cover - warp is a hard dependency
        pass
    return {
        "warpfibre_version": __version__,
        "git_revision": _git_revision(),
        "versions": vers,
        "host": platform.node(),
        "platform": platform.platform(),
    }


@dataclass(eq=False)
class ResultStore:
    """A results store on disk. Create/open with :meth:`prepare` (run) or :func:`open_store` (read)."""

    path: Path
    mode: str = "r"
    _group: Any = field(default=None, repr=False)
    _arrays: dict = field(default_factory=dict, repr=False)

    # ----------------------------------------------------------- opening
    @property
    def group(self) -> zarr.Group:
        if self._group is None:
            store = DurableStore(self.path, read_only=self.mode == "r")
            self._group = zarr.open_group(store=store, mode="r" if self.mode == "r" else "r+", use_consolidated=False)
        return self._group

    @property
    def attrs(self) -> dict:
        return dict(self.group.attrs)

    def array(self, name: str) -> zarr.Array:
        a = self._arrays.get(name)
        if a is None:
            a = self._arrays[name] = self.group[name]
        return a

    @classmethod
    def prepare(cls, path, scene, *, overwrite: bool = False) -> "ResultStore":
        """Open ``path`` for running ``scene``: create it, or reopen it if the same scene wrote it.

        A store written by a different scene (other fingerprint) or a
        non-empty directory that is not a warpfibre store raises
        :class:`StoreMismatch` unless ``overwrite``.
        """
        path = Path(path)
        if path.exists():
            fp, name = _read_fingerprint(path)
            if fp == scene.fingerprint and not overwrite:
                st = cls(path, mode="r+")
                if st.attrs.get("layout_complete"):
                    remove_partial_files(path)
                    _remove_tmp_analyses(path)
                    return st
            elif not overwrite:
                if fp is None and path.is_dir() and not any(path.iterdir()):
                    pass
                elif fp is None:
                    raise StoreMismatch(
                        f"--out {str(path)!r}: exists and is not a warpfibre results store; "
                        "choose another path or pass --overwrite to replace it"
                    )
                else:
                    raise StoreMismatch(
                        f"--out {str(path)!r}: was written by a different scene ({name!r}, fingerprint {fp[:12]}) "
                        f"than {scene.name!r} ({scene.fingerprint[:12]}); pass --overwrite to replace it "
                        "or choose another path"
                    )
            if path.is_dir():
                shutil.rmtree(path)
            else:
                path.unlink()
        return cls._create(path, scene)

    @classmethod
    def _create(cls, path: Path, scene) -> "ResultStore":
        store = DurableStore(path)
        root = zarr.open_group(store=store, mode="w")
        P, R = scene.n_points, scene.n_realisations
        paths = scene.sweep_paths
        coords = " ".join(["seed", *paths])

        def coord(name, values, dim, attrs=None):
            values = np.asarray(values)
            dtype = str if values.dtype.kind in "UO" else values.dtype
            a = root.create_array(name, shape=values.shape, chunks=values.shape or None, dtype=dtype,
                                  dimension_names=[dim], attributes=attrs or {}, fill_value="" if dtype is str else None)
            a[...] = values
            return a

        coord("point", np.arange(P, dtype=np.int32), "point", {"long_name": "sweep point index"})
        coord("realisation", np.arange(R, dtype=np.int32), "realisation", {"long_name": "realisation index"})
        coord("seed", np.array([scene.seed(k) for k in range(R)], dtype=np.int64), "realisation",
              {"long_name": "geometry seed (same at every sweep point)"})
        for p in paths:
            vals = [pt[p] for pt in scene.points]
            arr = np.array(vals)
            if arr.dtype.kind == "b":
                arr = arr.astype(np.int8)
            coord(p, arr, "point", {"long_name": f"swept parameter {p}"})
        coord("family", np.array(FAMILIES), "family")
        coord("mode", np.array(MODES), "mode")
        if "delta_theta" in scene.outputs:
            from ..scene.scene import delta_theta_edges

            e = delta_theta_edges(scene.data["outputs"])
            coord("r_over_lc", 0.5 * (e[1:] + e[:-1]), "r_bin", {"long_name": "bin centre r / l_c"})
            coord("r_edges_over_lc", e, "r_edge", {"long_name": "bin edges r / l_c"})
        for v in variables(scene):
            shape = (P, R) + tuple(n for _, n in v.extra)
            chunks = (1, 1) + tuple(n for _, n in v.extra)
            attrs = {"long_name": v.long_name, "coordinates": coords}
            if v.units:
                attrs["units"] = v.units
            if v.name == "status":
                attrs["flag_values"] = [PENDING, OK, FAILED]
                attrs["flag_meanings"] = "pending ok failed"
            root.create_array(
                v.name, shape=shape, chunks=chunks, dtype=str if v.dtype == "str" else v.dtype,
                fill_value=v.fill, dimension_names=["point", "realisation", *(d for d, _ in v.extra)], attributes=attrs,
            )
        root.create_group(REALISATIONS_GROUP, attributes={"layout": "r{k:05d}/p{i:04d}: ragged per-point data"})
        now = _now()
        root.attrs.update(_jsonable({
            "store_format": STORE_FORMAT,
            "scene_name": scene.name,
            "scene_fingerprint": scene.fingerprint,
            "scene": scene.as_dict(),
            "scene_toml": scene.text,
            "scene_source": scene.source,
            "scene_dir": str(scene.base_dir) if scene.base_dir else None,
            "scene_overrides": dict(getattr(scene, "overrides", {}) or {}),
            "point_labels": [scene.point_label(i) for i in range(P)],
            "sweep_paths": paths,
            "outputs": list(scene.outputs),
            "n_points": P,
            "n_realisations": R,
            "created": now,
            "updated": now,
            "runs": [],
            **provenance(),
            "layout_complete": True,
        }))
        st = cls(path, mode="r+", _group=root)
        st.consolidate()
        return st

    def consolidate(self) -> None:
        """Write consolidated metadata (what ``xarray.open_zarr`` reads first); main process only."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            zarr.consolidate_metadata(DurableStore(self.path))
        self._group = None
        self._arrays = {}

    # ------------------------------------------------------------ status
    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.array("status").shape)

    def status(self) -> np.ndarray:
        """(point, realisation) int8: 0 pending, 1 ok, 2 failed."""
        return np.asarray(self.array("status")[...])

    def reasons(self) -> np.ndarray:
        r = self.array("reason")[...]
        return np.array(np.asarray(r).tolist(), dtype=object).reshape(self.shape)

    def pending(self, hooks=()) -> dict[int, list[int]]:
        """{realisation: [pending points]} for every realisation with work left.

        hooks: names of solve hooks the run uses (:func:`warpfibre.run.run_scene`);
        a finished (ok) point that lacks the results of one of them is pending too.
        """
        s = self.status()
        todo = s == PENDING
        for name in hooks:
            for i, k in zip(*np.nonzero(s == OK)):
                if not todo[i, k] and not self.has_hook_result(name, int(k), int(i)):
                    todo[i, k] = True
        return {int(k): [int(i) for i in np.flatnonzero(todo[:, k])] for k in range(s.shape[1]) if np.any(todo[:, k])}

    def status_digest(self) -> str:
        """sha256 of the status array: changes whenever a point is finished (used to date analyses)."""
        return hashlib.sha256(np.ascontiguousarray(self.status()).tobytes()).hexdigest()

    # ------------------------------------------------------------ writing
    def point_group_path(self, realisation: int, point: int) -> str:
        return f"{REALISATIONS_GROUP}/r{realisation:05d}/p{point:04d}"

    def write_point(self, realisation: int, point: int, scalars: dict, fields: dict | None = None,
                    geometry=None, hooks: dict | None = None) -> None:
        """Write one point's results; its status chunk (ok) is written last, after a disk flush.

        hooks: ``{hook name: {array name: array-like} or None}``, what the
        run's solve hooks returned; stored in the point's group under
        ``hooks/<name>/`` (read back with :meth:`hook_results`).
        """
        k, i = int(realisation), int(point)
        hooks = hooks or {}
        if fields or geometry is not None or hooks:
            g = self.group.require_group(f"{REALISATIONS_GROUP}/r{k:05d}")
            pg = g.create_group(f"p{i:04d}", overwrite=True)
            for name, arr in (fields or {}).items():
                _write_ragged(pg, name, arr)
            if geometry is not None:
                _write_geometry(pg, geometry)
            for name, out in hooks.items():
                hg = pg.require_group(HOOKS_GROUP).create_group(name, overwrite=True)
                for key, arr in (out or {}).items():
                    a = np.asarray(arr)
                    if a.dtype.kind not in "biuf":
                        raise InputError(f"hook {name!r}: {key!r} must be numeric (bool, int or float), got {a.dtype}")
                    _write_ragged(hg, key, a.reshape(-1) if a.ndim == 0 else a,
                                  [f"{key}_dim{d}" for d in range(max(a.ndim, 1))])
                    if a.ndim == 0:  # zarr has no 0-d arrays here: stored as (1,), read back as 0-d
                        hg[key].attrs["scalar"] = True
        for name, value in scalars.items():
            if value is None:
                continue
            self.array(name)[i, k] = value
        self.array("reason")[i, k] = ""
        DurableStore.sync()
        self.array("status")[i, k] = OK

    def write_failure(self, realisation: int, point: int, reason: str) -> None:
        k, i = int(realisation), int(point)
        self.array("reason")[i, k] = str(reason)[:2000] or "failed"
        DurableStore.sync()
        self.array("status")[i, k] = FAILED

    # ------------------------------------------------------ derived data
    def has_hook_result(self, name: str, realisation: int, point: int) -> bool:
        """Whether (realisation, point) holds the results of solve hook ``name``."""
        p = self.path / self.point_group_path(int(realisation), int(point)) / HOOKS_GROUP / name / "zarr.json"
        return p.is_file()

    def hook_results(self, name: str, points=None) -> dict[tuple[int, int], dict[str, np.ndarray]]:
        """{(realisation, point): {array: value}} stored by solve hook ``name`` for every finished point.

        points: restrict to these sweep points. Scalars come back as 0-d arrays.
        """
        s = self.status()
        sel = set(range(s.shape[0])) if points is None else {int(i) for i in np.atleast_1d(points)}
        out = {}
        for i, k in zip(*np.nonzero(s == OK)):
            if int(i) not in sel:
                continue
            try:
                g = self.group[f"{self.point_group_path(int(k), int(i))}/{HOOKS_GROUP}/{name}"]
            except KeyError:
                continue
            out[int(k), int(i)] = {n: np.asarray(a[...]).reshape(()) if a.attrs.get("scalar") else np.asarray(a[...])
                                   for n, a in g.arrays()}
        return dict(sorted(out.items()))

    def write_analysis(self, name: str, data: dict, attrs: dict | None = None):
        """Write study-derived arrays as the group ``analysis/<name>`` (replacing it), atomically.

        data: ``{array: (dims, values)}`` as for :class:`xarray.Dataset`;
        attrs: JSON-able attributes. The group is written to a temporary
        sibling and renamed into place, so a reader (or a killed process) sees
        the old group or the new one, never a half-written one (stray
        temporaries are removed when a run reopens the store). Its attributes
        record ``status_digest``, ``n_runs``, ``n_ok`` and ``written``, so
        :meth:`analysis_current` tells whether points were finished since
        (a resumed run that adds work makes earlier analyses stale; an
        overwrite removes them with the rest of the store). Returns the
        :class:`xarray.Dataset` written.
        """
        import xarray as xr

        if not name or any(c in name for c in "/\\") or name.startswith((".", _TMP_PREFIX)):
            raise InputError(f"analysis name {name!r}: must be a plain name (no '/', not starting with '.' or {_TMP_PREFIX!r})")
        ds = xr.Dataset({k: (dims, np.asarray(arr)) for k, (dims, arr) in data.items()})
        st = self.status()
        ds.attrs.update(_jsonable(attrs or {}))
        ds.attrs.update({"status_digest": self.status_digest(), "n_runs": len(self.attrs.get("runs", [])),
                         "n_ok": int((st == OK).sum()),
                         "n_failed": int((st == FAILED).sum()), "written": _now()})
        self.group.require_group(ANALYSIS_GROUP)
        parent = self.path / ANALYSIS_GROUP
        tmp_name = f"{_TMP_PREFIX}{name}_{uuid.uuid4().hex[:8]}"
        ds.to_zarr(self.path, group=f"{ANALYSIS_GROUP}/{tmp_name}", mode="w", consolidated=False, zarr_format=3)
        DurableStore.sync()
        target, old = parent / name, None
        if target.exists():
            old = parent / f"{_TMP_PREFIX}old_{name}_{uuid.uuid4().hex[:8]}"
            os.replace(target, old)
        os.replace(parent / tmp_name, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        self.consolidate()
        return ds

    def analyses(self) -> dict[str, bool]:
        """{name: current} of the ``analysis/<name>`` groups.

        current: no point was finished (or re-solved by a recorded run) since the group was written.
        """
        parent = self.path / ANALYSIS_GROUP
        if not parent.is_dir():
            return {}
        digest = self.status_digest()
        runs = self.attrs.get("runs", [])
        out = {}
        for d in sorted(parent.iterdir()):
            if d.is_dir() and not d.name.startswith(_TMP_PREFIX) and (d / "zarr.json").is_file():
                meta = json.loads((d / "zarr.json").read_text()).get("attributes", {})
                later = runs[int(meta.get("n_runs", 0)):]
                worked = any((r.get("ok") or 0) + (r.get("failed") or 0) for r in later)
                out[d.name] = meta.get("status_digest") == digest and not worked
        return out

    def analysis_current(self, name: str) -> bool:
        return bool(self.analyses().get(name, False))

    def analysis(self, name: str):
        """The group ``analysis/<name>`` as an :class:`xarray.Dataset` (KeyError if absent)."""
        import xarray as xr

        if name not in self.analyses():
            raise KeyError(f"{self.path}: no analysis group {name!r} (have: {', '.join(self.analyses()) or 'none'})")
        return xr.open_zarr(self.path, group=f"{ANALYSIS_GROUP}/{name}", consolidated=False)

    def record_run(self, entry: dict) -> None:
        """Append a run record to the root attributes (main process only)."""
        runs = list(self.group.attrs.get("runs", []))
        runs.append(_jsonable(entry))
        self.group.attrs.update({"runs": runs, "updated": _now(), "device": entry.get("device")})

    # ------------------------------------------------------------ reading
    @property
    def scene(self):
        """The :class:`~warpfibre.scene.Scene` that wrote this store."""
        from ..scene.scene import load_scene

        a = self.attrs
        base = Path(a["scene_dir"]) if a.get("scene_dir") else None
        return load_scene(a["scene"], source=a.get("scene_source"), base_dir=base)

    def point_fields(self, realisation: int, point: int) -> dict[str, np.ndarray]:
        """The ragged arrays stored for one (realisation, point): {} if none."""
        try:
            g = self.group[self.point_group_path(realisation, point)]
        except KeyError:
            return {}
        return {name: np.asarray(a[...]) for name, a in g.arrays()}

    def network(self, realisation: int, point: int):
        """The solved network of (realisation, point) from stored geometry, or None if not stored."""
        try:
            g = self.group[self.point_group_path(realisation, point)]
        except KeyError:
            return None
        if "nodes" not in g:
            return None
        from ..geometry.network import Network

        a = dict(g.attrs)
        get = lambda n: np.asarray(g[n][...])  # noqa: E731
        mu = get("mu") if "mu" in g else None
        kappa = get("kappa") if "kappa" in g else None
        return Network(
            nodes=get("nodes"), segments=get("segments"), image=get("image"), family=get("family"),
            fibre=get("fibre"), wall=get("wall"), width=float(a["width"]), height=float(a["height"]),
            periodic=tuple(a["periodic"]), mu=mu, kappa=kappa, kind=a.get("kind", "user"),
        )

    def dataset(self):
        """The root arrays as an :class:`xarray.Dataset` (``xr.open_zarr(path)``)."""
        import xarray as xr

        return xr.open_zarr(self.path)


def _write_ragged(group, name: str, arr: np.ndarray, dims: list[str] | None = None) -> None:
    arr = np.ascontiguousarray(arr)
    dims = dims or _RAGGED_DIMS.get(name, [f"{name}_dim{d}" for d in range(arr.ndim)])
    a = group.create_array(name, shape=arr.shape, chunks=arr.shape if arr.size else None, dtype=arr.dtype,
                           dimension_names=dims[: arr.ndim], overwrite=True)
    if arr.size:
        a[...] = arr


_RAGGED_DIMS = {
    "segment_energy": ["segment", "energy_mode"],
    "displacement": ["node", "dof"],
    "nonaffine": ["node"],
    "nodes": ["node", "xy"],
    "segments": ["segment", "end"],
    "image": ["segment", "xy"],
    "family": ["segment"],
    "fibre": ["segment"],
    "wall": ["node"],
    "mu": ["segment"],
    "kappa": ["segment"],
}


def _write_geometry(group, net) -> None:
    for name in ("nodes", "segments", "image", "family", "fibre", "wall"):
        _write_ragged(group, name, getattr(net, name))
    for name in ("mu", "kappa"):
        if getattr(net, name) is not None:
            _write_ragged(group, name, getattr(net, name))
    group.attrs.update({"width": float(net.width), "height": float(net.height),
                        "periodic": [bool(p) for p in net.periodic], "kind": str(net.kind)})


def _remove_tmp_analyses(path: Path) -> None:
    parent = Path(path) / ANALYSIS_GROUP
    if parent.is_dir():
        for d in parent.iterdir():
            if d.name.startswith(_TMP_PREFIX):
                shutil.rmtree(d, ignore_errors=True)


def _read_fingerprint(path: Path) -> tuple[str | None, str | None]:
    meta = path / "zarr.json"
    if not meta.is_file():
        return None, None
    try:
        attrs = json.loads(meta.read_text()).get("attributes", {})
    except (OSError, ValueError):
        return None, None
    return attrs.get("scene_fingerprint"), attrs.get("scene_name")


def open_store(path, mode: str = "r") -> ResultStore:
    """Open an existing results store for reading (``mode='r'``) or writing (``'r+'``)."""
    path = Path(path)
    fp, _ = _read_fingerprint(path)
    if fp is None:
        raise InputError(f"store {str(path)!r}: not a warpfibre results store (no scene fingerprint in zarr.json)")
    return ResultStore(path, mode=mode)
