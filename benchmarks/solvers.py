"""Which QP plugin should the controller call when the active set changes? Measure it.

On the benchmark itself the active-set map answers every step (the QP solver never runs),
so this script stresses the controller: scenario 2 with the load steps doubled and
``theta_max`` = 0.004, which makes angle and input constraints active and a few steps
infeasible. For each plugin it reports, on the same closed loop:

* the controller's path and status counts and eta (identical across plugins when exact);
* the bare time of one ``casadi.conic`` solve at the states where the active set
  changed: warm (the same instance, hot-started from the previous solve) and cold (the
  first solve of a fresh instance, built untimed just before: no working set, no warm
  start, whatever the plugin keeps inside).

Run: ``python -m benchmarks.solvers``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Sequence

import numpy as np

__all__ = ["PLUGINS", "bench_solvers", "main", "stressed_scenario2"]

PLUGINS = ("daqp", "qpoases", "hpipm", "proxqp", "osqp")


def stressed_scenario2():
    """Scenario 2 with doubled load steps and |dtheta| <= 0.004."""
    from pnsmpc import load_scenario

    net = load_scenario(2)
    return dataclasses.replace(
        net, load_steps=tuple(dataclasses.replace(s, level=2.0 * s.level) for s in net.load_steps),
        areas=tuple(dataclasses.replace(a, theta_max=0.004) for a in net.areas))


def _timed_solve(backend, theta) -> float:
    t0 = time.perf_counter()
    backend.solve(theta)
    return time.perf_counter() - t0


def bench_solvers(repeats: int = 20) -> list[dict]:
    """Closed loop per plugin plus bare solve times (warm and fresh-instance cold) at the active-set changes."""
    from pnsmpc import make_controller, simulate_closed_loop
    from pnsmpc.qp.backend import ConicBackend

    net = stressed_scenario2()
    rows = []
    for name in PLUGINS:
        ctrl = make_controller(net, "D", "zero", solver=name)
        res = simulate_closed_loop(net, ctrl)
        thetas = [np.concatenate([res.x[k], res.load[k]]) for k, p in enumerate(res.path) if p == "qp"]
        warm_backend = ConicBackend(ctrl.qp, name)
        warm, cold = [], []
        for _ in range(repeats):
            for theta in thetas:
                warm.append(_timed_solve(warm_backend, theta))  # hot-started from the previous theta
                cold.append(_timed_solve(ConicBackend(ctrl.qp, name), theta))  # a fresh instance
        rows.append({"solver": name, "eta": res.eta, "qp_steps": len(thetas),
                     "paths": {k: v for k, v in ctrl.path_counts.items() if v},
                     "statuses": dict(ctrl.status_counts),
                     "hot_median_ms": 1e3 * float(np.median(warm)), "cold_median_ms": 1e3 * float(np.median(cold)),
                     "cold": "first solve of a fresh casadi.conic instance"})
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    argparse.ArgumentParser(prog="python -m benchmarks.solvers", description="QP plugins on the stressed scenario 2, timed.").parse_args(argv)
    rows = bench_solvers()
    print("| solver | eta | steps on qp | statuses | bare solve, warm (ms) | bare solve, cold: fresh instance (ms) |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['solver']} | {r['eta']:.12f} | {r['qp_steps']} | {r['statuses']} | "
              f"{r['hot_median_ms']:.3f} | {r['cold_median_ms']:.3f} |")
    return 0
