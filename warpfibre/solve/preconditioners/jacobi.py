"""Point Jacobi and node-block (3x3) Jacobi, applied by Warp kernels on the device."""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import warp as wp

from ...errors import NetworkCannotBearShear
from .base import Preconditioner, dof_components, dof_nodes


def _linalg():
    from ...kernels import linalg

    return linalg


class Jacobi(Preconditioner):
    """z = diag(K)⁻¹ r."""

    kind = "jacobi"

    def __init__(self, model, k: sp.csr_matrix, device: str = "cpu"):
        super().__init__(k.shape[0])
        t0 = time.perf_counter()
        d = k.diagonal()
        if not np.all(d > 0):
            raise NetworkCannotBearShear("mechanism", "K has a non-positive diagonal entry (a DOF with no stiffness)")
        self.dinv = wp.array(1.0 / d, dtype=wp.float64, device=device)
        self.device = device
        self.setup_seconds = time.perf_counter() - t0
        self.info = {"diagonal range": f"{d.min():.3g} .. {d.max():.3g}"}

    def apply(self, r, z):
        wp.launch(_linalg().jacobi_apply, dim=self.n, inputs=[self.dinv, r, z], device=self.device)


def node_blocks(model) -> np.ndarray:
    """(nb, 3) int32 DOF indices per block: (u_x, u_y, θ) of a node, -1 padded.

    A hinged node's further rotations become blocks of their own.
    """
    node = dof_nodes(model)
    comp = dof_components(model)
    n_nodes = model.network.n_nodes
    idx = np.full((n_nodes, 3), -1, dtype=np.int64)
    order = np.lexsort((np.arange(model.n_dof), comp, node))
    extra = []
    seen = np.zeros((n_nodes, 3), dtype=bool)
    for d in order:
        v, c = node[d], comp[d]
        if not seen[v, c]:
            idx[v, c] = d
            seen[v, c] = True
        else:
            extra.append(d)
    idx = idx[(idx >= 0).any(axis=1)]
    if extra:
        ex = np.full((len(extra), 3), -1, dtype=np.int64)
        ex[:, 2] = extra
        idx = np.concatenate([idx, ex])
    return idx.astype(np.int32)


class BlockJacobi(Preconditioner):
    """z = blockdiag(K_vv)⁻¹ r over node blocks (u_x, u_y, θ) — one Warp kernel."""

    kind = "block_jacobi"

    def __init__(self, model, k: sp.csr_matrix, device: str = "cpu"):
        super().__init__(k.shape[0])
        t0 = time.perf_counter()
        idx = node_blocks(model)
        nb = idx.shape[0]
        valid = idx >= 0
        safe = np.where(valid, idx, 0)
        kd = sp.csr_matrix(k)
        blocks = np.zeros((nb, 3, 3))
        for a in range(3):
            for b in range(3):
                vals = np.asarray(kd[safe[:, a], safe[:, b]]).ravel()
                blocks[:, a, b] = np.where(valid[:, a] & valid[:, b], vals, 0.0)
        # pad missing DOFs with identity, then invert in float64 (with a symmetric scaling)
        for a in range(3):
            blocks[~valid[:, a], a, a] = 1.0
        dg = np.sqrt(np.abs(np.einsum("bii->bi", blocks)))
        if not np.all(dg > 0):
            raise NetworkCannotBearShear("mechanism", "K has a zero diagonal entry (a DOF with no stiffness)")
        s = blocks / dg[:, :, None] / dg[:, None, :]
        try:
            np.linalg.cholesky(s)
        except np.linalg.LinAlgError:
            raise NetworkCannotBearShear("mechanism", "a node block of K is not positive definite") from None
        inv = np.linalg.inv(s) / dg[:, :, None] / dg[:, None, :]
        for a in range(3):
            inv[~valid[:, a], a, :] = 0.0
            inv[~valid[:, a], :, a] = 0.0
        self.idx = wp.array(idx, dtype=wp.int32, device=device)
        self.binv = wp.array(inv, dtype=wp.float64, device=device)
        self.nb = nb
        self.device = device
        self.setup_seconds = time.perf_counter() - t0
        self.info = {"blocks": nb, "block sizes": "3 (u_x, u_y, θ per node), 1 for extra hinge rotations"}

    def apply(self, r, z):
        wp.launch(_linalg().block3_apply, dim=self.nb, inputs=[self.idx, self.binv, r, z], device=self.device)
