"""Realisation-averaged spatial maps around the inclusion (seed Figs. 1, 3, 4).

Positions are taken in a frame centred on the inclusion centre
(``net.meta['inclusion']['centre']``; the box centre when there is no
inclusion), wrapped to the minimum image along periodic directions, and
optionally rotated so that the inclusion axis is the x axis. Each realisation
contributes its samples (segment midpoints or nodes) with weights; the grid
holds, per bin:

``counts``  number of samples (over all realisations);
``mean``    mean value per sample (NaN where empty): e.g. the mean normalised
            segment energy, or the mean |U - U_aff|/(gamma W) of the nodes;
``total``   sum of values / n_realisations: the realisation-averaged content
            of the bin. For energy maps normalised by the total energy,
            ``total.sum()`` is the mean fraction of the energy inside the map
            (1 when every segment is included and inside the extent);
``density`` ``total`` / bin area (energy fraction per unit area).

Arrays are indexed [ix, iy] like :func:`numpy.histogram2d`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable

import numpy as np

from ..errors import InputError
from ._common import minimum_image
from .nonaffinity import nonaffine_displacement

__all__ = ["FieldMap", "segment_energy_map", "nonaffine_map", "frame_positions"]

_PARTS = {"stretch": (0,), "bend": (1,), "shear": (2,), "total": (0, 1, 2)}


@dataclass(frozen=True)
class FieldMap:
    """A binned, realisation-averaged field (see the module docstring)."""

    x_edges: np.ndarray
    y_edges: np.ndarray
    mean: np.ndarray
    counts: np.ndarray
    total: np.ndarray
    density: np.ndarray
    n_realisations: int
    quantity: str = ""
    attrs: dict[str, Any] = field(default_factory=dict)

    @property
    def x_centres(self) -> np.ndarray:
        return 0.5 * (self.x_edges[1:] + self.x_edges[:-1])

    @property
    def y_centres(self) -> np.ndarray:
        return 0.5 * (self.y_edges[1:] + self.y_edges[:-1])

    def plot(self, ax=None, field: str = "mean", log: bool = False, colorbar: bool = True, **kwargs):
        """pcolormesh of ``field`` ("mean", "total", "density" or "counts") on ``ax``.

        log: logarithmic colour scale (non-positive bins are left blank).
        kwargs go to :meth:`matplotlib.axes.Axes.pcolormesh` (cmap, vmin ...).
        Returns the QuadMesh.
        """
        import matplotlib.colors as mcolors
        import matplotlib.pyplot as plt

        if field not in ("mean", "total", "density", "counts"):
            raise InputError(f"field must be 'mean', 'total', 'density' or 'counts', got {field!r}")
        if ax is None:
            ax = plt.gca()
        z = np.asarray(getattr(self, field), dtype=np.float64).T
        if log:
            z = np.where(z > 0.0, z, np.nan)
            if "norm" not in kwargs:
                finite = z[np.isfinite(z)]
                if finite.size:
                    kwargs["norm"] = mcolors.LogNorm(
                        vmin=kwargs.pop("vmin", finite.min()), vmax=kwargs.pop("vmax", finite.max())
                    )
        kwargs.setdefault("shading", "flat")
        mesh = ax.pcolormesh(self.x_edges, self.y_edges, np.ma.masked_invalid(z), **kwargs)
        ax.set_aspect("equal")
        ax.set_xlabel(self.attrs.get("x_label", "x"))
        ax.set_ylabel(self.attrs.get("y_label", "y"))
        if colorbar:
            ax.figure.colorbar(mesh, ax=ax, label=f"{self.quantity} ({field})" if self.quantity else field)
        return mesh


def frame_positions(net, points, rotate=False, scale=None) -> np.ndarray:
    """(k, 2) ``points`` in the inclusion frame of ``net``.

    Centre: ``net.meta['inclusion']['centre']`` if set, else the box centre.
    Minimum image along ``net.periodic`` directions. rotate: ``False``; ``True``
    to rotate by -theta_i (inclusion axis -> x axis; needs an inclusion); or an
    angle in radians to rotate by its negative. scale: divide positions by this
    length (e.g. L_i or l_c); ``None`` keeps length units.
    """
    inc = net.meta.get("inclusion") if isinstance(net.meta, dict) else None
    centre = None if inc is None else inc.get("centre")
    if centre is None:
        centre = 0.5 * net.box
    p = np.asarray(points, dtype=np.float64) - np.asarray(centre, dtype=np.float64)
    p = minimum_image(p, net.box, (bool(net.periodic[0]), bool(net.periodic[1])))
    if rotate is not False and rotate is not None:
        if rotate is True:
            if inc is None or inc.get("angle") is None:
                raise InputError("rotate=True needs net.meta['inclusion']['angle'] (no inclusion in this network)")
            angle = float(inc["angle"])
        else:
            angle = float(rotate)
        c, s = np.cos(angle), np.sin(angle)
        p = np.column_stack([c * p[:, 0] + s * p[:, 1], -s * p[:, 0] + c * p[:, 1]])
    if scale is not None:
        sc = float(scale)
        if not sc > 0.0:
            raise InputError(f"scale must be positive, got {scale!r}")
        p = p / sc
    return p


def segment_energy_map(
    samples: Iterable,
    bins,
    extent=None,
    rotate=False,
    part: str = "total",
    *,
    families=(0,),
    normalise: str | None = "total",
    scale=None,
) -> FieldMap:
    """Per-segment energy map averaged over realisations (seed Figs. 1, 4).

    samples: iterable of ``(network, segment_energy)`` pairs, one per
    realisation, segment_energy (n_seg, 3) = (stretch, bend, shear).
    bins: int or (nx, ny) (as :func:`numpy.histogram2d`). extent:
    (xmin, xmax, ymin, ymax) in the frame (scaled units if ``scale``); ``None``:
    the first network's box around the centre. rotate, scale: see
    :func:`frame_positions`. part: "total", "stretch", "bend" or "shear"
    (the numerator). normalise: ``"total"`` divides by the realisation's total
    energy (all parts, all families, as the seed's H/H_total), ``"part"`` by
    the total of the chosen part, ``None`` keeps raw energies. families:
    segment families to map (default base only, as the seed); ``None`` for all.
    """
    if part not in _PARTS:
        raise InputError(f"part must be one of {tuple(_PARTS)}, got {part!r}")
    if normalise not in ("total", "part", None):
        raise InputError(f"normalise must be 'total', 'part' or None, got {normalise!r}")

    def gen():
        for k, item in enumerate(samples):
            try:
                net, energy = item
            except (TypeError, ValueError):
                raise InputError(f"sample {k} must be a (network, segment_energy) pair") from None
            e = np.asarray(energy, dtype=np.float64)
            if e.shape != (net.n_segments, 3):
                raise InputError(
                    f"sample {k}: segment_energy must have shape ({net.n_segments}, 3), got {e.shape}"
                )
            if not np.all(np.isfinite(e)):
                raise InputError(f"sample {k}: segment_energy contains NaN or inf")
            val = e[:, list(_PARTS[part])].sum(axis=1)
            if normalise is not None:
                denom = e.sum() if normalise == "total" else val.sum()
                if not denom > 0.0:
                    raise InputError(f"sample {k}: cannot normalise by a non-positive energy {denom!r}")
                val = val / denom
            keep = _family_mask(net, families)
            pos = frame_positions(net, net.segment_midpoints()[keep], rotate=rotate, scale=scale)
            yield net, pos, val[keep]

    label = f"{part} energy" + ("" if normalise is None else f" / H_{normalise}")
    attrs = dict(part=part, normalise=normalise, families=families, rotate=rotate)
    return _accumulate(gen(), bins, extent, scale, label, attrs)


def nonaffine_map(
    samples: Iterable,
    bins,
    extent=None,
    rotate=False,
    *,
    families=(0,),
    exclude_walls: bool = False,
    scale=None,
) -> FieldMap:
    """Map of |U - U_aff|/(gamma W_y) at nodes, averaged over realisations (seed Fig. 3).

    samples: iterable of ``(network, displacement, gamma, boundary)``. Nodes
    used: those on at least one segment of ``families`` (default base
    segments, which includes the base-inclusion cross-links; ``None``: every
    node), optionally without wall nodes. Other arguments as
    :func:`segment_energy_map`.
    """

    def gen():
        for k, item in enumerate(samples):
            try:
                net, disp, gamma, boundary = item
            except (TypeError, ValueError):
                raise InputError(
                    f"sample {k} must be a (network, displacement, gamma, boundary) tuple"
                ) from None
            val = nonaffine_displacement(net, disp, gamma, boundary)
            seg = _family_mask(net, families)
            keep = np.zeros(net.n_nodes, dtype=bool)
            keep[net.segments[seg].ravel()] = True
            if families is None:
                keep[:] = True
            if exclude_walls:
                keep &= np.asarray(net.wall) == 0
            pos = frame_positions(net, net.nodes[keep], rotate=rotate, scale=scale)
            yield net, pos, val[keep]

    attrs = dict(families=families, rotate=rotate, exclude_walls=exclude_walls)
    return _accumulate(gen(), bins, extent, scale, "|U - U_aff| / (gamma W)", attrs)


# ----------------------------------------------------------------- internals
def _family_mask(net, families) -> np.ndarray:
    if families is None:
        return np.ones(net.n_segments, dtype=bool)
    return np.isin(np.asarray(net.family), np.asarray(families, dtype=np.int64))


def _accumulate(items, bins, extent, scale, quantity, attrs) -> FieldMap:
    sums = counts = None
    xe = ye = None
    n_real = 0
    for net, pos, val in items:
        if extent is None:
            s = 1.0 if scale is None else float(scale)
            extent = (-0.5 * net.width / s, 0.5 * net.width / s, -0.5 * net.height / s, 0.5 * net.height / s)
        ext = np.asarray(extent, dtype=np.float64).ravel()
        if ext.size != 4 or not (ext[1] > ext[0] and ext[3] > ext[2]):
            raise InputError(
                f"extent must be (xmin, xmax, ymin, ymax) with xmin < xmax, ymin < ymax, got {extent!r}"
            )
        rng = [[ext[0], ext[1]], [ext[2], ext[3]]]
        h, xe_k, ye_k = np.histogram2d(pos[:, 0], pos[:, 1], bins=bins, range=rng, weights=val)
        c, _, _ = np.histogram2d(pos[:, 0], pos[:, 1], bins=[xe_k, ye_k])
        if sums is None:
            sums, counts, xe, ye = h, c, xe_k, ye_k
        else:
            sums += h
            counts += c
        n_real += 1
    if n_real == 0:
        raise InputError("samples is empty: need at least one realisation")
    area = np.outer(np.diff(xe), np.diff(ye))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(counts > 0, sums / counts, np.nan)
    total = sums / n_real
    unit = "" if scale is None else f" / {float(scale):g}"
    attrs = dict(attrs, extent=tuple(float(v) for v in np.ravel(extent)), scale=scale,
                 x_label=f"x{unit} (inclusion frame)", y_label=f"y{unit} (inclusion frame)")
    return FieldMap(
        x_edges=xe,
        y_edges=ye,
        mean=mean,
        counts=counts.astype(np.int64),
        total=total,
        density=total / area,
        n_realisations=n_real,
        quantity=quantity,
        attrs=attrs,
    )
