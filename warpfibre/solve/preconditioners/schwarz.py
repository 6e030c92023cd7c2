"""Two-level overlapping additive Schwarz with a GDSW-type coarse space (host, SciPy).

Recipe (issue 3, measured there on Voronoi networks up to 192k DOF):

* non-overlapping **boxes** tile the cell (``target_dofs`` free DOFs each);
  nodes joined by very short segments (< ``merge_length`` l_c) are kept in one
  box, so a near-rigid pair never straddles a box boundary;
* each box grown by ``overlap`` (in units of the mean segment length l_c,
  periodic minimum image) is a **patch**, solved exactly (sparse LU of K_pp);
* **coarse space** (``coarse="gdsw"``): interface nodes — nodes with a segment
  into another box — are grouped by the set of boxes they touch; each group
  carries its 3 rigid-body modes (translations, rotation about the group
  centre; every rotation DOF of a hinged node turns with it), extended
  discrete-harmonically into the box interiors (K_II x_I = −K_IΓ x_Γ, one
  factorisation per box). ``coarse="rbm"``: the 3 rigid modes of each patch
  (the variant that does not scale); ``coarse=None``: one level.

z = Σ_i R_iᵀ K_i⁻¹ R_i r + Φ (ΦᵀKΦ)⁻¹ Φᵀ r (symmetric, positive definite).
Setup and apply run on the host in float64; on CUDA every apply copies r to
the host and z back (see docs/solver.md for what that costs).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components

from ...errors import NetworkCannotBearShear
from ...geometry.network import BASE
from .base import HostPreconditioner, dof_components, dof_nodes


def _factor(a: sp.spmatrix, what: str):
    """Sparse LU of an SPD block (symmetric mode); singular → mechanism."""
    a = sp.csc_matrix(a)
    if a.shape[0] == 0:
        return lambda b: b
    d = a.diagonal()
    if not np.all(d > 0):
        raise NetworkCannotBearShear("mechanism", f"{what}: a DOF has no stiffness (zero diagonal)")
    s = 1.0 / np.sqrt(d)
    S = sp.diags(s)
    try:
        lu = spla.splu(sp.csc_matrix(S @ a @ S), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
    except RuntimeError as e:
        raise NetworkCannotBearShear("mechanism", f"{what} is singular ({e})") from None
    if np.abs(lu.U.diagonal()).min() <= 1e-14:
        raise NetworkCannotBearShear("mechanism", f"{what} is numerically singular (zero-energy modes)")

    def solve(b):
        if b.ndim == 1:
            return s * lu.solve(s * b)
        return s[:, None] * lu.solve(s[:, None] * b)

    solve.nnz = lu.L.nnz + lu.U.nnz
    return solve


def _periodic_delta(d: np.ndarray, box: np.ndarray, periodic) -> np.ndarray:
    out = d.copy()
    for ax in range(2):
        if periodic[ax]:
            out[..., ax] -= box[ax] * np.rint(out[..., ax] / box[ax])
    return out


class Schwarz(HostPreconditioner):
    kind = "schwarz"
    factor_patches = True  # sparse-LU each patch here (SchwarzDevice inverts them densely instead)
    factor_coarse = True

    def __init__(
        self,
        model,
        k: sp.csr_matrix,
        target_dofs: int = 1300,
        boxes: tuple[int, int] | None = None,
        overlap: float = 4.5,
        coarse: str | None = "gdsw",
        merge_length: float = 1e-2,
    ):
        super().__init__(k.shape[0])
        t0 = time.perf_counter()
        net = model.network
        n = self.n
        k = sp.csr_matrix(k)
        lc = float(np.mean(model.length[net.family == BASE])) if np.any(net.family == BASE) else float(np.mean(model.length))
        box = net.box
        per = net.periodic
        xy = net.nodes
        node = dof_nodes(model)
        comp = dof_components(model)
        n_nodes = net.n_nodes
        active = np.zeros(n_nodes, dtype=bool)
        active[node] = True
        seg = net.segments

        # ---- non-overlapping boxes (short-segment clusters kept together)
        if boxes is None:
            nbox = max(1, int(round(n / target_dofs)))
            nbx = max(1, int(round(np.sqrt(nbox * box[0] / box[1]))))
            nby = max(1, int(round(nbox / nbx)))
        else:
            nbx, nby = boxes
        hx, hy = box[0] / nbx, box[1] / nby
        bx = np.clip(np.floor(xy[:, 0] / hx), 0, nbx - 1).astype(np.int64)
        by = np.clip(np.floor(xy[:, 1] / hy), 0, nby - 1).astype(np.int64)
        node_box = bx + nbx * by
        short = model.length < merge_length * lc
        if short.any():
            g = sp.coo_matrix((np.ones(short.sum()), (seg[short, 0], seg[short, 1])), shape=(n_nodes, n_nodes))
            _, lab = connected_components(g, directed=False)
            root = np.full(lab.max() + 1, n_nodes)
            np.minimum.at(root, lab, np.arange(n_nodes))
            node_box = node_box[root[lab]]
        nb = nbx * nby
        self.box_grid = (nbx, nby)

        # ---- overlapping patches
        dofs_of_node = sp.csr_matrix((np.ones(n), (node, np.arange(n))), shape=(n_nodes, n))
        self.patches = []
        self.patch_solves = []
        t_p = time.perf_counter()
        delta = overlap * lc
        for b in range(nb):
            ix, iy = b % nbx, b // nbx
            lo = np.array([ix * hx, iy * hy])
            hi = lo + np.array([hx, hy])
            c = 0.5 * (lo + hi)
            d = _periodic_delta(xy - c, box, per)
            ex = np.maximum(np.abs(d) - 0.5 * (hi - lo), 0.0)
            inside = (np.hypot(ex[:, 0], ex[:, 1]) <= delta) | (node_box == b)
            inside &= active
            if not inside.any():
                continue
            pd = np.sort(dofs_of_node[np.flatnonzero(inside)].indices)
            self.patches.append(pd)
            if self.factor_patches:
                self.patch_solves.append(_factor(k[pd][:, pd], f"patch {b} of K"))
        t_p = time.perf_counter() - t_p

        # ---- coarse space
        t_c = time.perf_counter()
        self.phi = None
        if coarse == "gdsw" and nb > 1:
            self.phi = self._gdsw(model, k, node, comp, node_box, active, lc)
        elif coarse == "rbm" and nb > 1:
            r_, c_, v_, nc = [], [], [], 0
            for pd in self.patches:
                u, rows = self._modes(xy, node[pd], comp[pd], pd, box, per)
                r_.append(np.repeat(rows, u.shape[1]))
                c_.append(np.tile(np.arange(nc, nc + u.shape[1]), rows.size))
                v_.append(u.ravel())
                nc += u.shape[1]
            self.phi = sp.csc_matrix((np.concatenate(v_), (np.concatenate(r_), np.concatenate(c_))), shape=(n, nc))
        elif coarse not in (None, "none", "gdsw", "rbm"):
            raise ValueError(f"coarse={coarse!r}: must be 'gdsw', 'rbm' or None")
        self.kc = None
        if self.phi is not None:
            kc = (self.phi.T @ k @ self.phi).tocsc()
            self.kc = 0.5 * (kc + kc.T)
            if self.factor_coarse:
                self.coarse_solve = _factor(self.kc, "coarse matrix")
        t_c = time.perf_counter() - t_c

        sizes = np.array([p.size for p in self.patches])
        self.lc, self.overlap, self.setup_times = lc, overlap, {"patches": t_p, "coarse": t_c}
        self.setup_seconds = time.perf_counter() - t0
        self.info = {
            "boxes": f"{nbx} x {nby} (target {target_dofs} DOF/box)",
            "patch DOFs": f"mean {sizes.mean():.0f}, max {sizes.max()} (overlap {overlap} l_c, l_c = {lc:.3g})",
            "patch factor nnz": int(sum(getattr(s, "nnz", 0) for s in self.patch_solves)),
            "coarse": f"{coarse}: {0 if self.phi is None else self.phi.shape[1]} vectors "
            f"({0 if self.phi is None else 100 * self.phi.shape[1] / n:.1f}% of DOFs)",
            "setup s": f"patches {t_p:.3g}, coarse {t_c:.3g}",
        }

    # ---------------------------------------------------------------- coarse
    @staticmethod
    def _modes(xy, nodes, comps, rows, box, per) -> sp.csc_matrix:
        """(len(rows), ≤3) orthonormalised rigid modes of the DOFs ``rows`` (and ``rows``)."""
        p = xy[nodes]
        rel = _periodic_delta(p - p[0], box, per)
        rel -= rel.mean(axis=0)
        B = np.zeros((rows.size, 3))
        B[comps == 0, 0] = 1.0
        B[comps == 1, 1] = 1.0
        B[comps == 0, 2] = -rel[comps == 0, 1]
        B[comps == 1, 2] = rel[comps == 1, 0]
        B[comps == 2, 2] = 1.0
        u, s, _ = np.linalg.svd(B, full_matrices=False)
        keep = s > 1e-10 * max(s.max(), 1e-300)
        return u[:, keep], rows

    def _gdsw(self, model, k, node, comp, node_box, active, lc):
        net = model.network
        n = self.n
        seg = net.segments
        a, b = seg[:, 0], seg[:, 1]
        use = active[a] & active[b]
        a, b = a[use], b[use]
        cross = node_box[a] != node_box[b]
        n_nodes = net.n_nodes
        iface = np.zeros(n_nodes, dtype=bool)
        iface[a[cross]] = True
        iface[b[cross]] = True
        # set of boxes each interface node touches (its own and its neighbours')
        touch = {}
        for u, v in zip(np.concatenate([a[cross], b[cross]]), np.concatenate([b[cross], a[cross]])):
            touch.setdefault(int(u), {int(node_box[u])}).add(int(node_box[v]))
        groups = {}
        for u, s in touch.items():
            groups.setdefault(tuple(sorted(s)), []).append(u)
        dof_iface = iface[node]
        rows_l, cols_l, vals_l = [], [], []
        nc = 0
        for key in sorted(groups):
            gn = np.array(sorted(groups[key]))
            mask = np.isin(node, gn)
            rows = np.flatnonzero(mask)
            if rows.size == 0:
                continue
            u, rr = self._modes(net.nodes, node[rows], comp[rows], rows, net.box, net.periodic)
            for j in range(u.shape[1]):
                rows_l.append(rr)
                cols_l.append(np.full(rr.size, nc))
                vals_l.append(u[:, j])
                nc += 1
        phi_g = sp.csc_matrix(
            (np.concatenate(vals_l), (np.concatenate(rows_l), np.concatenate(cols_l))), shape=(n, nc)
        )
        # discrete-harmonic extension into each box interior
        G = np.flatnonzero(dof_iface)
        kig_phi = (k[:, G] @ phi_g[G]).tocsr()  # (n, nc): K_·Γ Φ_Γ
        ext_r, ext_c, ext_v = [], [], []
        dof_box = node_box[node]
        for bb in np.unique(dof_box[~dof_iface]):
            I = np.flatnonzero((dof_box == bb) & ~dof_iface)
            rhs = kig_phi[I]
            cols = np.unique(rhs.indices)
            if cols.size == 0:
                continue
            solve = _factor(k[I][:, I], f"box {bb} interior of K")
            x = -solve(rhs[:, cols].toarray())
            x[np.abs(x) < 1e-300] = 0.0
            ii, jj = np.nonzero(x)
            ext_r.append(I[ii])
            ext_c.append(cols[jj])
            ext_v.append(x[ii, jj])
        phi = phi_g.tocoo()
        r = np.concatenate([phi.row] + ext_r)
        c = np.concatenate([phi.col] + ext_c)
        v = np.concatenate([phi.data] + ext_v)
        return sp.csc_matrix((v, (r, c)), shape=(n, nc))

    # ----------------------------------------------------------------- apply
    def solve(self, r: np.ndarray) -> np.ndarray:
        z = np.zeros_like(r)
        for pd, s in zip(self.patches, self.patch_solves):
            z[pd] += s(r[pd])
        if self.phi is not None:
            z += self.phi @ self.coarse_solve(self.phi.T @ r)
        return z
