"""Build time and memory of the condensed controller (:class:`~pnsmpc.control.centralized.CentralizedMpc`).

Target: at M = 100 the condensed controller builds in at most 3 s and 300 MB. Per
case (synthetic network, seed 0, Dss model, MPCzero with the network's defaults) one fresh
child interpreter measures, so that cases do not share the allocator's memory:

* the build ``CentralizedMpc(mpc_problem(net, model))``: wall and CPU time (the problem
  alone separately);
* the resident set size (VmRSS) after the imports, before and after the build, and the peak
  (VmHWM) during the build; *peak increase* = peak - RSS after imports is the figure for
  the 300 MB target;
* the first ``step`` (the load of the last sample, x = 0) after the build: wall time, the peak
  increase up to then (any work deferred by the build shows up here), its status and path;
* then one call of the ``casadi.conic`` plugin at that point (``ctrl.backend.solve``; the
  plugin is built at the first QP solve): wall time and the peak increase with it;

then a second child repeats the build under ``tracemalloc`` (its peak of Python/numpy
allocations; CasADi's own C++ memory is not traced)::

    python -m benchmarks.condensed_build [--M 100] [--topologies ring_chords grid] [--seed 0]

Set ``OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1`` for the documented figures.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from benchmarks import ROOT

__all__ = ["main", "measure", "run_child"]

PREFIX = "PNSMPC_CONDENSED_BUILD "


def _status_mb(key: str) -> float:
    """A ``/proc/self/status`` memory field (VmRSS, VmHWM) in MB; NaN where unavailable."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return float("nan")


def _reset_peak() -> bool:
    """Reset VmHWM to the current RSS (Linux ``clear_refs`` 5); False when not possible."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return True


def measure(M: int, topology: str, seed: int = 0, trace: bool = False) -> dict:
    """Figures of one build in this process (see the module docstring)."""
    import tracemalloc

    import numpy as np

    from pnsmpc import continuous_model, discretize
    from pnsmpc.control.centralized import CentralizedMpc
    from pnsmpc.mpc.problem import mpc_problem
    from pnsmpc.network.synthetic import synthetic_network

    rss_imports = _status_mb("VmRSS")
    peak_reset = _reset_peak()
    net = synthetic_network(M, topology, seed=seed)
    model = discretize(continuous_model(net), "Dss")
    if trace:
        tracemalloc.start()
    t0, c0 = time.perf_counter(), time.process_time()
    pb = mpc_problem(net, model)
    t1, c1 = time.perf_counter(), time.process_time()
    rss_before = _status_mb("VmRSS")
    ctrl = CentralizedMpc(pb)
    t2, c2 = time.perf_counter(), time.process_time()
    out = {"M": M, "topology": topology, "seed": seed, "n": pb.n, "nz": ctrl.qp.nz,
           "rows": ctrl.qp.ng + ctrl.qp.ne, "problem_s": t1 - t0, "problem_cpu_s": c1 - c0,
           "build_s": t2 - t1, "build_cpu_s": c2 - c1, "peak_reset": peak_reset}
    if trace:
        out["tracemalloc_peak_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
        return out
    out.update(rss_imports_mb=rss_imports, rss_before_mb=rss_before, rss_after_mb=_status_mb("VmRSS"),
               peak_build_mb=_status_mb("VmHWM"))
    out["peak_increase_mb"] = out["peak_build_mb"] - rss_imports
    t3 = time.perf_counter()
    st = ctrl.step(np.zeros(pb.n), net.load_profile()[-1])
    out.update(first_step_s=time.perf_counter() - t3, first_status=st.status, first_path=st.path,
               first_u_sha1=hashlib.sha1(np.ascontiguousarray(st.u_plan).tobytes()).hexdigest()[:12],
               peak_step_increase_mb=_status_mb("VmHWM") - rss_imports)
    t4 = time.perf_counter()
    res = ctrl.backend.solve(pb.theta(np.zeros(pb.n), net.load_profile()[-1]))
    out.update(plugin_s=time.perf_counter() - t4, plugin_success=res.success,
               peak_plugin_increase_mb=_status_mb("VmHWM") - rss_imports)
    return out


def run_child(M: int, topology: str, seed: int, trace: bool) -> dict:
    """:func:`measure` in a fresh interpreter (its record, or ``{"error": ...}``)."""
    spec = json.dumps({"M": M, "topology": topology, "seed": seed, "trace": trace})
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    proc = subprocess.run([sys.executable, "-m", "benchmarks.condensed_build", "--child", spec],
                          capture_output=True, text=True, env=env, cwd=ROOT)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(PREFIX)]
    if proc.returncode != 0 or not lines:
        return {"M": M, "topology": topology, "error": f"exit {proc.returncode}: {proc.stderr.strip()[-400:]}"}
    return json.loads(lines[-1][len(PREFIX):])


def _row(r: dict, t: dict) -> str:
    if "error" in r:
        return f"| {r['M']} {r['topology']} | error: {r['error']} |"
    trace = f"{t['tracemalloc_peak_mb']:.0f}" if "tracemalloc_peak_mb" in t else t.get("error", "?")
    return (f"| {r['M']} {r['topology']} | {r['nz']} x {r['rows']} | {r['build_s']:.2f} | {r['build_cpu_s']:.2f} "
            f"| {r['rss_imports_mb']:.0f} | {r['rss_before_mb']:.0f} | {r['rss_after_mb']:.0f} "
            f"| {r['peak_build_mb']:.0f} | **{r['peak_increase_mb']:.0f}** | {trace} | {r['first_step_s']:.2f} "
            f"| {r['peak_step_increase_mb']:.0f} | {r['first_status']}/{r['first_path']} | {r['first_u_sha1']} "
            f"| {r['plugin_s']:.2f} | {r['peak_plugin_increase_mb']:.0f} | {r['plugin_success']} |")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.condensed_build",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--M", type=int, nargs="+", default=[100])
    ap.add_argument("--topologies", nargs="+", default=["ring_chords", "grid"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        spec = json.loads(args.child)
        print(PREFIX + json.dumps(measure(spec["M"], spec["topology"], spec["seed"], spec["trace"])), flush=True)
        return 0
    if any(m < 2 for m in args.M):
        ap.error(f"--M: expected sizes >= 2, found {args.M}")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    print("| case | QP nz x rows | build wall [s] | build CPU [s] | RSS imports [MB] | RSS before [MB] "
          "| RSS after [MB] | peak [MB] | peak increase [MB] | tracemalloc peak [MB] | first step [s] "
          "| peak increase with step [MB] | first step | u_plan sha1 | plugin build + solve [s] "
          "| peak increase with plugin [MB] | plugin success |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for M in args.M:
        for topo in args.topologies:
            r = run_child(M, topo, args.seed, trace=False)
            t = run_child(M, topo, args.seed, trace=True)
            print(_row(r, t), flush=True)
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
