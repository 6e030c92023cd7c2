"""Shear moduli from energies and the affine modulus from geometry (docs/model.md §5).

All moduli are 2D (per unit depth): force per length.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..geometry.stats import affine_modulus  # the one definition, shared with the solver
from ._common import check_gamma

__all__ = ["shear_modulus", "affine_modulus", "relative_energy_increase"]


def shear_modulus(energy, gamma, width, height):
    """G = 2 H / (gamma^2 W_x W_y) from the total elastic energy H.

    ``energy`` may be a scalar or an array (e.g. one energy per realisation);
    the result has the same shape (a float for scalar input).
    """
    g = check_gamma(gamma)
    w, h = float(width), float(height)
    if not (w > 0.0 and h > 0.0):
        raise InputError(f"width and height must be positive, got width={width!r}, height={height!r}")
    e = np.asarray(energy, dtype=np.float64)
    if np.any(e < 0.0):
        raise InputError(f"energy must be non-negative, got min {e.min()!r}")
    G = 2.0 * e / (g * g * w * h)
    return float(G) if G.ndim == 0 else G


def relative_energy_increase(H, H0):
    """(H - H0) / H0, the relative energy increase due to an inclusion.

    Scalars or broadcastable arrays; raises :class:`InputError` if any H0 <= 0
    (a base network that stores no energy has no meaningful relative increase).
    """
    H = np.asarray(H, dtype=np.float64)
    H0 = np.asarray(H0, dtype=np.float64)
    if np.any(~np.isfinite(H0)) or np.any(H0 <= 0.0):
        raise InputError(f"H0 must be finite and positive, got {H0!r}")
    if np.any(~np.isfinite(H)):
        raise InputError(f"H must be finite, got {H!r}")
    out = (H - H0) / H0
    return float(out) if out.ndim == 0 else out
