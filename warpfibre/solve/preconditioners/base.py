"""What every preconditioner shares: the assembled K, the DOF → node map, apply on a device.

A preconditioner is built once for one realisation (``build_preconditioner``)
and applied as ``P.apply(r, z)`` on Warp arrays of the operator's device and
dtype (z = M⁻¹ r). ``print(P)`` tells what it is and what its setup cost.
Host preconditioners (Schwarz, AMG) compute in float64 with SciPy; on CUDA
their apply moves r and z between device and host once per application.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import warp as wp

from ...geometry.network import BASE
from ...model.network_model import NetworkModel
from ..direct import assemble_stiffness


def stiffness_matrix(model: NetworkModel, element_matrices: np.ndarray | None = None) -> sp.csr_matrix:
    """Assembled K over free DOFs (from the Warp element kernel, CPU, float64)."""
    if element_matrices is None:
        from ..operator import StiffnessOperator

        element_matrices = StiffnessOperator(model, device="cpu").element_matrices()
    return assemble_stiffness(model, element_matrices)


def base_segment_length(model: NetworkModel) -> float:
    """l_c for patch sizes and overlaps: mean length of the base segments (of all segments if none)."""
    base = model.network.family == BASE
    return float(np.mean(model.length[base])) if np.any(base) else float(np.mean(model.length))


def inverse_sqrt_diagonal(d: np.ndarray, what: str) -> np.ndarray:
    """diag^-½ of a block's diagonal ``d`` (its Jacobi scaling); a DOF without stiffness (d ≤ 0) →
    ``NetworkCannotBearShear("mechanism")`` naming ``what``."""
    from ...errors import NetworkCannotBearShear

    if not np.all(d > 0):
        raise NetworkCannotBearShear("mechanism", f"{what}: a DOF has no stiffness (zero diagonal)")
    return 1.0 / np.sqrt(d)


def dof_nodes(model: NetworkModel) -> np.ndarray:
    """(n_dof,) node of each free DOF (hinged nodes own several rotation DOFs)."""
    sd = model.dofs.segment_dofs
    seg = model.network.segments
    node_of = np.full(model.n_dof, -1, dtype=np.int64)
    for end in range(2):
        for c in range(3):
            d = sd[:, 3 * end + c]
            keep = d >= 0
            node_of[d[keep]] = seg[keep, end]
    return node_of


def dof_components(model: NetworkModel) -> np.ndarray:
    """(n_dof,) 0 = u_x, 1 = u_y, 2 = rotation."""
    sd = model.dofs.segment_dofs
    comp = np.full(model.n_dof, -1, dtype=np.int64)
    for end in range(2):
        for c in range(3):
            d = sd[:, 3 * end + c]
            comp[d[d >= 0]] = c
    return comp


def rigid_modes(model: NetworkModel, centre: np.ndarray | None = None) -> np.ndarray:
    """(n_dof, 3) translations x, y and the rotation about ``centre`` (no periodic unwrapping)."""
    node = dof_nodes(model)
    comp = dof_components(model)
    xy = model.network.nodes[node]
    c = xy.mean(axis=0) if centre is None else centre
    B = np.zeros((model.n_dof, 3))
    B[comp == 0, 0] = 1.0
    B[comp == 1, 1] = 1.0
    B[comp == 0, 2] = -(xy[comp == 0, 1] - c[1])
    B[comp == 1, 2] = xy[comp == 1, 0] - c[0]
    B[comp == 2, 2] = 1.0
    return B


def to_device(a: np.ndarray, z: wp.array) -> None:
    """Copy host float64 ``a`` into the Warp array ``z`` (casting to its dtype)."""
    if z.device.is_cpu:
        z.numpy()[:] = a
    else:
        np_t = np.float32 if z.dtype == wp.float32 else np.float64
        wp.copy(z, wp.array(a.astype(np_t), dtype=z.dtype, device="cpu"))


class Preconditioner:
    """Base: z = M⁻¹ r. Subclasses set ``kind``, ``n``, ``setup_seconds`` and ``info``."""

    kind = "identity"
    on_device = True  # apply() launches only Warp kernels (CUDA-graph capturable)

    def __init__(self, n: int):
        self.n = int(n)
        self.setup_seconds = 0.0
        self.info: dict = {}
        self.applications = 0
        self.apply_seconds = 0.0

    def apply(self, r: wp.array, z: wp.array) -> None:
        wp.copy(z, r)

    def __repr__(self) -> str:
        lines = [f"{type(self).__name__}(kind={self.kind!r}, n={self.n}, setup={self.setup_seconds:.3g} s, "
                 f"{'device' if self.on_device else 'host'} apply)"]
        for k, v in self.info.items():
            lines.append(f"  {k}: {v}")
        return "\n".join(lines)


class HostPreconditioner(Preconditioner):
    """Applied on the host in float64 (``solve(r) -> z`` on numpy arrays)."""

    on_device = False

    def solve(self, r: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def apply(self, r: wp.array, z: wp.array) -> None:
        t0 = time.perf_counter()
        rh = r.numpy().astype(np.float64, copy=True)
        zh = self.solve(rh)
        to_device(zh, z)
        self.applications += 1
        self.apply_seconds += time.perf_counter() - t0
