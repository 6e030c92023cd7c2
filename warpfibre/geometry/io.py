"""Saving and loading networks: a plain, documented ``.npz`` format.

Format ``warpfibre.network``, version 1
---------------------------------------
An uncompressed numpy ``.npz`` archive (a zip of ``.npy`` files), written
with ``numpy.savez`` and read with ``numpy.load(..., allow_pickle=False)``
(no pickled objects anywhere). Members:

=============  ===========  ==================  ==========================================
name           dtype        shape               meaning (see :mod:`.network`)
=============  ===========  ==================  ==========================================
``header``     unicode      ()                  JSON object, below
``nodes``      float64      (n_nodes, 2)        node coordinates
``segments``   int64        (n_seg, 2)          node indices (i, j)
``image``      int8         (n_seg, 2)          periodic image shift of node j
``family``     int8         (n_seg,)            0 = base, 1 = inclusion
``fibre``      int64        (n_seg,)            fibre id
``wall``       int8         (n_nodes,)          0 interior, 1 bottom, 2 top, 3 side
``mu``         float64      (n_seg,)            optional; stretching override, NaN = default
``kappa``      float64      (n_seg,)            optional; bending override, NaN = default
=============  ===========  ==================  ==========================================

``header`` JSON keys: ``format`` (= ``"warpfibre.network"``), ``version``
(= 1), ``width``, ``height`` (floats), ``periodic`` ([bool, bool]), ``kind``
(str), ``has_mu``, ``has_kappa`` (bool) and ``meta`` (a JSON object; numpy
scalars/arrays are stored as numbers/lists, tuples come back as lists).

Writing is atomic: the archive is written to a temporary file in the target
directory, flushed and fsync'ed, then moved over the target with
``os.replace``; a crash leaves either the old file or the new one, never a
half-written one. Loading re-runs the full validation of
:func:`.user.network_from_arrays`: a truncated, malformed, wrong-version or
hostile file (object arrays, wrong dtypes or shapes, NaN coordinates, bad
indices ...) raises :class:`~warpfibre.errors.InputError` naming the field.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile

import numpy as np

from ..errors import InputError
from .network import Network
from .user import network_from_arrays
from ..checks import jsonable as _jsonable

__all__ = ["save_network", "load_network", "FORMAT_NAME", "FORMAT_VERSION"]

FORMAT_NAME = "warpfibre.network"
FORMAT_VERSION = 1

_ARRAYS = {
    "nodes": (np.float64, 2),
    "segments": (np.int64, 2),
    "image": (np.int8, 2),
    "family": (np.int8, 1),
    "fibre": (np.int64, 1),
    "wall": (np.int8, 1),
    "mu": (np.float64, 1),
    "kappa": (np.float64, 1),
}


def save_network(path, net: Network) -> None:
    """Write ``net`` to ``path`` (``.npz`` format documented in this module), atomically."""
    if not isinstance(net, Network):
        raise InputError(f"net: must be a Network, got {type(net).__name__}")
    path = os.fspath(path)
    header = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "width": float(net.width),
        "height": float(net.height),
        "periodic": [bool(net.periodic[0]), bool(net.periodic[1])],
        "kind": str(net.kind),
        "has_mu": net.mu is not None,
        "has_kappa": net.kappa is not None,
        "meta": _jsonable(net.meta, strict=True),
    }
    arrays = {
        "header": np.array(json.dumps(header, allow_nan=True)),
        "nodes": np.ascontiguousarray(net.nodes, dtype=np.float64),
        "segments": np.ascontiguousarray(net.segments, dtype=np.int64),
        "image": np.ascontiguousarray(net.image, dtype=np.int8),
        "family": np.ascontiguousarray(net.family, dtype=np.int8),
        "fibre": np.ascontiguousarray(net.fibre, dtype=np.int64),
        "wall": np.ascontiguousarray(net.wall, dtype=np.int8),
    }
    if net.mu is not None:
        arrays["mu"] = np.ascontiguousarray(net.mu, dtype=np.float64)
    if net.kappa is not None:
        arrays["kappa"] = np.ascontiguousarray(net.kappa, dtype=np.float64)
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".npz", dir=d)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _read_member(z, name):
    try:
        arr = z[name]
    except KeyError:
        raise InputError(f"{name}: missing from the network file") from None
    except ValueError as exc:  # object arrays need pickle, which is refused
        raise InputError(f"{name}: unreadable or contains objects ({exc})") from None
    except (OSError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile) as exc:
        raise InputError(f"{name}: truncated or corrupt ({exc})") from None
    except Exception as exc:  # zlib errors, CRC errors ...
        raise InputError(f"{name}: corrupt ({type(exc).__name__}: {exc})") from None
    return arr


def load_network(path) -> Network:
    """Read a network written by :func:`save_network`, re-validating every field."""
    path = os.fspath(path)
    try:
        z = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputError(f"path: no such file {path!r}") from None
    except Exception as exc:
        raise InputError(f"path: {path!r} is not a readable .npz network file ({type(exc).__name__}: {exc})") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise InputError(f"path: {path!r} is a bare .npy array, not a .npz network archive")
    with z:
        h = _read_member(z, "header")
        if h.dtype.kind != "U" or h.shape != ():
            raise InputError(f"header: must be a scalar unicode string, got dtype {h.dtype} shape {h.shape}")
        try:
            header = json.loads(str(h))
        except json.JSONDecodeError as exc:
            raise InputError(f"header: not valid JSON ({exc})") from None
        if not isinstance(header, dict):
            raise InputError(f"header: must be a JSON object, got {type(header).__name__}")
        if header.get("format") != FORMAT_NAME:
            raise InputError(f"format: expected {FORMAT_NAME!r}, got {header.get('format')!r}")
        if header.get("version") != FORMAT_VERSION:
            raise InputError(f"version: this reader supports version {FORMAT_VERSION}, got {header.get('version')!r}")
        for key in ("width", "height", "periodic", "kind", "meta"):
            if key not in header:
                raise InputError(f"{key}: missing from the header")
        if not isinstance(header["meta"], dict):
            raise InputError(f"meta: must be a JSON object, got {header['meta']!r}")
        for key in ("has_mu", "has_kappa"):
            if not isinstance(header.get(key, False), bool):
                raise InputError(f"{key}: must be a bool, got {header.get(key)!r}")
        for key in ("width", "height"):
            if isinstance(header[key], bool) or not isinstance(header[key], (int, float)):
                raise InputError(f"{key}: must be a number, got {header[key]!r}")
        per = header["periodic"]
        if not (isinstance(per, list) and len(per) == 2 and all(isinstance(p, bool) for p in per)):
            raise InputError(f"periodic: must be a pair of bools, got {per!r}")
        if not isinstance(header["kind"], str):
            raise InputError(f"kind: must be a string, got {header['kind']!r}")
        arrays = {}
        for name, (dtype, ndim) in _ARRAYS.items():
            if name in ("mu", "kappa") and not header.get(f"has_{name}", False):
                if name in z.files:
                    raise InputError(f"{name}: present in the file but has_{name} is false")
                arrays[name] = None
                continue
            a = _read_member(z, name)
            if a.dtype != np.dtype(dtype):
                raise InputError(f"{name}: must have dtype {np.dtype(dtype)}, got {a.dtype}")
            if a.ndim != ndim:
                raise InputError(f"{name}: must be {ndim}-dimensional, got shape {a.shape}")
            arrays[name] = a
    return network_from_arrays(
        arrays["nodes"],
        arrays["segments"],
        width=header["width"],
        height=header["height"],
        image=arrays["image"],
        family=arrays["family"],
        fibre=arrays["fibre"],
        mu=arrays["mu"],
        kappa=arrays["kappa"],
        wall=arrays["wall"],
        periodic=(per[0], per[1]),
        kind=header["kind"],
        meta=header["meta"],
    )
