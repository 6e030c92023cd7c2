"""The beam model of a fibre segment: which element, how many, and its Φ.

A segment (cross-link to cross-link) of length ℓ, stretching stiffness μ = EA,
bending stiffness κ = EI and transverse shear stiffness G_s (default μ/2) is
represented, after exact static condensation of its interior element nodes,
by the exact Timoshenko frame element with an *effective* shear parameter
Φ_eff = Φ_s − Φ_q (see ``kernels/beam.py`` for the element itself):

==================  ==========================  =========
element             Φ_s (shear flexibility)     Φ_q
==================  ==========================  =========
``b21`` (n elems)   12κ/(G_s ℓ²)                1/n²
``abaqus_b21``      12κ/(G_s ℓ²) + SCF μ/(G_s n²)  1/n²
``timoshenko``      12κ/(G_s ℓ²)                0
``euler_bernoulli`` 0                           0
==================  ==========================  =========

``b21`` is a chain of n linear elements with one-point (reduced) shear
integration, as the seed's Abaqus B21 mesh without Abaqus's slenderness
scaling; ``abaqus_b21`` adds that scaling (f_p = 1/(1 + SCF h² A/(12 I)),
SCF = 0.25), which makes each element's Φ_h larger by SCF·μ/G_s (= 0.5 for
G_s = μ/2). Φ_q is the bending energy the one-point chain misses (its moment
is constant per element), Φ_s the shear compliance; both enter the energy
split of :func:`kernels.beam.segment_response`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

ELEMENTS = ("b21", "abaqus_b21", "timoshenko", "euler_bernoulli")
ABAQUS_SCF = 0.25


@dataclass(frozen=True)
class BeamOptions:
    """How each segment is modelled.

    element: one of :data:`ELEMENTS`.
    elements_per_segment: n ≥ 1 (used by ``b21`` and ``abaqus_b21``; the seed used 4).
    shear_ratio: G_s / μ (default 0.5, i.e. G_s = K G_f A with K = 1, G_f = E/2).
    """

    element: str = "b21"
    elements_per_segment: int = 4
    shear_ratio: float = 0.5

    def __post_init__(self) -> None:
        if self.element not in ELEMENTS:
            raise InputError(f"element={self.element!r}: must be one of {', '.join(ELEMENTS)}")
        n = self.elements_per_segment
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise InputError(f"elements_per_segment={n!r}: must be an integer >= 1")
        r = self.shear_ratio
        if not (isinstance(r, (int, float, np.floating)) and np.isfinite(r) and r > 0):
            raise InputError(f"shear_ratio={r!r}: must be a positive finite number (G_s/mu)")

    @property
    def label(self) -> str:
        if self.element in ("b21", "abaqus_b21"):
            return f"{self.element}x{self.elements_per_segment}"
        return self.element

    def phi_terms(self, length: np.ndarray, mu: np.ndarray, kappa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Φ_s, Φ_q) per segment, each (m,) float64."""
        length = np.asarray(length, dtype=np.float64)
        gs = self.shear_ratio * np.asarray(mu, dtype=np.float64)
        phi = 12.0 * np.asarray(kappa, dtype=np.float64) / (gs * length**2)
        n2 = float(self.elements_per_segment) ** 2
        if self.element == "b21":
            return phi, np.full_like(phi, 1.0 / n2)
        if self.element == "abaqus_b21":
            return phi + ABAQUS_SCF / (self.shear_ratio * n2), np.full_like(phi, 1.0 / n2)
        if self.element == "timoshenko":
            return phi, np.zeros_like(phi)
        return np.zeros_like(phi), np.zeros_like(phi)


def segment_coefficients(
    length: np.ndarray, mu: np.ndarray, kappa: np.ndarray, options: BeamOptions
) -> dict[str, np.ndarray]:
    """Element coefficients per segment, float64, computed without cancellation.

    Returns a = μ/ℓ, c = κ/(ℓ³ (1 + Φ_eff)), phi = Φ_eff, phi_s, phi_q.
    1 + Φ_eff is formed as (1 − Φ_q) + Φ_s so that n = 1 (1 − 1 = 0 exactly)
    keeps full precision for slender segments.
    """
    phi_s, phi_q = options.phi_terms(length, mu, kappa)
    denom = (1.0 - phi_q) + phi_s
    if np.any(denom <= 0.0):
        raise InputError("segment with non-positive 1 + Phi_eff (zero shear and bending compliance)")
    return {
        "a": mu / length,
        "c": kappa / (length**3 * denom),
        "phi": phi_s - phi_q,
        "phi_s": phi_s,
        "phi_q": phi_q,
    }
