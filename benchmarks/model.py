"""Model pipeline at large M: read a network file, validate, continuous model, Dss (and D).

Each M runs in a fresh child process (``--child M``) so that its peak RSS is its own::

    python -m benchmarks.model                      # M = 100, 200, 500, 1000
    python -m benchmarks.model --M 100 1000 --D-max 200 --json out.json
    python -m benchmarks.model --blas-threads 1      # children single-threaded BLAS

Per M the child draws ``synthetic_network(M, "ring_chords", seed=0)``, writes it to a
temporary TOML file and then times, in one run each: ``read_network`` (parse and
validate), ``continuous_model`` (one sparse CasADi Jacobian), ``discretize(..., "Dss")``
(one small exponential per area), one step of the sparse exact plant
(``make_plant(..., "exact_sparse")``, median of 5) and, for ``M <= --D-max``,
``discretize(..., "D")`` (the dense whole-network exponential). Peak RSS is the child's ``VmHWM``; the baseline is read
after the imports, before the pipeline. The figures are printed, not asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from benchmarks.measure import peak_rss_mb

DEFAULT_M = (100, 200, 500, 1000)
#: the dense D exponential is timed up to this M by default (O(n^3) time, O(n^2) memory)
DEFAULT_D_MAX = 200


def _timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def run_child(M: int, with_D: bool) -> dict:
    """Time the pipeline for one M in this process; return the figures."""
    from pnsmpc import continuous_model, discretize, read_network, write_network
    from pnsmpc.network.synthetic import synthetic_network

    rss0 = peak_rss_mb()
    net0, t_gen = _timed(synthetic_network, M)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"m{M}.toml"
        write_network(net0, path)
        rss1 = peak_rss_mb()
        net, t_read = _timed(read_network, path)
    cont, t_cont = _timed(continuous_model, net)
    dss, t_dss = _timed(discretize, cont, "Dss", net.Ts)
    rec = {"M": M, "n_states": net.n_states, "n_ties": len(net.ties), "generate_s": t_gen,
           "read_validate_s": t_read, "continuous_s": t_cont, "dss_s": t_dss,
           "pipeline_s": t_read + t_cont + t_dss, "nnz_A_continuous": int(cont.A_sparse.nnz),
           "nnz_A_dss": int(dss.A_sparse.nnz), "rss_after_imports_mb": rss0,
           "rss_before_pipeline_mb": rss1, "peak_rss_pipeline_mb": peak_rss_mb()}
    rec.update(_sparse_plant_figures(cont, net.Ts))
    if with_D:
        _, rec["D_s"] = _timed(discretize, cont, "D", net.Ts)
        rec["peak_rss_with_D_mb"] = peak_rss_mb()
    return rec


def _sparse_plant_figures(cont, Ts: float, n_steps: int = 5) -> dict:
    """Build time and median step time of the sparse exact plant (expm_multiply)."""
    import numpy as np

    from pnsmpc.model.plant import make_plant

    plant, t_build = _timed(make_plant, cont, "exact_sparse", Ts)
    x, u = np.full(cont.n_states, 0.01), np.full(cont.n_areas, 0.01)
    times = [_timed(plant.step, x, u, u)[1] for _ in range(n_steps)]
    return {"sparse_plant_build_s": t_build, "sparse_plant_step_s": float(np.median(times))}


def _spawn(M: int, with_D: bool, blas_threads: int | None) -> dict:
    cmd = [sys.executable, "-m", "benchmarks.model", "--child", str(M)] + (["--with-D"] if with_D else [])
    env = dict(os.environ)
    if blas_threads is not None:
        env["OPENBLAS_NUM_THREADS"] = env["OMP_NUM_THREADS"] = str(blas_threads)
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _print(rec: dict) -> None:
    D = f"  D {rec['D_s']:.2f} s (peak {rec['peak_rss_with_D_mb']:.0f} MB)" if "D_s" in rec else ""
    print(f"M={rec['M']:5d} n={rec['n_states']:5d}  generate {rec['generate_s']:.2f} s  "
          f"read+validate {rec['read_validate_s']:.2f} s  continuous {rec['continuous_s']:.2f} s  "
          f"Dss {rec['dss_s']:.2f} s  pipeline {rec['pipeline_s']:.2f} s  "
          f"peak RSS {rec['peak_rss_pipeline_mb']:.0f} MB (after imports {rec['rss_after_imports_mb']:.0f} MB)"
          f"  nnz(A) {rec['nnz_A_continuous']}/{rec['nnz_A_dss']}  sparse plant step "
          f"{1e3 * rec['sparse_plant_step_s']:.0f} ms{D}", flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line; see the module docstring."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.model", description=__doc__.split("\n\n")[0])
    ap.add_argument("--M", type=int, nargs="+", default=list(DEFAULT_M), help="numbers of areas (>= 2)")
    ap.add_argument("--D-max", type=int, default=DEFAULT_D_MAX, help="time the dense D up to this M")
    ap.add_argument("--blas-threads", type=int, default=None,
                    help="OPENBLAS_NUM_THREADS of the children (default: inherited). On a loaded machine "
                         "OpenBLAS threads can make the per-area 10 x 10 exponentials of Dss far slower")
    ap.add_argument("--json", type=Path, default=None, help="also write the records to this JSON file")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--with-D", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child is not None:
        print(json.dumps(run_child(args.child, args.with_D)))
        return 0
    if any(M < 2 for M in args.M):
        ap.error(f"--M: expected integers >= 2, found {args.M}")
    if args.blas_threads is not None and args.blas_threads < 1:
        ap.error(f"--blas-threads: expected an integer >= 1, found {args.blas_threads}")
    print(f"OPENBLAS_NUM_THREADS={args.blas_threads if args.blas_threads is not None else os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}"
          f", {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}", flush=True)
    records = []
    for M in args.M:
        rec = _spawn(M, M <= args.D_max, args.blas_threads)
        _print(rec)
        records.append(rec)
    if args.json is not None:
        from pnsmpc.io.atomic import write_text_atomic

        write_text_atomic(args.json, json.dumps(records, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
