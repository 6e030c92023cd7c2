"""User-supplied networks: build a validated :class:`Network` from plain arrays.

Every problem raises :class:`~warpfibre.errors.InputError` naming the argument
and the offending value. NaN in ``mu`` / ``kappa`` means "use the base value"
(the default); any other non-finite, zero or negative stiffness is an error.
"""

from __future__ import annotations

import numbers

import numpy as np

from ..errors import InputError
from . import periodic as pbc
from .network import BASE, BOTTOM, INCLUSION, INTERIOR, SIDE, TOP, Network

__all__ = ["network_from_arrays", "validate_network"]

_SIDES = ("free", "clamped")


def _array(name, value, kinds, ndim, shape_tail=(), n=None, dtype=None):
    if isinstance(value, np.ndarray):
        arr = value
    else:
        try:
            arr = np.asarray(value)
        except (TypeError, ValueError) as exc:
            raise InputError(f"{name}: cannot be read as an array ({exc})") from None
    if arr.dtype.kind not in kinds:
        raise InputError(f"{name}: must have a {'/'.join(_KINDNAMES[k] for k in kinds)} dtype, got dtype {arr.dtype}")
    if arr.ndim != ndim or tuple(arr.shape[1:]) != tuple(shape_tail):
        want = "(n" + "".join(f", {s}" for s in shape_tail) + ")"
        raise InputError(f"{name}: must have shape {want}, got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise InputError(f"{name}: must have {n} rows, got shape {arr.shape}")
    if dtype is not None:
        arr = arr.astype(dtype)
    return arr


_KINDNAMES = {"i": "signed integer", "u": "unsigned integer", "f": "float", "b": "bool"}


def _size(name, value):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise InputError(f"{name}: must be a positive finite number, got {value!r}")
    v = float(value)
    if not np.isfinite(v) or v <= 0:
        raise InputError(f"{name}: must be a positive finite number, got {value!r}")
    return v


def _int_values(name, arr, allowed=None, lo=None, hi=None):
    if arr.size == 0:
        return
    if allowed is not None:
        bad = ~np.isin(arr, allowed)
        if bad.any():
            raise InputError(f"{name}: values must be in {list(allowed)}, got {arr[bad].ravel()[:5].tolist()!r}")
    if lo is not None and arr.min() < lo:
        raise InputError(f"{name}: values must be >= {lo}, got {arr.min()!r}")
    if hi is not None and arr.max() > hi:
        raise InputError(f"{name}: values must be <= {hi}, got {arr.max()!r}")


def network_from_arrays(
    nodes,
    segments,
    width=None,
    height=None,
    image=None,
    family=None,
    fibre=None,
    mu=None,
    kappa=None,
    wall=None,
    periodic=(False, False),
    sides="free",
    *,
    kind: str = "user",
    meta: dict | None = None,
) -> Network:
    """Validate user arrays and return a :class:`Network`.

    nodes: (n, 2) real coordinates. segments: (m, 2) integer node indices.
    width, height: box size; if omitted (non-periodic directions only) the
    bounding-box extent is used and the nodes are shifted so the box starts
    at 0 (the shift is recorded in ``meta['origin']``). image: (m, 2) integer
    periodic shifts of node j (zero in non-periodic directions; default 0).
    family: (m,) BASE/INCLUSION (default BASE). fibre: (m,) non-negative ints
    (default: each segment its own fibre). mu, kappa: (m,) positive stiffness
    overrides, NaN = default. wall: (n,) INTERIOR/BOTTOM/TOP/SIDE; if omitted
    and y is not periodic, nodes within 1e-9·height of y = 0 / y = height
    become BOTTOM / TOP. periodic: (bool, bool). sides: "free" or "clamped";
    "clamped" (x not periodic) flags non-wall nodes within 1e-9·width of
    x = 0 / x = width as SIDE.

    Rejected: wrong shapes/dtypes, NaN/inf coordinates, nodes outside the
    box, non-positive sizes, indices out of range, self-loops, zero-length
    segments, duplicate segments (same node pair and image in either
    orientation), image shifts in non-periodic directions, bad flags,
    negative/zero/inf stiffness.
    """
    # ---- periodic / sides
    try:
        per = tuple(periodic)
    except TypeError:
        raise InputError(f"periodic: must be a pair of bools, got {periodic!r}") from None
    if len(per) != 2 or not all(isinstance(p, (bool, np.bool_)) for p in per):
        raise InputError(f"periodic: must be a pair of bools, got {periodic!r}")
    per = (bool(per[0]), bool(per[1]))
    if sides not in _SIDES:
        raise InputError(f"sides: must be one of {_SIDES}, got {sides!r}")
    if sides == "clamped" and per[0]:
        raise InputError(f"sides: 'clamped' needs a network that is not periodic in x, got periodic={per!r}")

    # ---- nodes
    X = _array("nodes", nodes, "iuf", 2, (2,), dtype=np.float64)
    n = X.shape[0]
    if n < 2:
        raise InputError(f"nodes: need at least 2 nodes, got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        bad = np.flatnonzero(~np.all(np.isfinite(X), axis=1))
        raise InputError(f"nodes: coordinates must be finite; node {int(bad[0])} is {X[bad[0]].tolist()!r}")
    meta = dict(meta or {})
    origin = [0.0, 0.0]
    sizes = []
    for ax, (name, val) in enumerate((("width", width), ("height", height))):
        if val is None:
            if per[ax]:
                raise InputError(f"{name}: must be given for a periodic direction, got None")
            lo, hi = X[:, ax].min(), X[:, ax].max()
            if not hi > lo:
                raise InputError(f"{name}: bounding-box extent of the nodes is {hi - lo!r}; give {name} explicitly")
            if lo != 0.0:
                X = X.copy()
                X[:, ax] -= lo
                origin[ax] = float(lo)
            sizes.append(float(hi - lo))
        else:
            sizes.append(_size(name, val))
    W, H = sizes
    if origin != [0.0, 0.0]:
        meta["origin"] = origin
    box = np.array([W, H])
    for ax, name in enumerate(("x", "y")):
        b = box[ax]
        slack = 1e-9 * b
        if per[ax]:
            bad = (X[:, ax] < 0) | (X[:, ax] >= b)
        else:
            bad = (X[:, ax] < -slack) | (X[:, ax] > b + slack)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            rng = f"[0, {b!r})" if per[ax] else f"[0, {b!r}]"
            raise InputError(f"nodes: node {k} has {name} = {X[k, ax]!r} outside {rng}")

    # ---- segments
    S = _array("segments", segments, "iu", 2, (2,))
    if S.size and (S.min() < 0 or S.max() >= n):
        bad = int(np.flatnonzero((S < 0).any(1) | (S >= n).any(1))[0])
        raise InputError(f"segments: segment {bad} = {S[bad].tolist()!r} has a node index outside [0, {n})")
    S = S.astype(np.int64)
    m = S.shape[0]
    if m < 1:
        raise InputError(f"segments: need at least one segment, got shape {S.shape}")
    loops = S[:, 0] == S[:, 1]
    if loops.any():
        k = int(np.flatnonzero(loops)[0])
        raise InputError(f"segments: segment {k} = {S[k].tolist()!r} is a self-loop")

    # ---- image
    if image is None:
        img = np.zeros((m, 2), dtype=np.int8)
    else:
        img = _array("image", image, "iu", 2, (2,), n=m)
        if img.size and (img.min() < -127 or img.max() > 127):
            raise InputError(f"image: shifts must fit int8, got range [{img.min()}, {img.max()}]")
        img = img.astype(np.int8)
        for ax in range(2):
            if not per[ax] and np.any(img[:, ax] != 0):
                k = int(np.flatnonzero(img[:, ax] != 0)[0])
                raise InputError(
                    f"image: segment {k} has image {img[k].tolist()!r} along a non-periodic direction (periodic={per!r})"
                )

    # ---- lengths / duplicates
    vec = pbc.segment_vectors(X, S, img, box)
    lens = np.hypot(vec[:, 0], vec[:, 1])
    zero = lens <= 1e-12 * max(W, H)
    if zero.any():
        k = int(np.flatnonzero(zero)[0])
        raise InputError(f"segments: segment {k} = {S[k].tolist()!r} has zero length ({lens[k]!r})")
    flip = S[:, 0] > S[:, 1]
    key = np.concatenate(
        [np.where(flip[:, None], S[:, ::-1], S), np.where(flip[:, None], -img, img).astype(np.int64)], axis=1
    )
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    if np.any(cnt > 1):
        k = int(np.flatnonzero(cnt[inv.ravel()] > 1)[0])
        raise InputError(f"segments: segment {k} = {S[k].tolist()!r} (image {img[k].tolist()!r}) is duplicated")

    # ---- per-segment labels
    if family is None:
        fam = np.full(m, BASE, dtype=np.int8)
    else:
        fam = _array("family", family, "iu", 1, n=m)
        _int_values("family", fam, allowed=[BASE, INCLUSION])
        fam = fam.astype(np.int8)
    if fibre is None:
        fib = np.arange(m, dtype=np.int64)
    else:
        fib = _array("fibre", fibre, "iu", 1, n=m)
        _int_values("fibre", fib, lo=0)
        fib = fib.astype(np.int64)

    def stiff(name, val):
        if val is None:
            return None
        a = _array(name, val, "iuf", 1, n=m, dtype=np.float64)
        bad = ~np.isnan(a) & (~np.isfinite(a) | (a <= 0))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise InputError(f"{name}: must be positive and finite (NaN = default); segment {k} has {a[k]!r}")
        return a

    mu_a = stiff("mu", mu)
    ka_a = stiff("kappa", kappa)

    # ---- walls
    if wall is None:
        wl = np.full(n, INTERIOR, dtype=np.int8)
        if not per[1]:
            tol = 1e-9 * H
            wl[np.abs(X[:, 1]) <= tol] = BOTTOM
            wl[np.abs(X[:, 1] - H) <= tol] = TOP
    else:
        wl = _array("wall", wall, "iu", 1, n=n)
        _int_values("wall", wl, allowed=[INTERIOR, BOTTOM, TOP, SIDE])
        wl = wl.astype(np.int8)
        if per[1] and np.any((wl == BOTTOM) | (wl == TOP)):
            raise InputError(f"wall: BOTTOM/TOP wall nodes need a network not periodic in y (periodic={per!r})")
        if per[0] and np.any(wl == SIDE):
            raise InputError(f"wall: SIDE nodes need a network not periodic in x (periodic={per!r})")
    if sides == "clamped":
        tol = 1e-9 * W
        at_side = (np.abs(X[:, 0]) <= tol) | (np.abs(X[:, 0] - W) <= tol)
        wl = wl.copy()
        wl[at_side & (wl == INTERIOR)] = SIDE
    if not isinstance(kind, str):
        raise InputError(f"kind: must be a string, got {kind!r}")
    return Network(
        nodes=X,
        segments=S,
        image=img,
        family=fam,
        fibre=fib,
        wall=wl,
        width=W,
        height=H,
        periodic=per,
        mu=mu_a,
        kappa=ka_a,
        kind=kind,
        meta=meta,
    )


def validate_network(net: Network) -> Network:
    """Re-run the full :func:`network_from_arrays` validation on an existing network."""
    return network_from_arrays(
        net.nodes,
        net.segments,
        width=net.width,
        height=net.height,
        image=net.image,
        family=net.family,
        fibre=net.fibre,
        mu=net.mu,
        kappa=net.kappa,
        wall=net.wall,
        periodic=tuple(bool(p) for p in net.periodic),
        kind=net.kind,
        meta=net.meta,
    )
