"""Diagnostic: is the decomposed problem of :mod:`lmi.distributed` feasible at all for given local gains?

Solves every area's LMI (2) JOINTLY (one centralized Clarabel problem over all S_i and all tie
matrices Z_e, min sum tr S_i, margin ``--delta``): what the consensus tries to reach. A
diagnostic only (the design never does this). If Clarabel says infeasible, its Farkas
certificate z (z in the dual cone, A'z ~ 0, b'z < 0) is checked and printed, with the 1-norm
any feasible point would need (-b'z / max|A'z|): no consensus tuning can then certify those
gains. ``--hops`` restricts to the areas within that many ties of
``--center`` (the ties to the rest stay free: a relaxation, so infeasible there means infeasible
for the whole network)::

    python -m benchmarks.diag_distributed_lmi --M 1000 --weights 1 0.1
    python -m benchmarks.diag_distributed_lmi --M 1000 --center 437 --hops 3 --weights 1 0.1
    python -m benchmarks.diag_distributed_lmi --M 1000 --topology grid --weights 0.1 --input-weight 0.1
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import clarabel
import numpy as np
import scipy.sparse as sp

__all__ = ["joint_feasibility", "neighbourhood"]


def _view_map(key: tuple, label, p_first: int, size: int) -> np.ndarray:
    """coeffs(Z) -> coeffs(view(Z)) at end ``label`` (a linear map)."""
    from lmi._distributed_local import coeffs, sym_basis, view

    return np.column_stack([coeffs(view(E, key, label, p_first)) for E in sym_basis(size)])


def _svec_matrix(z: np.ndarray, n: int) -> np.ndarray:
    out, k = np.zeros((n, n)), 0
    for j in range(n):
        for i in range(j + 1):
            out[i, j] = out[j, i] = z[k] if i == j else z[k] / np.sqrt(2.0)
            k += 1
    return out


def neighbourhood(nbrs: dict, center, hops: int) -> set:
    """The labels within ``hops`` ties of ``center`` (``nbrs``: label -> neighbour labels)."""
    keep = {center}
    for _ in range(hops):
        keep |= {j for a in keep for j in nbrs[a]}
    return keep


def joint_feasibility(locs: dict, areas: list, delta: float) -> dict:
    """Solve the LMIs (2) of ``areas`` jointly; status, objective and the checked Farkas certificate."""
    from lmi._distributed_local import S_FLOOR, _svec, sym_basis

    ties = sorted({k for a in areas for k in locs[a].keys}, key=repr)
    off, s_at, z_at = 0, {}, {}
    for a in areas:
        s_at[a] = off
        off += locs[a].n * (locs[a].n + 1) // 2
    for k in ties:
        size = next(sz for a in areas for kk, sz in zip(locs[a].keys, locs[a].sizes) if kk == k)
        z_at[k] = (off, size)
        off += size * (size + 1) // 2
    rows, b, cones, q = [], [], [], np.zeros(off)
    for a in areas:
        loc, n, N = locs[a], locs[a].n, locs[a].N
        TN, Tn = _svec(N), _svec(n)
        ks = n * (n + 1) // 2
        block = sp.lil_matrix((N * (N + 1) // 2, off))
        block[:, s_at[a]:s_at[a] + ks] = TN @ loc.Fmap
        g = 0
        for k, pf, size in zip(loc.keys, loc.p_first, loc.sizes):
            nk = size * (size + 1) // 2
            block[:, z_at[k][0]:z_at[k][0] + nk] = -(TN @ loc.Gmap[:, g:g + nk] @ _view_map(k, a, pf, size))
            g += nk
        rows.append(block.tocsr())
        b.append(TN @ (-loc.c0 - delta * np.eye(N).ravel(order="F")))
        floor = sp.lil_matrix((ks, off))
        floor[:, s_at[a]:s_at[a] + ks] = -(Tn @ np.column_stack([E.ravel(order="F") for E in sym_basis(n)]))
        rows.append(floor.tocsr())
        b.append(Tn @ (-S_FLOOR * np.eye(n)).ravel(order="F"))
        cones += [clarabel.PSDTriangleConeT(N), clarabel.PSDTriangleConeT(n)]
        q[s_at[a]:s_at[a] + ks] = [1.0 if i == j else 0.0 for i, j in zip(*np.triu_indices(n))]
    A, bb = sp.vstack(rows).tocsc(), np.concatenate(b)
    settings = clarabel.DefaultSettings()
    settings.verbose, settings.max_iter = False, 500
    tic = time.process_time()
    sol = clarabel.DefaultSolver(sp.csc_matrix((off, off)), q, A, bb, cones, settings).solve()
    out = {"areas": len(areas), "ties": len(ties), "status": str(sol.status), "objective": sol.obj_val,
           "cpu_s": time.process_time() - tic}
    if "Infeasible" in out["status"]:
        z, o, worst = np.asarray(sol.z), 0, np.inf
        for a in areas:  # z must lie in the (self-dual) PSD cones
            for n in (locs[a].N, locs[a].n):
                m = n * (n + 1) // 2
                zz = z[o:o + m]
                worst = min(worst, np.linalg.eigvalsh(_svec_matrix(zz, n))[0] / max(np.abs(zz).max(), 1e-300))
                o += m
        bz, atz = float(bb @ z), float(np.abs(A.T @ z).max())
        # a feasible x gives 0 <= z'(b - Ax), so b'z >= (A'z)'x >= -|A'z|_inf |x|_1
        out.update(farkas_b_z=bz, farkas_At_z=atz, farkas_scale=float(abs(A).max() * np.abs(z).max()),
                   farkas_min_rel_eig=float(worst), feasible_needs_norm1_at_least=-bz / atz if atz > 0 else np.inf)
    return out


def main(argv: list[str] | None = None) -> int:
    from lmi._distributed_local import local_lmi, local_lqr, tie_keys, validated
    from lmi.distributed import DEFAULT_EPS, _scale_of
    from pnsmpc.mpc.distributed_terminal import area_subsystems
    from pnsmpc.network.synthetic import synthetic_network

    ap = argparse.ArgumentParser(prog="python -m benchmarks.diag_distributed_lmi", description=__doc__.splitlines()[0])
    ap.add_argument("--M", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--topology", default="ring_chords", choices=["ring_chords", "grid"])
    ap.add_argument("--weights", type=float, nargs="+", default=[1.0, 0.1],
                    help="gain weights w of the non-output states (the w of lmi's GAIN_LADDER rungs)")
    ap.add_argument("--input-weight", type=float, default=1.0, help="the r of the rungs: R scaled by it")
    ap.add_argument("--delta", type=float, default=1e-7, help="margin of (2), normalized units")
    ap.add_argument("--center", type=int, default=None, help="restrict to the areas near this area id")
    ap.add_argument("--hops", type=int, default=2)
    args = ap.parse_args(argv)
    net = synthetic_network(args.M, topology=args.topology, seed=args.seed)
    subs, nbrs = validated(area_subsystems(net, np.abs(net.load_profile()).max(axis=0)))
    areas = list(subs)
    if args.center is not None:
        keep = neighbourhood(nbrs, args.center, args.hops)
        areas = [a for a in subs if a in keep]
    scale, keys = _scale_of(subs), tie_keys(tuple(subs), nbrs)
    for w in args.weights:
        locs = {a: local_lmi(a, subs, nbrs, keys, local_lqr(a, subs[a], scale, w, args.input_weight), DEFAULT_EPS,
                             scale) for a in areas}
        print(json.dumps({"M": args.M, "gain_weight": w, "input_weight": args.input_weight, "delta": args.delta,
                          **joint_feasibility(locs, areas, args.delta)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
