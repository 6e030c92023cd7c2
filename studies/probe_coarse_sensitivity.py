"""Which part of the device Schwarz makes PCG's iteration count jump at κ_i/κ = 1e13? (a probe, not a test)

    python studies/probe_coarse_sensitivity.py [--rtol 1e-10] [--out DIR]

Case: the hard case ``incl_mu1e6_k1e13`` of tests/solve/test_hard_cases.py
(300 Voronoi seeds, l_b/l_c = 1e-3, μ_i/μ = 1e6, κ_i/κ = 1e13) with small
boxes (target 80 DOF, overlap 2 l_c: 270 GDSW coarse vectors), where the
diagonally scaled K_c has cond ≈ 2e10. ``schwarz_device`` is built twice,
with its factorisations by host LAPACK (``factor_on="host"``) and by the
Warp kernels (``factor_on="device"``; the harmonic extension, patch factors
and coarse inverse then all come from the device kernels). The two differ
only by rounding (Φ by 5e-13 relative), yet PCG needed 128 vs 205
iterations on this machine's CPU backend. The probe swaps the parts
between the two — patch factors, Φ, K_c⁻¹ — and solves with each hybrid, so
the jump can be pinned on one part or shown to need several. Every run
checks Π against the direct referee. Prints a table; with ``--out`` writes
probe_coarse_sensitivity.json there.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "solve"))
from test_hard_cases import GAMMA, case, potential, reference  # noqa: E402

from _bench import cpu_model  # noqa: E402

PHI = ("phi", "phi_ptr", "phi_col", "phi_val", "phit_ptr", "phit_col", "phit_val")


def hybrid(base, patches_from=None, phi_from=None, coarse_from=None):
    """A shallow copy of ``base`` with its patch factors, Φ and/or dense K_c⁻¹ taken from other builds."""
    out = copy.copy(base)
    if patches_from is not None:
        out.chunks = patches_from.chunks
    if phi_from is not None:
        for a in PHI:
            setattr(out, a, getattr(phi_from, a))
    if coarse_from is not None:
        out.set_coarse_inverse(coarse_from.kc, coarse_from.cinv_host)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rtol", type=float, default=1e-10)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()

    import warp as wp

    wp.config.quiet = True
    from warpfibre.solve.pcg import solve_pcg
    from warpfibre.solve.preconditioners import build_preconditioner

    model = case("incl_mu1e6_k1e13")
    op, k, f, _, pi_ref = reference(model)
    small = dict(target_dofs=80, overlap=2.0)
    H, D = (build_preconditioner(op, "schwarz_device", k=k, factor_on=fo, **small) for fo in ("host", "device"))
    # H's coarse inverse by LAPACK of the device's own K_c (the Φ of D), to separate Φ from the inversion
    D_lapack = copy.copy(D)
    D_lapack.coarse_form, D_lapack.factor_on = "dense", "host"
    D_lapack.set_coarse_matrix(D.kc)
    runs = [
        ("host: patches, Φ, K_c⁻¹ all by LAPACK / sparse LU", H),
        ("device: patches, Φ, K_c⁻¹ all by Warp kernels", D),
        ("host, with the device patch factors", hybrid(H, patches_from=D)),
        ("host, with the device Φ and K_c⁻¹", hybrid(H, phi_from=D, coarse_from=D)),
        ("host, with the device Φ and LAPACK's inverse of the device K_c", hybrid(H, phi_from=D, coarse_from=D_lapack)),
        ("device, with the host patch factors", hybrid(D, patches_from=H)),
        ("device, with the host Φ and K_c⁻¹", hybrid(D, phi_from=H, coarse_from=H)),
        ("device, with LAPACK's inverse of its own K_c", hybrid(D, coarse_from=D_lapack)),
    ]
    rows = []
    for label, P in runs:
        w, info = solve_pcg(op, GAMMA, rtol=args.rtol, precond=P)
        rows.append({"run": label, "iterations": int(info["iterations"]),
                     "pi_gap_rel": (potential(k, f, w) - pi_ref) / abs(pi_ref)})
        print(f"{label:70s} {rows[-1]['iterations']:5d} iterations  ΔΠ/|Π| = {rows[-1]['pi_gap_rel']:.1e}", flush=True)
    phi_diff = float(np.abs(H.phi.toarray() - D.phi.toarray()).max() / np.abs(H.phi.toarray()).max())
    c_diff = float(np.abs(D.cinv_host - H.cinv_host).max() / np.abs(H.cinv_host).max())
    print(f"n_DOF {model.n_dof}, n_c {H.nc}; Φ differs by {phi_diff:.1e}, K_c⁻¹ by {c_diff:.1e} (max, relative)")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        meta = {"device": cpu_model(), "rtol": args.rtol, "n_dof": model.n_dof, "n_c": H.nc,
                "phi_rel_diff": phi_diff, "cinv_rel_diff": c_diff}
        (args.out / "probe_coarse_sensitivity.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
