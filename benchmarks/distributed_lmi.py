"""Scale of the distributed terminal design (lmi.distributed) on synthetic networks.

Each size runs in its own child process (so that its peak memory is its own): build the
per-area ``Dss`` data, design (local LQR gains, consensus on the tie matrices), certify
globally (sparse LDL'), and report total and per-area times, rounds, peak RSS and the
certificate. ``--centralized`` also runs the centralized block design
(``lmi.design_terminal(structure="block")``) at the same sizes, capped at 12 GB of
address space::

    python -m benchmarks.distributed_lmi --sizes 50 200 1000 [--topology grid] [--json out.json]
    python -m benchmarks.distributed_lmi --scenarios   # vs the centralized block design, scenarios 1-3
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np
import scipy.linalg

from benchmarks.measure import getrusage_peak_mb

__all__ = ["compare_scenarios", "measure_distributed", "measure_centralized"]

MEMORY_CAP = 12 * 1024**3


def dense_check(design) -> dict:
    """The assembled design checked densely (numpy), independently of the sparse certificate:
    lambda_max of the decrease matrix (A+BK)'S(A+BK) - (1-eps)S + Q + K'RK and
    lambda_min(S - (A+BK)'S(A+BK)), both relative to lambda_max(S), and the spectral radius of A+BK."""
    from lmi._distributed_certificate import _assemble

    A, B, K, S, Q, R = (np.asarray(m.toarray() if hasattr(m, "toarray") else m) for m in _assemble(design))
    Acl = A + B @ K
    top = Acl.T @ S @ Acl
    s_max = float(np.linalg.eigvalsh(S)[-1])
    D = top - (1.0 - design.eps) * S + Q + K.T @ R @ K
    return {"dense_decrease_rel": float(np.linalg.eigvalsh(0.5 * (D + D.T))[-1]) / s_max,
            "dense_schur_rel": float(np.linalg.eigvalsh(0.5 * ((S - top) + (S - top).T))[0]) / s_max,
            "dense_spectral_radius": float(np.abs(np.linalg.eigvals(Acl)).max())}


def measure_distributed(M: int, topology: str = "ring_chords", seed: int = 1, max_iterations: int = 150,
                        dense: bool = False) -> dict:
    """Design and certify the distributed terminal ingredients of one synthetic network
    (``dense``: also :func:`dense_check`)."""
    from lmi.distributed import certify_global, design_distributed
    from pnsmpc.mpc.distributed_terminal import area_subsystems
    from pnsmpc.network.synthetic import synthetic_network

    net = synthetic_network(M, topology=topology, seed=seed)
    tic = time.perf_counter()
    subs = area_subsystems(net, np.abs(net.load_profile()).max(axis=0))
    t_data = time.perf_counter() - tic
    tic = time.perf_counter()
    design = design_distributed(subs, max_iterations=max_iterations)
    t_design = time.perf_counter() - tic
    tic = time.perf_counter()
    cert = certify_global(design)
    t_cert = time.perf_counter() - tic
    times = np.array(list(design.area_times.values()))
    cpu = np.array(list(design.area_cpu_times.values()))
    return {"M": M, "topology": topology, "seed": seed, "ties": len(net.ties), "data_time": t_data,
            "design_time": t_design, "area_time_mean": float(times.mean()), "area_time_max": float(times.max()),
            "area_cpu_mean": float(cpu.mean()), "area_cpu_max": float(cpu.max()), "load_average": os.getloadavg()[0],
            "rounds": design.iterations, "gain_weight": design.gain_weight,
            "input_weight": design.input_weight, "certify_time": t_cert,
            "certified": cert.passed,
            "min_pivot_decrease": cert.min_pivot_decrease, "min_pivot_schur": cert.min_pivot_schur,
            "local_min_eig": cert.local_min_eig, "min_eig_S": cert.min_eig_S,
            "network_level": design.network_level, "peak_rss_mb": getrusage_peak_mb(),
            **(dense_check(design) if dense else {})}


def measure_centralized(M: int, topology: str = "ring_chords", seed: int = 1) -> dict:
    """The centralized block design of the same network (for comparison)."""
    import pnsmpc
    from lmi import LmiError
    from pnsmpc.mpc.terminal import design_terminal_ingredients
    from pnsmpc.network.synthetic import synthetic_network

    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP, MEMORY_CAP))
    net = synthetic_network(M, topology=topology, seed=seed)
    model = pnsmpc.discretize(pnsmpc.continuous_model(net), "Dss", net.Ts)
    tic = time.perf_counter()
    try:
        d = design_terminal_ingredients(model.A, model.B, net.Q_matrix(), net.R_matrix(), net.theta_max,
                                        net.u_max, "diag", np.abs(net.load_profile()).max(axis=0))
        ok, why = d.certificate.passed, ""
    except (LmiError, MemoryError) as exc:
        ok, why = False, f"{type(exc).__name__}: {exc}"[:200]
    return {"M": M, "topology": topology, "design_time": time.perf_counter() - tic, "certified": ok,
            "error": why, "peak_rss_mb": getrusage_peak_mb()}


def compare_scenarios() -> list[dict]:
    """Distributed vs centralized block design on the benchmark's scenarios 1-3 (Dss, largest loads as margin)."""
    import pnsmpc
    from pnsmpc.mpc.distributed_terminal import distributed_terminal
    from pnsmpc.mpc.terminal import design_terminal_ingredients

    rows = []
    for k in (1, 2, 3):
        net = pnsmpc.load_scenario(f"scenario{k}")
        margin = np.abs(net.load_profile()).max(axis=0)
        model = pnsmpc.discretize(pnsmpc.continuous_model(net), "Dss", net.Ts)
        tic = time.perf_counter()
        c = design_terminal_ingredients(model.A, model.B, net.Q_matrix(), net.R_matrix(), net.theta_max,
                                        net.u_max, "diag", margin)
        t_c = time.perf_counter() - tic
        tic = time.perf_counter()
        d = distributed_terminal(net, margin)
        t_d = time.perf_counter() - tic
        S_d = scipy.linalg.block_diag(*(d.S[a] for a in net.area_ids))
        rows.append({"scenario": net.name, "central_time": t_c, "distributed_time": t_d,
                     "trace_ratio": float(np.trace(S_d) / np.trace(c.S)),
                     "central_level": c.certificate.max_level, "distributed_level": d.network_level,
                     "central_logvol": _log_volume(c.S, c.certificate.max_level),
                     "distributed_logvol": _log_volume(S_d, d.network_level), "certified": d.certificate.passed})
    return rows


def _log_volume(S: np.ndarray, level: float) -> float:
    """log of the volume of {x'Sx <= level} up to the unit ball's constant."""
    return 0.5 * S.shape[0] * np.log(level) - 0.5 * np.linalg.slogdet(S)[1]


def _child(kind: str, M: int, topology: str, seed: int, max_iterations: int, dense: bool = False) -> dict:
    cmd = [sys.executable, "-m", "benchmarks.distributed_lmi", "--one", kind, str(M),
           "--topology", topology, "--seed", str(seed), "--max-iterations", str(max_iterations)]
    cmd += ["--dense-check"] if dense else []
    out = subprocess.run(cmd, capture_output=True, text=True)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    if out.returncode != 0 or not lines:
        tail = (out.stderr.strip().splitlines() or ["no output"])[-1]
        return {"M": M, "topology": topology, "kind": kind, "certified": False,
                "error": f"child exited {out.returncode}: {tail}"[:300]}
    return json.loads(lines[-1])


def _table(rows: list[dict]) -> str:
    head = ("| M | ties | rounds | gain rung (w, r) | design wall (s) | per area wall mean / max (s) "
            "| per area CPU mean / max (s) | certify (s) | peak RSS (MB) | load avg | certified |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|")
    body = [f"| {r['M']} | {r.get('ties', '')} | {r.get('rounds', '')} | "
            f"{(r['gain_weight'], r['input_weight']) if 'gain_weight' in r else ''} | "
            f"{r.get('design_time', float('nan')):.1f} | "
            f"{r.get('area_time_mean', float('nan')):.3f} / {r.get('area_time_max', float('nan')):.3f} | "
            f"{r.get('area_cpu_mean', float('nan')):.3f} / {r.get('area_cpu_max', float('nan')):.3f} | "
            f"{r.get('certify_time', float('nan')):.2f} | {r.get('peak_rss_mb', float('nan')):.0f} | "
            f"{r.get('load_average', float('nan')):.1f} | "
            f"{r.get('certified')}{(' ' + r['error']) if r.get('error') else ''} |" for r in rows]
    return "\n".join([head, *body])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.distributed_lmi", description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[50, 200, 1000])
    ap.add_argument("--topology", default="ring_chords", choices=["ring_chords", "grid"])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--centralized", action="store_true", help="also run the centralized block design")
    ap.add_argument("--scenarios", action="store_true",
                    help="only compare with the centralized block design on scenarios 1-3")
    ap.add_argument("--max-iterations", type=int, default=150, help="consensus rounds before giving up (default 150, design_distributed's)")
    ap.add_argument("--json", default=None, help="write the rows to this JSON file")
    ap.add_argument("--dense-check", action="store_true",
                    help="also check each design densely (numpy eigenvalues of the assembled matrices)")
    ap.add_argument("--one", nargs=2, metavar=("KIND", "M"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        kind, M = args.one[0], int(args.one[1])
        if kind == "distributed":
            print(json.dumps(measure_distributed(M, args.topology, args.seed, args.max_iterations,
                                                 args.dense_check)))
        else:
            print(json.dumps(measure_centralized(M, args.topology, args.seed)))
        return 0
    if args.scenarios:
        for row in compare_scenarios():
            print(json.dumps(row))
        return 0
    if any(M < 2 for M in args.sizes) or args.max_iterations < 0:
        print("error: --sizes must be integers >= 2 and --max-iterations >= 0", file=sys.stderr)
        return 2
    rows, central = [], []
    for M in args.sizes:
        rows.append(_child("distributed", M, args.topology, args.seed, args.max_iterations, args.dense_check))
        print(json.dumps(rows[-1]), flush=True)
        if args.centralized:
            central.append(_child("centralized", M, args.topology, args.seed, args.max_iterations))
            print(json.dumps(central[-1]), flush=True)
    print(_table(rows))
    if args.json:
        from pnsmpc.io.atomic import write_text_atomic

        write_text_atomic(args.json, json.dumps({"distributed": rows, "centralized": central}, indent=2))
    return 0 if all(r.get("certified") for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
