"""Preconditioners for the matrix-free PCG, built once per realisation (pyamg style).

    P = build_preconditioner(op_or_model, "schwarz", overlap=4.5)
    print(P)                    # what it is, what its setup cost
    solve_pcg(op, gamma, precond=P)   # reuse across a γ (or load) sweep

Kinds: ``none``, ``jacobi`` and ``block_jacobi`` (Warp kernels on the
operator's device), ``schwarz`` (two-level overlapping additive Schwarz, GDSW
coarse space; host SciPy), ``schwarz_device`` (the same two-level Schwarz with
dense patch and coarse inverses applied by Warp kernels on the device) and
``amg`` (pyamg smoothed aggregation; host). ``auto`` = ``schwarz`` on the CPU,
``schwarz_device`` on CUDA (the only ones robust on the hard cases, docs/solver.md), with the
GenEO coarse space for Mikado networks and GDSW otherwise (:func:`auto_coarse`).
"""

from __future__ import annotations

from ...errors import InputError
from .amg import AMG
from .base import HostPreconditioner, Preconditioner, stiffness_matrix
from .jacobi import BlockJacobi, Jacobi
from .schwarz import Schwarz
from .schwarz_device import SchwarzDevice

KINDS = {"none": Preconditioner, "jacobi": Jacobi, "block_jacobi": BlockJacobi, "schwarz": Schwarz,
         "schwarz_device": SchwarzDevice, "amg": AMG}


def auto_coarse(model) -> str:
    """``geneo`` for Mikado networks (fibres longer than the patches carry near-floppy modes that GDSW misses),
    ``gdsw`` otherwise (on Voronoi networks GenEO's setup does not pay). Measured: BENCHMARKS.md §7, "Schwarz
    coarse spaces"."""
    return "geneo" if model.network.meta.get("generator") == "mikado" else "gdsw"


def auto_kind(device: str | None) -> str:
    """``schwarz_device`` on CUDA devices, host ``schwarz`` on the CPU (the faster of the two on each: BENCHMARKS.md §2
    and §7)."""
    import warp as wp

    return "schwarz_device" if device is not None and wp.get_device(device).is_cuda else "schwarz"


def build_preconditioner(op_or_model, kind: str = "auto", k=None, device: str | None = None, **options) -> Preconditioner:
    """Build a preconditioner of ``kind`` for a StiffnessOperator or a NetworkModel.

    k: the assembled K if already at hand (else assembled from the Warp
    element kernel); device: where device preconditioners live (default: the
    operator's device, or ``cpu`` for a model); options: the kind's own
    keyword arguments (e.g. ``overlap``, ``target_dofs``, ``coarse`` for
    ``schwarz``; pyamg options for ``amg``).
    """
    from ..operator import StiffnessOperator

    if isinstance(op_or_model, StiffnessOperator):
        model = op_or_model.model
        device = device or op_or_model.device
        ke = op_or_model.element_matrices()
    else:
        model, ke = op_or_model, None
        device = device or "cpu"
    if kind == "auto":
        kind = auto_kind(device)
        if "coarse" not in options:
            options = dict(options, coarse=auto_coarse(model))
    if kind not in KINDS:
        raise InputError(f"preconditioner={kind!r}: must be one of auto, {', '.join(KINDS)}")
    if k is None:
        k = stiffness_matrix(model, ke)
    if kind == "none":
        return Preconditioner(model.n_dof)
    if kind in ("jacobi", "block_jacobi"):
        if options:
            raise InputError(f"preconditioner {kind!r} takes no options, got {sorted(options)}")
        return KINDS[kind](model, k, device=device)
    try:
        if kind == "schwarz_device":
            return SchwarzDevice(model, k, device=device, **options)
        return KINDS[kind](model, k, **options)
    except TypeError as e:  # an unknown keyword: name it, not a Python signature error
        if "unexpected keyword" not in str(e):
            raise
        bad = str(e).split("'")[1] if "'" in str(e) else str(e)
        raise InputError(f"preconditioner {kind!r}: unknown option {bad!r} (given: {sorted(options)})") from None


__all__ = ["build_preconditioner", "Preconditioner", "HostPreconditioner", "Jacobi", "BlockJacobi", "Schwarz", "SchwarzDevice", "AMG",
           "KINDS", "auto_kind", "auto_coarse"]
