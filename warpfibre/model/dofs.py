"""Degree-of-freedom map: which global unknown each segment end refers to.

Each node carries u_x, u_y. Rotations: one per node at a welded cross-link;
at a hinged cross-link each fibre through the node keeps its own rotation, so
the node carries 2 + (number of fibres through it) DOFs. Cross-links touched
by the inclusion are always welded. Prescribed DOFs (wall nodes, the pinned
translation of a fully periodic cell) get index -1: their fluctuation about
the affine field is zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..errors import InputError
from ..geometry.network import INCLUSION, INTERIOR, Network

JOINTS = ("welded", "hinged")
BOUNDARIES = ("walls", "lees_edwards")


@dataclass(frozen=True)
class DofMap:
    """segment_dofs: (m, 6) int32 global DOF of (u_x, u_y, θ) at ends 1 and 2 (-1 = prescribed).

    node_dofs: (n_nodes, 3) int32 DOF of each node's (u_x, u_y, θ); for a hinged
    node θ is the rotation of the first fibre through it.
    n_dof: number of free DOFs. hinged_nodes: (n_nodes,) bool.
    """

    segment_dofs: np.ndarray
    node_dofs: np.ndarray
    n_dof: int
    hinged_nodes: np.ndarray


def build_dofs(net: Network, joints: str = "welded", boundary: str = "walls") -> DofMap:
    if joints not in JOINTS:
        raise InputError(f"joints={joints!r}: must be one of {', '.join(JOINTS)}")
    if boundary not in BOUNDARIES:
        raise InputError(f"boundary={boundary!r}: must be one of {', '.join(BOUNDARIES)}")
    n, m = net.n_nodes, net.n_segments
    seg = net.segments

    # rotation keys: (node, fibre) at hinged nodes, (node, -1) elsewhere
    hinged = np.zeros(n, dtype=bool)
    if joints == "hinged":
        ends_node = seg.ravel()
        ends_fibre = np.repeat(net.fibre, 2)
        pairs = np.unique(np.stack([ends_node, ends_fibre], axis=1), axis=0)
        n_fibres_at = np.bincount(pairs[:, 0], minlength=n)
        touches_inclusion = np.zeros(n, dtype=bool)
        touches_inclusion[seg[net.family == INCLUSION].ravel()] = True
        hinged = (n_fibres_at > 1) & ~touches_inclusion
    key_fibre = np.where(hinged[seg], net.fibre[:, None], -1)  # (m, 2)
    # one rotation per node with no segment too (isolated nodes are pruned upstream); the (node, fibre)
    # pairs as one int64 key ordered like the pairs (a 1D unique: far faster than np.unique(axis=0))
    span = int(key_fibre.max(initial=-1)) + 2
    ukey, rot_of_end = np.unique(seg.ravel().astype(np.int64) * span + (key_fibre.ravel() + 1), return_inverse=True)
    uniq = np.stack([ukey // span, ukey % span - 1], axis=1)
    rot_of_end = rot_of_end.reshape(m, 2)
    n_rot = uniq.shape[0]

    # raw numbering: translations 0 .. 2n-1, rotations 2n .. 2n + n_rot - 1
    free = np.ones(2 * n + n_rot, dtype=bool)
    prescribed_nodes = net.wall != INTERIOR
    if boundary == "walls":
        free[2 * np.flatnonzero(prescribed_nodes)] = False
        free[2 * np.flatnonzero(prescribed_nodes) + 1] = False
        free[2 * n + np.flatnonzero(prescribed_nodes[uniq[:, 0]])] = False
    else:
        # pin one node's translation per connected component (the null space)
        graph = coo_matrix((np.ones(m), (seg[:, 0], seg[:, 1])), shape=(n, n))
        n_comp, labels = connected_components(graph, directed=False)
        first = np.full(n_comp, n, dtype=np.int64)
        np.minimum.at(first, labels, np.arange(n))
        free[2 * first] = False
        free[2 * first + 1] = False

    index = np.full(free.size, -1, dtype=np.int64)
    index[free] = np.arange(int(free.sum()))
    sd = np.empty((m, 6), dtype=np.int32)
    for end in range(2):
        node = seg[:, end]
        sd[:, 3 * end] = index[2 * node]
        sd[:, 3 * end + 1] = index[2 * node + 1]
        sd[:, 3 * end + 2] = index[2 * n + rot_of_end[:, end]]

    nd = np.full((n, 3), -1, dtype=np.int32)
    nd[:, 0] = index[2 * np.arange(n)]
    nd[:, 1] = index[2 * np.arange(n) + 1]
    # representative rotation per node: the first key of that node
    first_key = np.full(n, -1, dtype=np.int64)
    order = np.arange(n_rot)[::-1]
    first_key[uniq[order, 0]] = order
    has = first_key >= 0
    nd[has, 2] = index[2 * n + first_key[has]]
    return DofMap(segment_dofs=sd, node_dofs=nd, n_dof=int(free.sum()), hinged_nodes=hinged)
