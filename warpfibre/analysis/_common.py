"""Shared helpers of the analysis package: argument checks, boundary inference.

Minimum image and wrapping are re-exported from :mod:`warpfibre.geometry.periodic`.

Private: everything here is used by :mod:`.nonaffinity`, :mod:`.maps` and
:mod:`.fits`; nothing here is public API.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..geometry.periodic import minimum_image, wrap  # noqa: F401  (the one owner of minimum-image arithmetic)

BOUNDARIES = ("walls", "lees_edwards")


def resolve_boundary(net, boundary: str | None) -> str:
    """The boundary mode, inferred from the network's periodicity when ``None``.

    A network periodic in y can only be sheared with Lees-Edwards conditions
    (walls need :meth:`Network.cut_walls`, which makes it non-periodic in y).
    """
    if boundary is None:
        return "lees_edwards" if bool(net.periodic[1]) else "walls"
    if boundary not in BOUNDARIES:
        raise InputError(f"boundary must be one of {BOUNDARIES}, got {boundary!r}")
    if boundary == "lees_edwards" and not (net.periodic[0] and net.periodic[1]):
        raise InputError(
            f"boundary='lees_edwards' needs a fully periodic network, got periodic={tuple(net.periodic)}"
        )
    return boundary


def periodic_flags(net, boundary: str) -> tuple[bool, bool]:
    """Which directions use the minimum image for this boundary mode."""
    if boundary == "lees_edwards":
        return True, True
    return bool(net.periodic[0]), False


def check_gamma(gamma) -> float:
    g = float(gamma)
    if not np.isfinite(g) or g == 0.0:
        raise InputError(f"gamma must be finite and non-zero, got {gamma!r}")
    return g


def check_displacement(net, displacement) -> np.ndarray:
    """(n_nodes, 2) translational part of a (n_nodes, 2 or 3) displacement array."""
    u = np.asarray(displacement, dtype=np.float64)
    if u.ndim != 2 or u.shape[0] != net.n_nodes or u.shape[1] not in (2, 3):
        raise InputError(
            f"displacement must have shape ({net.n_nodes}, 3) (u_x, u_y, theta), got {u.shape}"
        )
    if not np.all(np.isfinite(u[:, :2])):
        raise InputError("displacement contains NaN or inf")
    return u[:, :2]


def node_selection(net, nodes) -> np.ndarray:
    """Sorted unique node indices from ``None`` (all), a boolean mask or an index array."""
    if nodes is None:
        return np.arange(net.n_nodes)
    sel = np.asarray(nodes)
    if sel.dtype == bool:
        if sel.shape != (net.n_nodes,):
            raise InputError(f"boolean node mask must have shape ({net.n_nodes},), got {sel.shape}")
        return np.flatnonzero(sel)
    if not np.issubdtype(sel.dtype, np.integer):
        raise InputError(f"nodes must be a boolean mask or integer indices, got dtype {sel.dtype}")
    sel = np.unique(sel.ravel())
    if sel.size and (sel[0] < 0 or sel[-1] >= net.n_nodes):
        raise InputError(f"node indices must lie in [0, {net.n_nodes}), got [{sel[0]}, {sel[-1]}]")
    return sel
