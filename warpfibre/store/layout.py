"""The results store: one zarr v3 group per study (layout in docs/store.md).

Root arrays are preallocated when the store is created, so concurrent workers
only ever write disjoint chunks (chunk = one sweep point x one realisation):

* coordinates: ``point``, ``realisation``, ``seed`` (per realisation), one
  array per swept parameter over ``point``, named plainly (``angle_deg`` for
  the scene key ``inclusion.angle_deg``, :mod:`warpfibre.store.names`; the
  key is its ``scene_key`` attribute), ``family`` / ``mode`` labels,
  ``r_over_lc`` (delta_theta bins), ``strain`` (the stored strains of a
  large-strain path, :func:`strain_variables`);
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
from .durable import PARTIAL_SUFFIX, DurableStore, remove_partial_files
from .lock import LOCK_NAME, StoreLock, check_lock
from .names import coordinate_names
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
    "Damage",
    "check_target",
    "check_writable",
    "variables",
    "strain_variables",
    "STRAIN_DIM",
    "open_store",
    "provenance",
]

PENDING, OK, FAILED = 0, 1, 2
FAMILIES = ("all", "base", "inclusion")
MODES = ("total", "stretch", "bend", "shear")
# 2: an ok point has a chunk in every result array (fill values written too);
# 3: sweep coordinates named plainly (root attribute sweep_names; format <= 2: named by the dotted scene key)
STORE_FORMAT = 3
REALISATIONS_GROUP = "realisations"
ANALYSIS_GROUP = "analysis"
HOOKS_GROUP = "hooks"
REVISION_ARRAY = "revision"  # (point, realisation) int16: which entry of attrs["revisions"] computed it
GROWING = "growing"  # root attribute of an unfinished growth: its plan and the root attributes it ends with
_STAGED = ".grow-"  # prefix of a point's folders while a growth renumbers the store's points
_TMP_PREFIX = "_tmp_"


class StoreMismatch(InputError):
    """The store exists and was written by a different scene (or is not a warpfibre store)."""


@dataclass(frozen=True, order=True)
class Damage:
    """A chunk a finished point should have that is missing or cannot be decoded."""

    array: str
    point: int
    realisation: int
    problem: str  # "missing", "unreadable", ...

    def __str__(self) -> str:
        return f"{self.array}: point {self.point}, realisation {self.realisation}: chunk {self.problem}"


# root arrays every ok point of a format-1 store wrote (it skipped chunks equal to the fill value)
_ALWAYS_WRITTEN_V1 = ("H", "G", "G_affine", "G_over_affine", "l_c", "kappa", "l_b", "n_nodes", "n_segments")


@dataclass(frozen=True)
class Var:
    """One root array over (point, realisation, *extra)."""

    name: str
    dtype: str = "float64"
    extra: tuple[tuple[str, int], ...] = ()
    fill: Any = float("nan")
    long_name: str = ""
    units: str = ""
    comment: str = ""  # stored as the array's ``comment`` attribute (e.g. a sign convention)


def _point_status() -> list[Var]:
    """Whether a (point, realisation) is done, and why not."""
    return [
        Var("status", "int8", fill=PENDING, long_name="0 pending, 1 ok, 2 failed"),
        Var("reason", "str", fill="", long_name="failure reason (empty if ok)"),
    ]


def _network_variables() -> list[Var]:
    """The solved network's scale, bending stiffness and size (linear and strain-path scenes alike)."""
    return [
        Var("l_c", long_name="measured mean base segment length l_c", units="length"),
        Var("kappa", long_name="base bending stiffness used", units="force x length^2"),
        Var("l_b", long_name="base bending length sqrt(kappa/mu)", units="length"),
        Var("n_nodes", "int64", fill=-1, long_name="nodes of the solved network"),
        Var("n_segments", "int64", fill=-1, long_name="segments of the solved network"),
        Var("n_dof", "int64", fill=-1, long_name="free degrees of freedom"),
    ]


def _inclusion_variables() -> list[Var]:
    """The inclusion of a composite point: its size, orientation, stiffnesses and segment count."""
    return [
        Var("L_i", long_name="inclusion length", units="length"),
        Var("angle_i", long_name="inclusion angle theta_i", units="rad"),
        Var("mu_i", long_name="inclusion stretching stiffness", units="force"),
        Var("kappa_i", long_name="inclusion bending stiffness", units="force x length^2"),
        Var("n_inclusion_segments", "int64", fill=-1, long_name="segments of the inclusion"),
    ]


def variables(scene) -> list[Var]:
    """The root result arrays a scene stores (only what it asks for)."""
    strains = scene.strains
    if strains is not None:
        return strain_variables(scene, len(strains))
    inc = scene.has_inclusion
    outs = scene.outputs
    walls = any(scene.point_config(i)["loading"]["boundary"] == "walls" for i in range(scene.n_points))
    v = [
        *_point_status(),
        Var("result_status", "str", fill="", long_name="post-solve checks: ok, or the failed causes joined by +"),
        Var("H", long_name="total energy H (with inclusion if any)", units="force x length"),
        Var("G", long_name="shear modulus 2H/(gamma^2 A)", units="force / length"),
        Var("G_affine", long_name="affine modulus of the solved network", units="force / length"),
        Var("G_over_affine", long_name="G / G_affine"),
        Var("G_stress", long_name="G from the virial stress", units="force / length"),
        *_network_variables(),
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
            *_inclusion_variables(),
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


STRAIN_DIM = "strain"
SIGMA_YY_SIGN = ("tension positive: sigma_yy > 0 when the network pulls the walls towards each other "
                 "(a negative normal force in rheometry's convention)")


def strain_variables(scene, n_strains: int) -> list[Var]:
    """The root arrays of a scene with a large-strain path: per (point, realisation[, strain, ...]).

    Every per-strain array has the extra dimension ``strain`` (n_strains, the path's stored strains,
    coordinate ``strain``) and is chunked whole along it, so one chunk still holds one point x one
    realisation. The linear arrays (H, G, ...) are not stored: K_prime at the first strain is the
    small-strain modulus.
    """
    inc = scene.has_inclusion
    walls = any(scene.point_config(i)["loading"]["boundary"] == "walls" for i in range(scene.n_points))
    S = ((STRAIN_DIM, n_strains),)
    stress = "force / length"
    v = [
        *_point_status(),
        Var("sigma_xy", extra=S, long_name="shear stress (1/A) dW/dgamma", units=stress),
        Var("K_prime", extra=S, long_name="differential modulus K' = dsigma_xy/dgamma", units=stress),
        Var("sigma_yy", extra=S, long_name="normal stress sigma_yy from the energy", units=stress,
            comment=SIGMA_YY_SIGN),
    ]
    if walls:
        v += [
            Var("sigma_xy_wall", extra=S, long_name="F_x / W from the top-wall reaction", units=stress),
            Var("sigma_yy_wall", extra=S, long_name="F_y / W from the top-wall reaction", units=stress,
                comment=SIGMA_YY_SIGN),
        ]
    v += [
        Var("local_rotation", extra=S, units="rad",
            long_name="largest end rotation of a segment relative to its chord (co-rotational validity)"),
        *_network_variables(),
        Var("newton_iterations", "int64", extra=S, fill=-1, long_name="Newton iterations to reach this strain"),
        Var("cg_iterations", "int64", extra=S, fill=-1, long_name="PCG iterations to reach this strain"),
        Var("factorisations", "int64", extra=S, fill=-1, long_name="factorisations of K_T to reach this strain"),
        Var("substeps", "int64", extra=S, fill=-1, long_name="accepted load steps from the previous strain"),
        Var("step_cuts", "int64", extra=S, fill=-1, long_name="load steps halved on the way to this strain"),
        Var("jumps", "int64", extra=S, fill=-1, long_name="snap-throughs gone through (solver.options.allow_jumps)"),
        Var("solver_seconds", long_name="time of the strain path", units="s"),
        Var("seconds", long_name="wall time of this point (model + path + outputs)", units="s"),
    ]
    if inc:
        v += [
            Var("sigma_xy0", extra=S, long_name="shear stress of the base network without inclusion", units=stress),
            Var("K_prime0", extra=S, long_name="differential modulus of the base network", units=stress),
            Var("sigma_yy0", extra=S, long_name="normal stress of the base network", units=stress,
                comment=SIGMA_YY_SIGN),
            Var("dsigma_over_sigma0", extra=S, long_name="the inclusion's effect on the stress sigma_xy/sigma_xy0 - 1"),
            *_inclusion_variables(),
            Var("base_seconds", long_name="wall time of the shared base path", units="s"),
        ]
    if "energies" in scene.outputs:
        v.append(Var("strain_energy", extra=(*S, ("family", 3), ("mode", 4)),
                     long_name="elastic energy W(gamma) by family and mode", units="force x length"))
        if inc:
            v.append(Var("strain_energy0", extra=(*S, ("mode", 4)),
                         long_name="elastic energy of the base network by mode", units="force x length"))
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
    lock_token: str | None = None
    _group: Any = field(default=None, repr=False)
    _arrays: dict = field(default_factory=dict, repr=False)
    _revision: int | None = field(default=None, repr=False)  # index into attrs["revisions"] of this run's scene
    repaired: list = field(default_factory=list)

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
            with _all_chunks():
                a = self._arrays[name] = self.group[name]
        return a

    @classmethod
    def prepare(cls, path, scene, *, overwrite: bool = False, lock: StoreLock | None = None) -> "ResultStore":
        """Open ``path`` for running ``scene``: create it, or reopen it if the same scene wrote it.

        A store written by a different scene (other fingerprint) raises
        :class:`StoreMismatch` unless ``overwrite``. Anything that is not a
        warpfibre results store (a file, a non-empty folder without the scene
        fingerprint) is refused even with ``overwrite`` (:func:`check_target`).
        lock: the :class:`StoreLock` the caller holds on ``path`` for the
        whole run (its writes check it); without one, the lock is taken for
        the duration of this call only. A reopened store is verified
        (:meth:`verify`): ok points with missing or unreadable chunks are
        reset to pending (listed in :attr:`repaired`) so they are recomputed.
        """
        path = Path(path)
        check_target(path, scene, overwrite=overwrite)
        created = not path.exists()
        path.mkdir(parents=True, exist_ok=True)
        own = lock is None
        try:
            lk = StoreLock.acquire(path) if own else lock
        except BaseException:
            if created:
                _rmdir_if_empty(path)
            raise
        ok = False
        try:
            lk.check()
            check_target(path, scene, overwrite=overwrite)  # again, under the lock
            fp, _ = _read_fingerprint(path)
            st = None
            if (fp in (scene.fingerprint, scene.fingerprint_of_earlier_stores) or _growable(path, scene)) \
                    and not overwrite:
                st = cls(path, mode="r+", lock_token=None if own else lk.token)
                if st.attrs.get("layout_complete"):
                    remove_partial_files(path)
                    _remove_tmp_analyses(path)
                    st._finish_growth()  # one an earlier run was killed in
                    if st.attrs.get("scene_fingerprint") == scene.fingerprint_of_earlier_stores:
                        st._adopt_fingerprint(scene)
                    if st.attrs.get("scene_fingerprint") != scene.fingerprint:
                        st._grow(scene)
                    st.repaired = st.reset_damaged()
                else:
                    st = None
            if st is None:
                if fp is not None:  # ours: remove the store's own entries only (check_target vetted them)
                    _remove_store_entries(path)
                st = cls._create(path, scene)
                st.lock_token = None if own else lk.token
            ok = True
        finally:
            if own:
                lk.release()
            if created and not ok:
                _rmdir_if_empty(path)
        return st

    @classmethod
    def _create(cls, path: Path, scene) -> "ResultStore":
        store = DurableStore(path)
        # mode "a" (any root zarr.json was removed): zarr's mode "w" would delete everything in the
        # folder, the lock and foreign files included. The fingerprint goes in first, so even an
        # interrupted creation is provably ours.
        root = zarr.open_group(store=store, mode="a", attributes={
            "store_format": STORE_FORMAT, "scene_name": scene.name, "scene_fingerprint": scene.fingerprint,
            "ensemble_fingerprint": scene.ensemble_fingerprint,
            "result_arrays": [v.name for v in variables(scene)], "sweep_paths": scene.sweep_paths,
            "sweep_names": coordinate_names(scene.sweep_paths), "layout_complete": False})
        P, R = scene.n_points, scene.n_realisations
        paths = scene.sweep_paths
        names = coordinate_names(paths)
        coords = " ".join(["seed", *names])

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
        from ..scene.schema import scalar_paths

        docs = {k: v.doc for k, v in scalar_paths(sweepable_only=True).items()}
        for p, name in zip(paths, names):
            vals = [pt[p] for pt in scene.points]
            arr = np.array(vals)
            if arr.dtype.kind == "b":
                arr = arr.astype(np.int8)
            coord(name, arr, "point", {"long_name": docs.get(p) or f"swept parameter {p}", "scene_key": p})
        coord("family", np.array(FAMILIES), "family")
        coord("mode", np.array(MODES), "mode")
        if "delta_theta" in scene.outputs:
            from ..scene.scene import delta_theta_edges

            e = delta_theta_edges(scene.data["outputs"])
            coord("r_over_lc", 0.5 * (e[1:] + e[:-1]), "r_bin", {"long_name": "bin centre r / l_c"})
            coord("r_edges_over_lc", e, "r_edge", {"long_name": "bin edges r / l_c"})
        if scene.strains is not None:
            coord(STRAIN_DIM, scene.strains, STRAIN_DIM, {"long_name": "shear strain gamma of the stored states "
                                                                       "(the large-strain path, from gamma = 0)"})
        for v in variables(scene):
            shape = (P, R) + tuple(n for _, n in v.extra)
            chunks = (1, 1) + tuple(n for _, n in v.extra)
            attrs = {"long_name": v.long_name, "coordinates": coords}
            if v.units:
                attrs["units"] = v.units
            if v.comment:
                attrs["comment"] = v.comment
            if v.name == "status":
                attrs["flag_values"] = [PENDING, OK, FAILED]
                attrs["flag_meanings"] = "pending ok failed"
            root.create_array(
                v.name, shape=shape, chunks=chunks, dtype=str if v.dtype == "str" else v.dtype,
                fill_value=v.fill, dimension_names=["point", "realisation", *(d for d, _ in v.extra)], attributes=attrs,
            )
        root.create_array(REVISION_ARRAY, shape=(P, R), chunks=(1, 1), dtype="int16", fill_value=-1,
                          dimension_names=["point", "realisation"],
                          attributes={"long_name": "scene revision that computed the point (index into the "
                                                   "store's 'revisions' attribute; -1: not computed)",
                                      "coordinates": coords})
        root.create_group(REALISATIONS_GROUP, attributes={"layout": "r{k:05d}/p{i:04d}: ragged per-point data"})
        now = _now()
        root.attrs.update(_jsonable({
            "store_format": STORE_FORMAT,
            "scene_name": scene.name,
            "scene_fingerprint": scene.fingerprint,
            "ensemble_fingerprint": scene.ensemble_fingerprint,
            "scene": scene.as_dict(),
            "scene_toml": scene.text,
            "scene_source": scene.source,
            "scene_dir": str(scene.base_dir) if scene.base_dir else None,
            "scene_overrides": dict(getattr(scene, "overrides", {}) or {}),
            "point_labels": [scene.point_label(i) for i in range(P)],
            "sweep_paths": paths,
            "sweep_names": names,
            "outputs": list(scene.outputs),
            "result_arrays": [v.name for v in variables(scene)],
            "n_points": P,
            "n_realisations": R,
            "created": now,
            "updated": now,
            "revisions": [_revision(scene, now)],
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
    def sweep_coordinates(self) -> list[tuple[str, str]]:
        """``[(scene key, coordinate array name)]`` of the swept parameters, in sweep order.

        Stores of format 3 name them plainly (``("inclusion.angle_deg", "angle_deg")``); stores written
        before (format <= 2) by the dotted key itself, which is returned as the name.
        """
        a = self.attrs
        paths = list(a.get("sweep_paths", []))
        names = a.get("sweep_names")
        if names is None or len(names) != len(paths):
            names = paths
        return list(zip(paths, names))

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.array("status").shape)

    def status(self) -> np.ndarray:
        """(point, realisation) int8: 0 pending, 1 ok, 2 failed (an unreadable chunk reads as pending)."""
        return self.values("status")

    def reasons(self) -> np.ndarray:
        r = self.values("reason")
        return np.array(np.asarray(r).tolist(), dtype=object).reshape(self.shape)

    def pending(self, hooks=(), realisations: int | None = None, failed: bool = False) -> dict[int, list[int]]:
        """{realisation: [pending points]} for every realisation with work left.

        hooks: names of solve hooks the run uses (:func:`warpfibre.run.run_scene`);
        a finished (ok) point that lacks the results of one of them is pending too.
        realisations: only the first ``realisations`` realisations are considered
        (a store grown earlier may hold more than the scene now asks for).
        failed: count failed points as pending (a run that retries them).
        """
        s = self.status()
        if realisations is not None:
            s = s[:, :realisations]
        todo = (s == PENDING) | ((s == FAILED) if failed else False)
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
        self._check_lock()
        with _all_chunks():
            self._write_point(int(realisation), int(point), scalars, fields, geometry, hooks or {})

    def _write_point(self, k: int, i: int, scalars: dict, fields, geometry, hooks: dict) -> None:
        if fields or geometry is not None or hooks:
            g = self.group.require_group(f"{REALISATIONS_GROUP}/r{k:05d}")
            pg = g.create_group(f"p{i:04d}", overwrite=True)
            for name, arr in (fields or {}).items():
                dims = None
                if isinstance(arr, tuple):  # (dims, values): e.g. per-strain fields of a strain path
                    dims, arr = arr
                _write_ragged(pg, name, arr, dims)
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
        # every result array gets this point's chunk (fill value where there is no value), so that
        # verify() can tell a missing chunk (damage) from a value equal to the fill value
        for name in self.result_arrays():
            if name in ("status", "reason"):
                continue
            value = scalars.get(name)
            if value is None:
                a = self.array(name)
                value = np.full(a.shape[2:], a.fill_value, dtype=a.dtype) if a.ndim > 2 else a.fill_value
            self.array(name)[i, k] = value
        self.array("reason")[i, k] = ""
        self._write_revision(i, k)
        DurableStore.sync()
        self.array("status")[i, k] = OK

    def write_failure(self, realisation: int, point: int, reason: str) -> None:
        """Mark (realisation, point) failed with ``reason`` (written before the status chunk)."""
        self._check_lock()
        k, i = int(realisation), int(point)
        with _all_chunks():
            self.array("reason")[i, k] = str(reason)[:2000] or "failed"
            self._write_revision(i, k)
            DurableStore.sync()
            self.array("status")[i, k] = FAILED

    def _write_revision(self, i: int, k: int) -> None:
        if self._revision is None:  # looked up once per store object, not per point
            # stores laid out before revisions were recorded have no revision array (-1: none)
            self._revision = len(self.attrs.get("revisions", [None])) - 1 if REVISION_ARRAY in self.group else -1
        if self._revision >= 0:
            self.array(REVISION_ARRAY)[i, k] = self._revision

    def _adopt_fingerprint(self, scene) -> None:
        """Write ``scene``'s fingerprints over the store's: it holds one of
        :attr:`~warpfibre.scene.Scene.fingerprint_of_earlier_stores` (the same scene, fingerprinted before
        the device left the fingerprint), so nothing else changes and no revision is added."""
        self._check_lock()
        a = self.group.attrs
        if a.get("ensemble_fingerprint") == scene.ensemble_fingerprint_of_earlier_stores:
            a.update({"ensemble_fingerprint": scene.ensemble_fingerprint})
        a.update({"scene_fingerprint": scene.fingerprint})

    def _grow(self, scene) -> None:
        """Take in ``scene``, whose sweep points include all of the store's and which may have more realisations.

        Otherwise the scenes must be equal (:func:`_growth_plan`). Points and
        realisations the store lacks are added, pending; realisations beyond
        the scene's count are kept, not deleted. Old point ``i`` becomes the
        scene's point with the same swept values: where that renumbers it
        (values inserted before it, or on an outer sweep axis), its chunk
        folders and ragged groups are renamed, never rewritten, so every chunk
        already written keeps its bytes. The store's scene becomes ``scene``,
        recorded as a new entry of the ``revisions`` attribute;
        :data:`REVISION_ARRAY` says which revision computed each point. The
        whole plan, with the root attributes it ends with, is written first
        (attribute :data:`GROWING`), so a growth killed at any step is finished
        by the next run that opens the store (:meth:`_finish_growth`).
        """
        self._check_lock()
        g = self.group
        a = dict(g.attrs)
        plan, lost = _growth_plan(a, scene)
        if plan is None:
            raise StoreMismatch(f"store {str(self.path)!r}: " + (lost or "written by a different scene; cannot grow it"))
        P_old, R_old = self.shape
        if len(plan.point_map) != P_old:
            raise StoreMismatch(f"store {str(self.path)!r}: holds {P_old} sweep points but its scene has "
                                f"{len(plan.point_map)}; cannot grow it (use another --out)")
        R = max(R_old, scene.n_realisations, int(a.get("growing_to") or 0))  # growing_to: an older, killed growth
        seeds = np.array([scene.seed(k) for k in range(R)], dtype=np.int64)
        for name, values in (("realisation", np.arange(R)), ("seed", seeds)):
            old = np.asarray(g[name][...])
            if not np.array_equal(old, values[:len(old)]):
                raise StoreMismatch(f"store {str(self.path)!r}: coordinate {name!r} of the store does not match "
                                    "the scene's; cannot grow it (use another --out)")
        names = dict(self.sweep_coordinates())  # scene key -> this store's coordinate name
        coords = {"point": list(range(plan.n_points)), "realisation": list(range(R)), "seed": seeds.tolist()}
        for p in scene.sweep_paths:
            coords[names[p]] = [int(pt[p]) if isinstance(pt[p], bool) else pt[p] for pt in scene.points]
        now = _now()
        revisions = list(a.get("revisions") or [{"fingerprint": a.get("scene_fingerprint"),
                                                 "n_realisations": R_old, "created": a.get("created")}])
        revisions.append(_revision(scene, now))
        final = {k: v for k, v in a.items() if k not in ("growing_to", GROWING)}
        final.update(_jsonable({
            "scene_name": scene.name, "scene_fingerprint": scene.fingerprint,
            "ensemble_fingerprint": scene.ensemble_fingerprint, "scene": scene.as_dict(), "scene_toml": scene.text,
            "scene_source": scene.source, "scene_dir": str(scene.base_dir) if scene.base_dir else None,
            "scene_overrides": dict(getattr(scene, "overrides", {}) or {}),
            "point_labels": [scene.point_label(i) for i in range(scene.n_points)],
            "sweep_paths": scene.sweep_paths, "n_points": plan.n_points, "n_realisations": R,
            "revisions": revisions, "updated": now}))
        if "sweep_names" in a:
            final["sweep_names"] = [names[p] for p in scene.sweep_paths]
        g.attrs.update(_jsonable({GROWING: {"point_map": list(plan.point_map), "n_points": plan.n_points,
                                            "n_realisations": R, "phase": "stage", "coords": coords,
                                            "attrs": final}}))
        self._finish_growth()

    def _finish_growth(self) -> None:
        """Carry out the growth recorded in the root attribute :data:`GROWING` (none: nothing to do).

        Every step can be repeated, so a growth killed at any point is finished
        by the next call: arrays are resized to the recorded shape (metadata
        only); points that move are renumbered in two phases, each recorded
        in the plan before the next starts: every moving point's folders
        (``<array>/c/<i>`` of every (point, realisation) array and
        ``realisations/r*/p<i>``) are renamed aside to ``.grow-<i>`` names,
        then to their new numbers (no rename ever replaces a folder). Then
        the coordinates are rewritten whole and the plan's root attributes
        written in one metadata write, which drops the plan.
        """
        g = self.group
        plan = g.attrs.get(GROWING)
        if not plan:
            return
        self._check_lock()
        P, R = int(plan["n_points"]), int(plan["n_realisations"])
        moves = {i: int(j) for i, j in enumerate(plan["point_map"]) if int(j) != i}
        with _all_chunks():
            names = [n for n in [*self.result_arrays(), REVISION_ARRAY] if n in g]
            for name in names:
                a = g[name]
                if tuple(a.shape[:2]) != (P, R):
                    a.resize((P, R, *a.shape[2:]))
            if moves:
                folders = []  # (folder of old point i, its staged name, folder of its new number)
                for name in names:
                    c = _point_chunk_folder(self.path / name, g[name])
                    folders += [(c / str(i), c / f"{_STAGED}{i}", c / str(j)) for i, j in moves.items()]
                ragged = self.path / REALISATIONS_GROUP
                for r in sorted(ragged.iterdir()) if ragged.is_dir() else ():
                    if r.is_dir():
                        folders += [(r / f"p{i:04d}", r / f"{_STAGED}p{i:04d}", r / f"p{j:04d}")
                                    for i, j in moves.items()]
                if plan["phase"] == "stage":
                    for src, staged, _ in folders:
                        _move_folder(src, staged)
                    DurableStore.sync()
                    plan = dict(plan, phase="place")
                    g.attrs.update({GROWING: plan})
                for _, staged, dst in folders:
                    _move_folder(staged, dst)
            for name, values in plan["coords"].items():
                a = g[name]
                v = np.asarray(values, dtype=object if a.dtype.kind in "OTU" else a.dtype)
                if a.shape != v.shape:
                    a.resize(v.shape)
                a[...] = v
        DurableStore.sync()
        g.attrs.put(plan["attrs"])  # one metadata write: the new scene, and the plan is gone
        self._group = None
        self._arrays = {}
        self._revision = None
        self.consolidate()

    def _check_lock(self) -> None:
        if self.lock_token is not None:
            check_lock(self.path, self.lock_token)

    def result_arrays(self) -> list[str]:
        """Names of the root (point, realisation, ...) arrays of this store (status and reason included)."""
        names = self.attrs.get("result_arrays")
        if names is None:  # stores of format 1
            names = [n for n, a in self.group.arrays()
                     if len(a.metadata.dimension_names or ()) >= 2
                     and tuple(a.metadata.dimension_names[:2]) == ("point", "realisation")]
        return list(names)

    # ------------------------------------------------------ verification
    def values(self, name: str) -> np.ndarray:
        """All of root array ``name``; chunks that cannot be decoded read as the fill value.

        (:meth:`verify` reports them; this only keeps readers from failing on one bad chunk.)
        """
        try:
            a = self.array(name)
        except Exception as e:  # noqa: BLE001 - unreadable array metadata
            raise InputError(f"store {str(self.path)!r}: array {name!r} cannot be opened "
                             f"({type(e).__name__}: {e})") from None
        try:
            return np.asarray(a[...])
        except Exception as e:  # noqa: BLE001 - a corrupt chunk: read chunk by chunk, skipping bad ones
            if a.ndim < 2:
                raise InputError(f"store {str(self.path)!r}: array {name!r} cannot be read "
                                 f"({type(e).__name__}: {e})") from None
            out = np.full(a.shape, a.fill_value, dtype=a.dtype) if a.dtype.kind != "T" else \
                np.full(a.shape, "", dtype=object)
            for i in range(a.shape[0]):
                for k in range(a.shape[1]):
                    try:
                        out[i, k] = np.asarray(a[i, k])
                    except Exception:  # noqa: BLE001
                        pass
            return out

    def verify(self, ragged: bool | str = True) -> list[Damage]:
        """Every chunk a finished point should have: present and decodable.

        An ok point must have its chunk in every root result array (and, with
        ``ragged``, the per-point arrays its scene's outputs store, which
        ``ragged="decode"`` also reads back); a failed point its ``reason``
        chunk. Presence is checked on disk (a missing
        chunk would silently read as the fill value); decoding reads each
        array once and only goes chunk by chunk where that fails. Returns the
        problems found, each naming the array and (point, realisation);
        ``[]`` if the store is intact. Stores of format 1 (which skipped
        chunks equal to the fill value) are checked for decodability and
        for the arrays every ok point wrote.
        """
        damage: list[Damage] = []
        status, bad = self._checked("status")
        for i, k in bad:
            damage.append(Damage("status", i, k, "unreadable"))
        fmt = int(self.attrs.get("store_format", 1))
        done = status == OK
        for name in self.result_arrays():
            if name == "status":
                continue
            if fmt < 2 and name not in _ALWAYS_WRITTEN_V1:
                need = status == FAILED if name == "reason" else np.zeros_like(done)
            else:
                need = (status == OK) | (status == FAILED) if name == "reason" else done
            try:
                a = self.array(name)
            except Exception as e:  # noqa: BLE001 - unreadable array metadata
                damage += [Damage(name, int(i), int(k), f"array metadata unreadable ({type(e).__name__})")
                           for i, k in np.argwhere(need)]
                continue
            for i, k in np.argwhere(need):
                if not _chunk_file(self.path / name, a, int(i), int(k)).is_file():
                    damage.append(Damage(name, int(i), int(k), "missing"))
            _, bad = self._checked(name)
            damage += [Damage(name, i, k, "unreadable") for i, k in bad if need[i, k]]
        if ragged:
            fields = [f for f in ("segment_energy", "displacement", "nonaffine") if f in self.attrs.get("outputs", [])]
            if "geometry" in self.attrs.get("outputs", []):
                fields += ["nodes", "segments", "image", "family", "fibre", "wall"]
            for i, k in np.argwhere(done):
                base = self.path / self.point_group_path(int(k), int(i))
                for f in fields:
                    problem = _ragged_problem(base / f, strict=fmt >= 2)
                    if problem is None and ragged == "decode":
                        try:
                            self.group[f"{self.point_group_path(int(k), int(i))}/{f}"][...]
                        except Exception as e:  # noqa: BLE001 - whatever zarr / numcodecs raise
                            problem = f"unreadable ({type(e).__name__})"
                    if problem:
                        damage.append(Damage(f"{self.point_group_path(int(k), int(i))}/{f}", int(i), int(k), problem))
        return sorted(set(damage))

    def _checked(self, name: str) -> tuple[np.ndarray, list[tuple[int, int]]]:
        """(values, [(point, realisation) of chunks that do not decode]) of root array ``name``."""
        a = self.array(name)
        try:
            return np.asarray(a[...]), []
        except Exception:  # noqa: BLE001
            pass
        vals, bad = self.values(name), []
        for i in range(a.shape[0]):
            for k in range(a.shape[1]):
                try:
                    a[i, k]
                except Exception:  # noqa: BLE001
                    bad.append((i, k))
        return vals, bad

    def reset_damaged(self, damage: list[Damage] | None = None) -> list[Damage]:
        """Mark every point :meth:`verify` finds damaged as pending (so a run recomputes it); returns the damage."""
        damage = self.verify(ragged="decode") if damage is None else damage
        with _all_chunks():
            st = self.array("status")
            for i, k in sorted({(d.point, d.realisation) for d in damage}):
                st[i, k] = PENDING
        return damage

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
        attrs = {"runs": runs, "updated": _now()}
        if entry.get("ok") or entry.get("failed"):  # the device of the last run that solved anything
            attrs["device"] = entry.get("device")
        self.group.attrs.update(attrs)

    # ------------------------------------------------------------ reading
    @property
    def scene(self):
        """The :class:`~warpfibre.scene.Scene` that wrote this store."""
        return _scene_from_attrs(self.attrs, self.path)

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


def _all_chunks():
    """zarr config under which arrays write every chunk, even one equal to the fill value.

    (By default zarr skips such chunks, and a missing chunk reads as the fill value: the store could
    not tell "never written" from "written as NaN / 0 / ''".)
    """
    return zarr.config.set({"array.write_empty_chunks": True})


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


def _chunk_file(array_dir: Path, a, i: int, k: int) -> Path:
    """The file holding chunk (i, k, 0, ...) of root array ``a`` (chunks of one point x one realisation)."""
    enc = a.metadata.chunk_key_encoding
    idx = [str(i), str(k)] + ["0"] * (a.ndim - 2)
    sep = getattr(enc, "separator", "/")
    if getattr(enc, "name", "default") == "v2":
        return array_dir / sep.join(idx)
    return array_dir / sep.join(["c", *idx])


def _ragged_problem(d: Path, strict: bool) -> str | None:
    """Why the ragged array folder ``d`` is incomplete (None if it is fine)."""
    meta = d / "zarr.json"
    if not meta.is_file():
        return "missing (no array)"
    if not strict:
        return None
    try:
        m = json.loads(meta.read_text())
        shape = m["shape"]
    except (OSError, ValueError, KeyError):
        return "array metadata unreadable"
    if all(shape) and shape:
        if not (d / "/".join(["c"] + ["0"] * len(shape))).is_file():
            return "missing"
    return None


def _remove_tmp_analyses(path: Path) -> None:
    parent = Path(path) / ANALYSIS_GROUP
    if parent.is_dir():
        for d in parent.iterdir():
            if d.name.startswith(_TMP_PREFIX):
                shutil.rmtree(d, ignore_errors=True)


def _revision(scene, when: str) -> dict:
    """One entry of a store's ``revisions`` attribute: the scene that computed (part of) it."""
    return {"fingerprint": scene.fingerprint, "n_points": scene.n_points, "n_realisations": scene.n_realisations,
            "created": when, "scene_toml": scene.text}


def _root_attrs(path: Path) -> dict:
    """The root attributes in ``path/zarr.json`` ({} if there is none or it is unreadable)."""
    meta = path / "zarr.json"
    if not meta.is_file():
        return {}
    try:
        return json.loads(meta.read_text()).get("attributes", {})
    except (OSError, ValueError):
        return {}


def _effective_attrs(path: Path) -> dict:
    """The root attributes of the store at ``path`` as they are once an unfinished growth is finished."""
    attrs = _root_attrs(path)
    growing = attrs.get(GROWING)
    if isinstance(growing, dict) and isinstance(growing.get("attrs"), dict):
        return growing["attrs"]
    return attrs


def _scene_from_attrs(a: dict, path: Path):
    """The :class:`~warpfibre.scene.Scene` recorded in root attributes ``a`` (of the store at ``path``)."""
    from ..scene.scene import load_scene

    base = Path(a["scene_dir"]) if a.get("scene_dir") else None
    # as_dict() keeps absent optional tables as null (e.g. "inclusion": null), which a scene
    # document cannot spell: leave them out, as the scene file did
    doc = {k: v for k, v in a["scene"].items() if v is not None}
    scene = load_scene(doc, source=a.get("scene_source"), base_dir=base)
    if a.get("scene_fingerprint") and a["scene_fingerprint"] not in (scene.fingerprint,
                                                                     scene.fingerprint_of_earlier_stores):
        raise InputError(
            f"store {str(path)!r}: the stored scene does not reproduce the store's fingerprint "
            f"({scene.fingerprint[:12]} != {a['scene_fingerprint'][:12]}); cannot recompute its networks")
    return scene


@dataclass(frozen=True)
class _Growth:
    """How a store grows to a scene: its point ``i`` becomes the scene's point ``point_map[i]`` (of ``n_points``)."""

    point_map: tuple[int, ...]
    n_points: int


def _growth_plan(attrs: dict, scene) -> tuple[_Growth | None, str | None]:
    """How the store with root attributes ``attrs`` grows to ``scene``: ``(plan, None)``.

    It grows if ``scene`` differs from the store's scene only in the number
    of realisations and in sweep points added (values appended to or
    inserted in a sweep axis, or reordered): same unswept fingerprint
    (:attr:`Scene.unswept_fingerprint`), the same swept parameters and
    result arrays, and every point of the store among the scene's (matched
    by :meth:`Scene.point_key`, i.e. equal swept values). ``(None, why)``
    when it would only if the store's points the scene lacks were put back
    (a store never drops points); ``(None, None)`` for another scene.
    """
    if not attrs.get("scene_fingerprint") or not hasattr(scene, "ensemble_fingerprint"):
        return None, None
    if attrs.get("ensemble_fingerprint") == scene.ensemble_fingerprint:  # the same points
        return _Growth(tuple(range(scene.n_points)), scene.n_points), None
    if "result_arrays" not in attrs or not attrs.get("scene"):
        return None, None  # a store of format 1
    try:
        old = _scene_from_attrs(attrs, Path("."))
    except Exception:  # noqa: BLE001 - a scene that no longer loads (a network file moved ...) cannot be grown
        return None, None
    if old.unswept_fingerprint != scene.unswept_fingerprint or set(old.sweep_paths) != set(scene.sweep_paths):
        return None, None
    if [v.name for v in variables(scene)] != list(attrs["result_arrays"]):  # e.g. a first point with walls
        return None, None
    free: dict[str, list[int]] = {}
    for j in range(scene.n_points):
        free.setdefault(scene.point_key(j), []).append(j)
    point_map, lost = [], []
    for i in range(old.n_points):
        slots = free.get(old.point_key(i))
        if slots:
            point_map.append(slots.pop(0))
        else:
            lost.append(i)
    if lost:
        shown = "; ".join(old.point_label(i) for i in lost[:3]) + (f" and {len(lost) - 3} more" if len(lost) > 3 else "")
        return None, (f"the scene lacks {len(lost)} of the store's {old.n_points} sweep point(s) ({shown}); a store "
                      "keeps every point it holds: put them back in the scene's sweep (points may be added), or "
                      "choose another path (or pass --overwrite to replace the store)")
    return _Growth(tuple(point_map), scene.n_points), None


def _growable(path: Path, scene) -> bool:
    """True if the store at ``path`` can grow to ``scene`` (:func:`_growth_plan`)."""
    return _growth_plan(_effective_attrs(path), scene)[0] is not None


def _point_chunk_folder(array_dir: Path, a) -> Path:
    """The folder of root array ``a`` whose entry ``<i>`` holds every chunk of point ``i``."""
    enc = a.metadata.chunk_key_encoding
    if getattr(enc, "name", "default") != "default" or getattr(enc, "separator", "/") != "/" or a.chunks[0] != 1:
        raise StoreMismatch(f"store array {array_dir.name!r}: not chunked one point per folder; cannot renumber "
                            "its points (use another --out)")
    return array_dir / "c"


def _move_folder(src: Path, dst: Path) -> None:
    """Rename ``src`` to ``dst`` if ``src`` exists (one step of renumbering points; never replaces ``dst``)."""
    if not src.exists():
        return
    if dst.exists():
        raise StoreMismatch(f"store: cannot renumber {str(src)!r}: {str(dst)!r} exists already (was the store "
                            "changed outside warpfibre?)")
    os.rename(src, dst)


def _read_fingerprint(path: Path) -> tuple[str | None, str | None]:
    attrs = _effective_attrs(path)
    return attrs.get("scene_fingerprint"), attrs.get("scene_name")


def open_store(path, mode: str = "r") -> ResultStore:
    """Open an existing results store for reading (``mode='r'``) or writing (``'r+'``)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"store {str(path)!r}: no such file or directory")
    if not path.is_dir():
        raise InputError(f"store {str(path)!r}: is a file, not a warpfibre results store (a zarr folder)")
    fp, name = _read_fingerprint(path)
    if fp is None:
        raise InputError(f"store {str(path)!r}: not a warpfibre results store (no scene fingerprint in zarr.json)")
    if _root_attrs(path).get(GROWING):
        raise InputError(f"store {str(path)!r}: a run that was growing it to scene {name!r} was interrupted; run that "
                         "scene into it again to finish the growth")
    return ResultStore(path, mode=mode)


# -------------------------------------------------------- target safety
def _store_entries(path: Path) -> tuple[list[Path], list[Path]]:
    """(entries that belong to the store at ``path``, entries that do not), top level only.

    The store's own entries are ``zarr.json``, the lock, leftovers of
    interrupted writes, and the arrays and groups it wrote: those named in
    its consolidated metadata plus the ``realisations`` / ``analysis``
    groups, each a folder holding a zarr ``zarr.json``. Anything else (a
    user's file or folder) is foreign.
    """
    try:
        meta = json.loads((path / "zarr.json").read_text())
    except (OSError, ValueError):
        meta = {}
    names = {n.split("/")[0] for n in ((meta.get("consolidated_metadata") or {}).get("metadata") or {})}
    names |= {REALISATIONS_GROUP, ANALYSIS_GROUP}
    if not meta.get("consolidated_metadata"):  # an interrupted creation: the root arrays it made so far
        names |= {v for v in meta.get("attributes", {}).get("result_arrays", [])}
        names |= _COORDINATE_NAMES | set(meta.get("attributes", {}).get("sweep_paths", []))
        names |= set(meta.get("attributes", {}).get("sweep_names", []))
    ours, foreign = [], []
    for e in sorted(path.iterdir()):
        n = e.name
        if n == "zarr.json" or n.startswith(LOCK_NAME) or n.endswith(PARTIAL_SUFFIX):
            ours.append(e)
        elif n in names and e.is_dir() and not e.is_symlink() and (e / "zarr.json").is_file():
            ours.append(e)
        else:
            foreign.append(e)
    return ours, foreign


_COORDINATE_NAMES = {"point", "realisation", "seed", "family", "mode", "r_over_lc", "r_edges_over_lc", REVISION_ARRAY,
                     STRAIN_DIM}


def _is_within(a: Path, b: Path) -> bool:
    """Whether ``b`` is ``a`` or inside it."""
    try:
        b.relative_to(a)
        return True
    except ValueError:
        return False


def check_target(path, scene=None, *, overwrite: bool = False) -> None:
    """Refuse an ``--out`` that warpfibre must not write (or, with ``overwrite``, replace).

    Allowed: a path that does not exist (its nearest existing parent must be
    a writable folder), an empty folder, a warpfibre store of the same
    scene, and (with ``overwrite``) a warpfibre store of another scene. A
    file, a non-empty folder without a scene fingerprint, the working
    directory, the home directory, a folder holding the scene file, any
    parent of these, and a store with files that are not its own are
    refused with :class:`StoreMismatch` (overwrite changes none of that:
    nothing is deleted unless it is provably a store warpfibre wrote).
    """
    path = Path(path)
    where = f"--out {str(path)!r}"
    check_writable(path, "--out", directory=True)
    if not path.exists():
        return
    if not path.is_dir():
        raise StoreMismatch(f"{where}: is a file, not a warpfibre results store; choose another path")
    fp, name = _read_fingerprint(path)
    if fp is None:
        if any(not e.name.startswith(LOCK_NAME) for e in path.iterdir()):
            raise StoreMismatch(
                f"{where}: exists and is not a warpfibre results store (no scene fingerprint in its zarr.json); "
                "warpfibre writes only into a new or empty folder or a store it wrote. Choose another path.")
        return
    if scene is not None and not overwrite:
        if fp in (scene.fingerprint, scene.fingerprint_of_earlier_stores):
            return
        plan, lost = _growth_plan(_effective_attrs(path), scene)
        if plan is not None:
            return
        if lost:
            raise StoreMismatch(f"{where}: {lost}")
    if not overwrite:
        raise StoreMismatch(
            f"{where}: was written by a different scene ({name!r}, fingerprint {fp[:12]}) than "
            f"{getattr(scene, 'name', None)!r} ({getattr(scene, 'fingerprint', '?')[:12]}); pass --overwrite to "
            "replace it or choose another path")
    # --overwrite deletes: never a folder the user is working in, or one holding the scene or anything else
    real = path.resolve()
    protected = {"the working directory": Path.cwd().resolve(), "the home directory": Path.home().resolve()}
    src = getattr(scene, "source", None)
    if src and Path(src).is_file():
        protected["the folder of the scene file"] = Path(src).resolve().parent
    for what, p in protected.items():
        if _is_within(real, p):
            raise StoreMismatch(f"{where} --overwrite: refusing to replace {str(real)!r}: it is {what} or a parent "
                                f"of it ({str(p)!r}); choose another path")
    _, foreign = _store_entries(path)
    if foreign:
        shown = ", ".join(repr(e.name) for e in foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise StoreMismatch(f"{where} --overwrite: refusing to replace the store: it also holds {shown}, which "
                            "warpfibre did not write; move them out first or choose another path")


def check_writable(path, what: str, *, directory: bool = False) -> None:
    """Raise :class:`InputError` (naming ``what`` and the path) unless ``path`` can be created or written.

    directory: ``path`` is a folder to create or reuse (else a file to create or replace).
    """
    p = Path(path)
    where = f"{what} {str(p)!r}"
    if p.exists():
        if directory and not p.is_dir():
            return  # check_target says what is wrong with it
        if not directory and p.is_dir():
            raise InputError(f"{where}: is a folder; give a file name")
        if not os.access(p, os.W_OK) or (p.is_dir() and not os.access(p, os.X_OK)):
            raise InputError(f"{where}: is not writable")
        return
    parent = p.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(f"{where}: cannot be created: {str(parent)!r} is a file, not a folder")
    if not directory and parent != p.absolute().parent:
        raise InputError(f"{where}: cannot be written: the folder {str(p.absolute().parent)!r} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{where}: cannot be created: the folder {str(parent)!r} is not writable")


def _remove_store_entries(path: Path) -> None:
    """Delete the entries of the store at ``path`` that are its own (never the lock, never foreign files).

    The root ``zarr.json`` (holding the fingerprint) goes last, so an
    interrupted removal still leaves a folder that is provably ours.
    """
    ours, _ = _store_entries(path)
    root_meta = None
    for e in ours:
        if e.name.startswith(LOCK_NAME):
            continue
        if e.name == "zarr.json":
            root_meta = e
        elif e.is_dir() and not e.is_symlink():
            shutil.rmtree(e)
        else:
            e.unlink(missing_ok=True)
    if root_meta is not None:
        root_meta.unlink(missing_ok=True)


def _rmdir_if_empty(path: Path) -> None:
    try:
        path.rmdir()
    except OSError:
        pass
