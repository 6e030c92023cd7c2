"""Does treating the stiff inclusion specially help the host two-level Schwarz? (not a test)

    OMP_NUM_THREADS=1 python studies/bench_inclusion_deflation.py --out out/bench_inclusion_deflation
    python studies/bench_inclusion_deflation.py --cases voronoi --variants gdsw,incl-patch --out DIR

Every variant is the host ``schwarz`` preconditioner (default boxes 1300 DOF,
overlap 4.5 l_c) post-processed from the outside (nothing of warpfibre is
changed); the inclusion is the segment family ``INCLUSION`` of the network,
its DOFs Γ those of the inclusion's nodes; a region is ``band`` (the DOFs of
the nodes within --radius = 4.5 l_c, periodic minimum image, of an inclusion
node), ``r<N>`` (within N l_c), ``patches`` (the Schwarz patches holding Γ),
``full`` (all DOFs) or ``raw`` (Γ only). Variants (grammar: ``make_variant``):

* ``gdsw`` / ``geneo``: the plain preconditioner (the baselines);
* ``incl-patch[-<region>]``: one extra additive patch (default: band; sparse
  LU, ``schwarz._factor``) appended to the patches (the apply is Σ patches +
  coarse); ``incl-patch-hop2``: the inclusion nodes and their graph neighbours
  up to 2 hops;
* ``incl-rbm-<region>``: the inclusion's 3 rigid-body modes on Γ
  (``Schwarz._modes``) extended discrete-harmonically into region \\ Γ (zero
  outside; ``full``: one factorisation of K over the non-inclusion DOFs, a
  direct solve's cost) appended to Φ, K_c = ΦᵀKΦ re-formed
  (``schwarz.coarse_matrix``) and refactorised;
* ``incl-dofs-<region>``: the same with every Γ DOF as a column (|Γ| columns:
  K_c then holds the inclusion's Schur complement on that region);
* ``incl-patch+rbm``: ``incl-patch`` and ``incl-rbm-band`` together;
* ``incl-schur[-<region>]``, ``incl-defl-rbm-<region>``: a first, exact
  multiplicative step on a space W — the balancing (BNN) form
  z = Q r + (I − QK) M⁻¹ (I − KQ) r, Q = W (WᵀKW)⁻¹ Wᵀ (SPD, two extra K·v per
  apply), with W the identity on Γ (on the region), or the 3 rigid modes
  extended into the region;
* ``geneo+…``: the same post-processing of the ``geneo`` preconditioner.

Cases: ``voronoi`` / ``mikado`` = studies/bench_gpu_schwarz.build_case(small=True)
(Voronoi 2000 seeds ≈ 12k DOF, κ_i/κ = 1e11, μ_i/μ = 1e3, L_i = 0.45 W;
Mikado L/l_c = 43.5, W = 2.2 L ≈ 20.7k DOF, κ_i/κ = 1e13); ``voronoi-hard``:
the same Voronoi with κ_i/κ = 1e13, μ_i/μ = 1e6; ``voronoi48k``: 8000 seeds
(≈ 48k DOF), the ``voronoi`` parameters (``voronoi24k`` 4000 seeds; ``voronoi96k``
16000 seeds, not run by default). Per case: the direct solve (the Π
referee), the ``gdsw`` iterations on the same network without the inclusion
(how much the inclusion costs at all), then per variant setup seconds (base +
extra), the extra patch / coarse sizes, apply time (median of --n-apply),
PCG (rtol 1e-8) iterations and seconds and the Π gap (Π_pcg − Π_direct)/|Π_direct|.
Writes bench_inclusion_deflation.json / .md to --out after every variant;
every variant's error is caught and recorded.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import copy  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for p_ in (str(ROOT / "studies"), str(ROOT)):
    if p_ not in sys.path:
        sys.path.insert(0, p_)

from _bench import cpu_model, fmt, median_time, record_variant, run_cases  # noqa: E402

GAMMA = 1e-5
RTOL = 1e-8
MAXITER = 3000

CASES = "voronoi,voronoi-hard,mikado,voronoi24k,voronoi48k"
# case -> (generator, size, l_b/l_c, κ_i/κ, μ_i/μ, L_i/l_c cap); voronoi / mikado are build_case(small=True)
CASE_PARAMS = {
    "voronoi": ("voronoi", 2_000, 1e-3, 1e11, 1e3, 170.0),
    "voronoi-hard": ("voronoi", 2_000, 1e-3, 1e13, 1e6, 170.0),
    "mikado": ("mikado", 2.2, 1e-4, 1e13, 1e3, 180.0),
    "voronoi24k": ("voronoi", 4_000, 1e-3, 1e11, 1e3, 170.0),
    "voronoi48k": ("voronoi", 8_000, 1e-3, 1e11, 1e3, 170.0),
    "voronoi96k": ("voronoi", 16_000, 1e-3, 1e11, 1e3, 170.0),  # not in the default --cases
}
GDSW_VARIANTS = ["gdsw", "incl-patch", "incl-patch-hop2", "incl-rbm-raw", "incl-rbm-band", "incl-rbm-r10",
                 "incl-rbm-patches", "incl-rbm-full", "incl-dofs-band", "incl-dofs-r10", "incl-dofs-full",
                 "incl-patch+rbm", "incl-schur", "incl-schur-band", "incl-defl-rbm-band", "incl-defl-rbm-full"]
GENEO_VARIANTS = ["geneo", "geneo+incl-patch", "geneo+incl-rbm-band", "geneo+incl-rbm-full", "geneo+incl-dofs-r10",
                  "geneo+incl-schur-band"]
ALL_VARIANTS = GDSW_VARIANTS + GENEO_VARIANTS  # examples; make_variant parses the grammar
DEFAULT_VARIANTS = {  # per case (geneo only where it is the recommended coarse space: Mikado)
    "voronoi": GDSW_VARIANTS,
    "voronoi-hard": GDSW_VARIANTS,
    "mikado": GDSW_VARIANTS + GENEO_VARIANTS,
    "voronoi24k": GDSW_VARIANTS,
    "voronoi48k": GDSW_VARIANTS,
    "voronoi96k": [v for v in GDSW_VARIANTS if v != "incl-dofs-full"],  # |Γ| full-domain solves: too slow
}


def log(*a):
    print(*a, flush=True)


# ---------------------------------------------------------------------------- cases
def build(name: str, inclusion: bool = True, seed: int = 1):
    """(model, info) of a case (``voronoi`` / ``mikado``: as bench_gpu_schwarz.build_case(small=True))."""
    from warpfibre.geometry import mikado, n_fibres_for, network_stats, voronoi
    from warpfibre.model import build_model

    if name not in CASE_PARAMS:
        raise SystemExit(f"--cases: unknown case {name!r} ({', '.join(CASE_PARAMS)})")
    if name in ("voronoi", "mikado") and inclusion:
        from bench_gpu_schwarz import build_case

        return build_case(name, small=True, seed=seed)
    gen, size, lbr, k_ratio, mu_ratio, li_cap = CASE_PARAMS[name]
    t = time.perf_counter()
    if gen == "voronoi":
        base = voronoi(n_seeds=size, width=1.0, seed=seed)
    else:
        base = mikado(n_fibres_for(43.5, size), length=1.0, width=size, seed=seed)
    lc = network_stats(base).l_c
    li = min(li_cap * lc, 0.45 * base.width)
    mu = 1.0
    kappa = mu * (lbr * lc) ** 2
    net = base.with_inclusion(length=li, angle=np.pi / 4, mu=mu_ratio * mu, kappa=k_ratio * kappa) if inclusion else base
    model = build_model(net, mu, kappa)
    info = dict(case=name, seed=seed, n_dof=model.n_dof, n_segments=model.n_segments, l_c=lc, W_over_lc=base.width / lc,
                L_i_over_lc=li / lc, kappa_i_over_kappa=k_ratio, mu_i_over_mu=mu_ratio, lb_over_lc=lbr,
                build_seconds=time.perf_counter() - t)
    return model, info


def assemble(model):
    from warpfibre.solve.direct import assemble_load, assemble_stiffness
    from warpfibre.solve.operator import StiffnessOperator

    op = StiffnessOperator(model, device="cpu")
    ke = op.element_matrices()
    return op, assemble_stiffness(model, ke).tocsr(), assemble_load(model, ke, GAMMA)


# ---------------------------------------------------------------------------- inclusion geometry
class Inclusion:
    """DOF sets of the inclusion: Γ (its nodes' DOFs), bands within r l_c of it, graph-hop sets."""

    def __init__(self, model, radius_lc: float):
        from warpfibre.geometry.network import INCLUSION
        from warpfibre.solve.preconditioners.base import base_segment_length, dof_components, dof_nodes
        from warpfibre.solve.preconditioners.schwarz import _periodic_delta

        net = model.network
        self.model = model
        self.node = dof_nodes(model)
        self.comp = dof_components(model)
        self.lc = base_segment_length(model)
        inc = net.family == INCLUSION
        if not inc.any():
            raise ValueError("the network has no inclusion segments")
        self.nodes = np.unique(net.segments[inc].ravel())
        self.gamma = self.dofs_of(self.nodes)
        # distance (in l_c, periodic minimum image) of every node to the nearest inclusion node
        dmin = np.full(net.n_nodes, np.inf)
        for i in range(0, self.nodes.size, 32):
            d = _periodic_delta(net.nodes[None, :, :] - net.nodes[self.nodes[i:i + 32], None, :], net.box, net.periodic)
            dmin = np.minimum(dmin, np.hypot(d[..., 0], d[..., 1]).min(axis=0))
        self.dist_lc = dmin / self.lc
        self.radius = radius_lc
        self.band = self.within(radius_lc)
        seg = net.segments
        self.adj = sp.coo_matrix((np.ones(2 * len(seg)), (np.r_[seg[:, 0], seg[:, 1]], np.r_[seg[:, 1], seg[:, 0]])),
                                 shape=(net.n_nodes, net.n_nodes)).tocsr()

    def dofs_of(self, nodes) -> np.ndarray:
        return np.flatnonzero(np.isin(self.node, nodes))

    def within(self, radius_lc: float) -> np.ndarray:
        """DOFs of the nodes within ``radius_lc`` l_c of an inclusion node."""
        return self.dofs_of(np.flatnonzero(self.dist_lc <= radius_lc))

    def hops(self, h: int) -> np.ndarray:
        m = np.zeros(self.adj.shape[0], dtype=bool)
        m[self.nodes] = True
        for _ in range(h):
            m |= (self.adj @ m.astype(float)) > 0
        return self.dofs_of(np.flatnonzero(m))

    def modes(self) -> np.ndarray:
        """(|Γ|, 3) orthonormal rigid modes of the inclusion's DOFs."""
        from warpfibre.solve.preconditioners.schwarz import Schwarz

        net = self.model.network
        u, _ = Schwarz._modes(net.nodes, self.node[self.gamma], self.comp[self.gamma], self.gamma, net.box,
                              net.periodic)
        return u

    def region(self, spec: str, P=None) -> np.ndarray | None:
        """DOFs of ``spec``: raw (None), band (the default radius), r<N> (N l_c), patches (of P meeting Γ), full."""
        if spec == "raw":
            return None
        if spec == "band":
            return self.band
        if spec == "full":
            return np.arange(self.node.size)
        if spec == "patches":
            hit = [pd for pd in P.patches if np.intersect1d(pd, self.gamma, assume_unique=True).size]
            return np.unique(np.concatenate(hit))
        if spec.startswith("r"):
            return self.within(float(spec[1:]))
        raise SystemExit(f"unknown region {spec!r} (raw, band, r<N>, patches, full)")


def extended(k, inc: Inclusion, u: np.ndarray, region: np.ndarray | None) -> sp.csc_matrix:
    """(n, c) columns ``u`` on Γ, extended discrete-harmonically into ``region`` \\ Γ (zero elsewhere; None: raw)."""
    from warpfibre.solve.preconditioners.schwarz import _factor

    n = k.shape[0]
    g = inc.gamma
    rows, vals = [np.repeat(g, u.shape[1])], [u.ravel()]
    cols = [np.tile(np.arange(u.shape[1]), g.size)]
    if region is not None:
        interior = np.setdiff1d(region, g)
        solve = _factor(k[interior][:, interior], "inclusion extension block of K")
        x = -solve(np.asarray(k[interior][:, g] @ u))
        ii, jj = np.nonzero(x)
        rows.append(interior[ii])
        cols.append(jj)
        vals.append(x[ii, jj])
    return sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, u.shape[1]))


def identity_columns(n: int, dofs: np.ndarray) -> sp.csc_matrix:
    return sp.csc_matrix((np.ones(dofs.size), (dofs, np.arange(dofs.size))), shape=(n, dofs.size))


# ---------------------------------------------------------------------------- post-processing
def with_patch(P, k, dofs, what):
    """A copy of P with one more additive patch ``dofs`` (sparse LU)."""
    from warpfibre.solve.preconditioners.schwarz import _factor

    Q = copy.copy(P)
    Q.info = dict(P.info)
    Q.patches = list(P.patches) + [np.sort(dofs)]
    Q.patch_solves = list(P.patch_solves) + [_factor(k[dofs][:, dofs], what)]
    Q.info["extra patch"] = f"{what}: {dofs.size} DOFs, LU nnz {Q.patch_solves[-1].nnz}"
    return Q


def with_coarse(P, k, extra: sp.csc_matrix, what):
    """A copy of P with the columns ``extra`` appended to Φ; K_c re-formed and refactorised."""
    from warpfibre.errors import NetworkCannotBearShear
    from warpfibre.solve.preconditioners.schwarz import COARSE_SHIFT, _factor, coarse_matrix

    Q = copy.copy(P)
    Q.info = dict(P.info)
    Q.phi = extra.tocsc() if P.phi is None else sp.hstack([P.phi, extra]).tocsc()
    shift = P.coarse_shift
    try:
        Q.kc = coarse_matrix(Q.phi, k, shift)
        Q.coarse_solve = _factor(Q.kc, "coarse matrix")
    except NetworkCannotBearShear:
        if shift:
            raise
        shift = COARSE_SHIFT  # the new columns nearly dependent on the GDSW ones: shift as GenEO does
        Q.kc = coarse_matrix(Q.phi, k, shift)
        Q.coarse_solve = _factor(Q.kc, "coarse matrix (shifted)")
    Q.info["extra coarse"] = f"{what}: +{extra.shape[1]} columns (shift {shift:g})"
    return Q


class Balanced:
    """z = Q r + (I − QK) M⁻¹ (I − KQ) r, Q = W (WᵀKW)⁻¹ Wᵀ: an exact first step on span W (SPD)."""

    def __new__(cls, M, k, W, what):
        from warpfibre.solve.preconditioners.base import HostPreconditioner
        from warpfibre.solve.preconditioners.schwarz import _factor, coarse_matrix

        class _Balanced(HostPreconditioner):
            kind = f"{M.kind}+balanced"

            def __init__(self):
                super().__init__(M.n)
                self.M, self.k, self.W = M, k, sp.csc_matrix(W)
                self.WT = self.W.T.tocsr()
                self.E = coarse_matrix(self.W, k)
                self.E_solve = _factor(self.E, f"{what}: WᵀKW")
                self.patches, self.phi, self.kc = M.patches, M.phi, M.kc
                self.info = dict(M.info, balanced=f"{what}: W {W.shape[1]} columns, nnz {W.nnz}")

            def q(self, r):
                return self.W @ self.E_solve(self.WT @ r)

            def solve(self, r):
                y = self.q(r)
                z = self.M.solve(r - self.k @ y)
                return z - self.q(self.k @ z) + y

        return _Balanced()


def make_variant(label, bases, k, inc: Inclusion):
    """(preconditioner, record with the extra setup seconds) of ``label``, post-processing the cached base.

    Grammar (``geneo+`` prefix: on the geneo base, else on gdsw): ``gdsw`` | ``geneo`` |
    ``incl-patch[-<region>]`` | ``incl-patch-hop<h>`` | ``incl-rbm-<region>`` (3 rigid modes → Φ) |
    ``incl-dofs-<region>`` (every Γ DOF → Φ: K_c holds the Schur complement of the inclusion on that
    region) | ``incl-patch+rbm`` | ``incl-schur`` (exact multiplicative step on Γ) | ``incl-schur-<region>``
    (on the region's DOFs) | ``incl-defl-rbm-<region>`` (on the rigid modes extended into it), with
    <region> one of raw, band, r<N>, patches, full (see :meth:`Inclusion.region`).
    """
    base_kind = "geneo" if label.startswith("geneo") else "gdsw"
    P = bases[base_kind]
    what = label.split("+", 1)[1] if label.startswith("geneo+") else label
    n = k.shape[0]
    t = time.perf_counter()
    rec = {"base": base_kind}
    parts = what.split("-")
    if what in ("gdsw", "geneo"):
        Q = P
    elif what == "incl-patch+rbm":
        Q = with_coarse(with_patch(P, k, inc.band, "inclusion band"), k, extended(k, inc, inc.modes(), inc.band),
                        what)
        rec["extra_patch_dofs"] = int(inc.band.size)
    elif what.startswith("incl-patch-hop"):
        d = inc.hops(int(what[len("incl-patch-hop"):]))
        Q = with_patch(P, k, d, what)
        rec["extra_patch_dofs"] = int(d.size)
    elif what.startswith("incl-patch"):
        d = inc.region(parts[2] if len(parts) > 2 else "band", P)
        Q = with_patch(P, k, d, what)
        rec["extra_patch_dofs"] = int(d.size)
    elif what.startswith("incl-rbm-"):
        Q = with_coarse(P, k, extended(k, inc, inc.modes(), inc.region(parts[2], P)), what)
    elif what.startswith("incl-dofs-"):
        Q = with_coarse(P, k, extended(k, inc, np.eye(inc.gamma.size), inc.region(parts[2], P)), what)
    elif what == "incl-schur":
        Q = Balanced(P, k, identity_columns(n, inc.gamma), "identity on Γ")
    elif what.startswith("incl-schur-"):
        d = inc.region(parts[2], P)
        Q = Balanced(P, k, identity_columns(n, d), f"identity on {parts[2]}")
        rec["extra_patch_dofs"] = int(d.size)
    elif what.startswith("incl-defl-rbm-"):
        Q = Balanced(P, k, extended(k, inc, inc.modes(), inc.region(parts[3], P)),
                     f"rigid modes extended into {parts[3]}")
    else:
        raise SystemExit(f"unknown variant {label!r} (e.g. {ALL_VARIANTS})")
    rec["extra_setup_seconds"] = 0.0 if Q is P else time.perf_counter() - t
    rec["setup_seconds"] = P.setup_seconds + rec["extra_setup_seconds"]
    return Q, rec


def measure(label, Q, op, k, f, pi_d, n_apply, rec):
    from bench_gpu_schwarz import potential

    from warpfibre.solve.pcg import solve_pcg

    rec.update({"variant": label, "info": {k_: str(v) for k_, v in Q.info.items()},
                "coarse_size": 0 if Q.phi is None else int(Q.phi.shape[1]),
                "phi_nnz": 0 if Q.phi is None else int(Q.phi.nnz), "n_patches": len(Q.patches)})
    r = op.asarray(np.random.default_rng(0).standard_normal(op.n))
    z = op.zeros()
    for _ in range(3):  # warm
        Q.apply(r, z)
    rec["apply_seconds"] = median_time(lambda: Q.apply(r, z), n_apply)
    t = time.perf_counter()
    w, info = solve_pcg(op, GAMMA, rtol=RTOL, precond=Q, maxiter=MAXITER)
    rec["solve_seconds"] = time.perf_counter() - t
    rec["iterations"] = info["iterations"]
    rec["per_iteration_ms"] = 1e3 * rec["solve_seconds"] / max(1, info["iterations"])
    rec["pi_gap_rel_abs_pi"] = (potential(k, f, w) - pi_d) / abs(pi_d)
    rec["setup_plus_solve_seconds"] = rec["setup_seconds"] + rec["solve_seconds"]
    return rec


def run_case(name, args, results, write):
    from bench_gpu_schwarz import direct_reference

    from warpfibre.solve.preconditioners import build_preconditioner

    model, rec = build(name, seed=args.seed)
    rec.setdefault("seed", args.seed)
    results.append(rec)
    log(f"[{name}] n_dof={rec['n_dof']} built in {rec['build_seconds']:.1f}s")
    op, k, f = assemble(model)
    _, pi_d = direct_reference(k, f, rec, model.dof_coordinates())
    log(f"[{name}] direct {rec['direct']}")
    inc = Inclusion(model, args.radius)
    rec["inclusion"] = dict(nodes=int(inc.nodes.size), gamma_dofs=int(inc.gamma.size),
                            band_dofs=int(inc.band.size), radius_lc=args.radius)
    log(f"[{name}] inclusion {rec['inclusion']}")
    rec["variants"] = []
    write()
    if args.no_inclusion_ref:  # how many iterations the inclusion costs at all
        try:
            m0, _ = build(name, inclusion=False, seed=args.seed)
            op0, k0, f0 = assemble(m0)
            ref0: dict = {}
            _, pi0 = direct_reference(k0, f0, ref0, m0.dof_coordinates())
            P0 = build_preconditioner(op0, "schwarz", k=k0, coarse="gdsw")
            row = measure("gdsw, no inclusion", P0, op0, k0, f0, pi0, args.n_apply,
                          {"base": "gdsw", "extra_setup_seconds": 0.0, "setup_seconds": P0.setup_seconds,
                           "n_dof": m0.n_dof})
        except Exception as e:
            row = {"variant": "gdsw, no inclusion", "error": f"{type(e).__name__}: {str(e)[:300]}",
                   "traceback": traceback.format_exc()[-800:]}
        rec["variants"].append(row)
        log(f"[{name}] " + json.dumps({k_: v for k_, v in row.items() if k_ not in ("info", "traceback")}, default=str))
        write()
    labels = args.variants.split(",") if args.variants else DEFAULT_VARIANTS[name]
    bases = {}
    def one(label):
        base_kind = "geneo" if label.startswith("geneo") else "gdsw"
        if base_kind not in bases:
            bases[base_kind] = build_preconditioner(op, "schwarz", k=k, coarse=base_kind)
        Q, row = make_variant(label, bases, k, inc)
        return measure(label, Q, op, k, f, pi_d, args.n_apply, row)

    for label in labels:
        label = label.strip()
        record_variant(rec, name, label, lambda: one(label), write, log)


def to_markdown(meta, results) -> str:
    out = [f"CPU: {meta['cpu']}, {meta['threads']} thread(s); rtol {meta['rtol']}; host `schwarz`, default boxes "
           f"(1300 DOF) and overlap (4.5 l_c); inclusion band radius {meta['radius_lc']} l_c; setup = base "
           f"preconditioner + the variant's extra work", ""]
    for r in results:
        if "error" in r:
            out += [f"**{r['case']}**: {r['error']}", ""]
            continue
        d = r.get("direct", {})
        ic = r.get("inclusion", {})
        out.append(f"**{r['case']}** (seed {r.get('seed', 1)}): n_dof {r['n_dof']}, W/l_c {r['W_over_lc']:.0f}, L_i/l_c {r['L_i_over_lc']:.0f}, "
                   f"κ_i/κ {r['kappa_i_over_kappa']:.0e}, μ_i/μ {r['mu_i_over_mu']:.0e}, l_b/l_c {r['lb_over_lc']:g}; "
                   f"inclusion {ic.get('nodes')} nodes, |Γ| {ic.get('gamma_dofs')} DOF, |B| {ic.get('band_dofs')} DOF; "
                   f"direct ({d.get('method', '?')}) factor {fmt(d.get('factor_seconds'))} s + solve "
                   f"{fmt(d.get('solve_seconds'))} s")
        out.append("")
        out.append("| variant | setup s (extra) | n_c | extra patch DOF | apply ms | iters | solve s | setup+solve s | "
                   "Π gap /abs(Π) |")
        out.append("|---|---|---|---|---|---|---|---|---|")
        for v in r.get("variants", []):
            if "error" in v:
                out.append(f"| {v['variant']} | | | | | | | | {v['error'][:140]} |")
                continue
            out.append(
                f"| {v['variant']} | {fmt(v['setup_seconds'])} ({fmt(v['extra_setup_seconds'])}) | {v['coarse_size']} | "
                f"{fmt(v.get('extra_patch_dofs'))} | {fmt(1e3 * v['apply_seconds'])} | {v['iterations']} | "
                f"{fmt(v['solve_seconds'])} | {fmt(v['setup_plus_solve_seconds'])} | {fmt(v['pi_gap_rel_abs_pi'], '.1e')} |")
        out.append("")
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/bench_inclusion_deflation")
    ap.add_argument("--cases", default=CASES, help=f"comma-separated of {list(CASE_PARAMS)}")
    ap.add_argument("--variants", default="", help=f"comma-separated labels (grammar: make_variant; e.g. {ALL_VARIANTS}; default: per case)")
    ap.add_argument("--radius", type=float, default=4.5, help="inclusion band radius in l_c (default: the overlap)")
    ap.add_argument("--seed", type=int, default=1, help="geometry seed (build_case's default: 1)")
    ap.add_argument("--n-apply", type=int, default=20)
    ap.add_argument("--no-inclusion-ref", action=argparse.BooleanOptionalAction, default=True,
                    help="also run gdsw on the same network without the inclusion")
    args = ap.parse_args()
    import warp as wp

    from warpfibre.solve.operator import init_warp

    init_warp()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"cpu": cpu_model(), "threads": os.environ.get("OMP_NUM_THREADS", "unset"), "rtol": RTOL,
            "radius_lc": args.radius, "warp": wp.config.version, "argv": sys.argv[1:]}
    log(f"CPU: {meta['cpu']}, OMP_NUM_THREADS={meta['threads']}")
    run_cases(args.cases, run_case, args, out, "bench_inclusion_deflation", meta, to_markdown, log)


if __name__ == "__main__":
    main()
