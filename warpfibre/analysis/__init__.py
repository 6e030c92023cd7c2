"""warpfibre.analysis: moduli, nonaffinity, spatial maps and fits of solved networks.

Pure numpy/scipy post-processing of solver outputs (displacement (n_nodes, 3),
segment_energy (n_seg, 3), gamma, boundary); knows nothing of solvers or files.
"""

from .fits import (
    Fit,
    PowerLawFit,
    collapse_quality,
    fit_power_law,
    fit_sin2,
    fit_sin2_sin4,
    kappa_critical,
    mu_critical,
    plateau,
)
from .maps import FieldMap, frame_positions, nonaffine_map, segment_energy_map
from .moduli import affine_modulus, relative_energy_increase, shear_modulus
from .nonaffinity import AngularNonaffinity, angular_nonaffinity, nonaffine_displacement, nonaffine_vectors

__all__ = [
    "AngularNonaffinity",
    "FieldMap",
    "Fit",
    "PowerLawFit",
    "affine_modulus",
    "angular_nonaffinity",
    "collapse_quality",
    "fit_power_law",
    "fit_sin2",
    "fit_sin2_sin4",
    "frame_positions",
    "kappa_critical",
    "mu_critical",
    "nonaffine_displacement",
    "nonaffine_map",
    "nonaffine_vectors",
    "plateau",
    "relative_energy_increase",
    "segment_energy_map",
    "shear_modulus",
]
