"""The sparse controller when bounds are active: per-step time, statuses, active bounds.

The scaling study's loops never activate a constraint (the synthetic load steps are small),
so a full QP there is one KKT solve. Here the angle bound of every area is tightened
(``--theta-max``) on the synthetic ring-plus-chords network, and one closed loop (exact
plant, Dss model, MPCzero, N = 15) is driven by :class:`pnsmpc.control.sparse.SparseMpc`
(``"schur"``)::

    python -m benchmarks.sparse_active [--M 100] [--theta-max 0.01 0.005] [--Tsim 40]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from collections.abc import Sequence

import numpy as np

from benchmarks.measure import peak_rss_mb, step_stats

__all__ = ["main", "run_active"]


def run_active(M: int, theta_max: float, Tsim: int, seed: int = 0) -> dict:
    """One closed loop with every |dtheta| <= theta_max; figures per step."""
    from pnsmpc import continuous_model, discretize
    from pnsmpc.control.sparse import SparseMpc
    from pnsmpc.model.plant import make_plant
    from pnsmpc.mpc.problem import mpc_problem
    from pnsmpc.network.synthetic import synthetic_network

    net = synthetic_network(M, "ring_chords", seed=seed, Tsim=Tsim)
    net = dataclasses.replace(net, areas=tuple(dataclasses.replace(a, theta_max=theta_max) for a in net.areas))
    cont = continuous_model(net)
    model = discretize(cont, "Dss", net.Ts)
    t = time.perf_counter()
    ctrl = SparseMpc(mpc_problem(net, model))
    build = time.perf_counter() - t
    plant = make_plant(cont, "exact", net.Ts)
    x, loads = np.zeros(net.n_states), net.load_profile()
    times, statuses, active, iterations, worst_kkt = [], {}, [], [], 0.0
    for k in range(net.Tsim):
        st = ctrl.step(x, loads[k])
        times.append(st.solve_time)
        statuses[st.status] = statuses.get(st.status, 0) + 1
        active.append(int(st.extras.get("active_bounds", 0)))
        iterations.append(int(st.extras.get("iterations", 0)))
        if st.status == "optimal":
            worst_kkt = max(worst_kkt, float(st.extras["kkt"]))
        x = plant.step(x, st.u, loads[k])
    return {"M": M, "theta_max": theta_max, "build_s": build, "step": step_stats(times), "statuses": statuses,
            "steps_with_active_bounds": int(sum(a > 0 for a in active)), "max_active_bounds": max(active),
            "max_iterations": max(iterations), "worst_kkt_optimal": worst_kkt, "peak_rss_mb": peak_rss_mb()}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.sparse_active", description=__doc__.splitlines()[0])
    ap.add_argument("--M", type=int, default=100)
    ap.add_argument("--theta-max", type=float, nargs="+", action="extend", default=None)
    ap.add_argument("--Tsim", type=int, default=40)
    args = ap.parse_args(argv)
    if args.M < 2 or args.Tsim < 10 or any(not v > 0 for v in args.theta_max or [1.0]):
        ap.error("expected --M >= 2, --Tsim >= 10 and --theta-max > 0")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print("| M | theta_max | build [s] | median [ms] | p95 [ms] | max [ms] | statuses | steps with active bounds "
          "| max active | max iterations | worst KKT (optimal) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for th in args.theta_max or [0.01, 0.005]:
        r = run_active(args.M, th, args.Tsim)
        s = r["step"]
        print(f"| {r['M']} | {th:g} | {r['build_s']:.2f} | {1e3 * s['median']:.1f} | {1e3 * s['p95']:.1f} | "
              f"{1e3 * s['max']:.1f} | {r['statuses']} | {r['steps_with_active_bounds']} | {r['max_active_bounds']} "
              f"| {r['max_iterations']} | {r['worst_kkt_optimal']:.1e} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
