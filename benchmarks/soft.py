"""Cost of a controller step that needs the soft re-solve, along a perturbed trajectory.

Scenario 2 (D, MPCzero, the network's [mpc]) runs its closed loop; at every sample, after
the sample's own step, the same controller (warm caches, as in operation) is also asked two
perturbed questions whose P^N is infeasible:

* ``state``: the sample's state with area (k mod M)'s angle deviation moved to 0.5 rad
  (beyond what the bounded inputs can bring back within the bound 0.1 in N steps);
* ``load``: the sample's load with area (k mod M)'s load at 1.2 u_max (an infeasible
  equilibrium: status ``infeasible_load``).

With ``--every-area`` each sample asks these two questions for every area (M times as many).

Each is answered by the soft re-solve (path ``soft_qp``: DAQP's own soft rows in C,
KKT-verified on the soft QP). The fallback (Clarabel on the same soft problem in sparse
form, :class:`pnsmpc.qp.soft.SparseSoftQp`) is timed on the same questions, and its inputs
are compared with the controller's (independent solutions of the same soft problem).

The controller builds its QP plugin and its soft re-solve at construction (scenario 2 is
small, :class:`pnsmpc.control.centralized.CentralizedMpc`), so no question pays a one-time
build. Run: ``python -m benchmarks.soft [--samples K] [--every-area]``. It prints median / p95 / max step
times in ms: wall (``ControlStep.solve_time``) and the process's CPU time of the step (all
threads; with ``OPENBLAS_NUM_THREADS=1`` the solver's own cost on a loaded machine).
Timings depend on the machine's load; say which when quoting them.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from pnsmpc import continuous_model, discretize, load_scenario
from pnsmpc.control.centralized import CentralizedMpc
from pnsmpc.mpc.problem import MpcProblem

__all__ = ["main", "perturbed_steps"]


def _controller() -> tuple[CentralizedMpc, object, object]:
    net = load_scenario(2)
    model = discretize(continuous_model(net), "D", net.Ts)
    pb = MpcProblem.for_power_network(model.A, model.B, model.L, theta_max=net.theta_max,
                                      u_max=net.u_max, N=net.mpc.N, q_diag=net.mpc.Q, r=net.mpc.R)
    return CentralizedMpc(pb), net, model


def perturbed_steps(samples: int, every_area: bool = False) -> dict[str, dict[str, list]]:
    """Times [s], statuses, paths and inputs of the perturbed steps, by kind, and the time and
    input of the Clarabel fallback on the same question; the first ``samples`` samples of the
    load profile, the area k mod M at sample k or (``every_area``) each area."""
    ctrl, net, model = _controller()
    soft = ctrl._soft_qp()
    loads = net.load_profile()[:samples]
    M = net.n_areas
    out = {kind: {"time": [], "cpu": [], "status": [], "u": [], "soft_verified": [], "soft_path": [],
                  "fallback_time": [], "fallback_u": []} for kind in ("state", "load")}
    x = np.zeros(model.A.shape[0])
    for k, load in enumerate(loads):
        u = ctrl.step(x, load).u  # the sample's own step
        for kind, (xq, lq) in _questions(x, load, range(M) if every_area else [k % M], net.u_max):
            cpu = time.process_time()
            st = ctrl.step(xq, lq)
            rec = out[kind]
            rec["cpu"].append(time.process_time() - cpu)
            rec["time"].append(st.solve_time)
            rec["status"].append(st.status if st.path == "soft_qp" else f"{st.status} ({st.path})")
            rec["u"].append(st.u)
            rec["soft_verified"].append(bool(st.extras.get("soft_verified", False)))
            rec["soft_path"].append(st.extras.get("soft_path"))
            theta = ctrl.problem.theta(xq, lq)
            t0 = time.perf_counter()
            ip = soft.fallback(theta)
            rec["fallback_time"].append(time.perf_counter() - t0)
            rec["fallback_u"].append(ip.z[:ctrl.problem.m] if ip.found else np.full(ctrl.problem.m, np.nan))
        x = model.A @ x + model.B @ u + model.L @ load
    return out


def _questions(x: np.ndarray, load: np.ndarray, areas, u_max: np.ndarray):
    """(kind, (state, load)) of the perturbed questions for ``areas`` (module docstring)."""
    for a in areas:
        xs, ls = x.copy(), load.copy()
        xs[4 * a] = 0.5
        ls[a] = 1.2 * u_max[a]
        yield "state", (xs, load)
        yield "load", (x, ls)


def _line(name: str, times: list[float]) -> str:
    t = np.asarray(times) * 1e3
    return (f"{name:24s} n={t.size:4d}  median {np.median(t):7.2f} ms  p95 {np.percentile(t, 95):7.2f} ms"
            f"  max {t.max():7.2f} ms")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=100,
                        help="closed-loop samples, at most the load profile's (default 100)")
    parser.add_argument("--every-area", action="store_true", help="perturb every area at every sample")
    args = parser.parse_args(argv)
    profile = load_scenario(2).load_profile().shape[0]
    if not 1 <= args.samples <= profile:
        print(f"bench_soft: --samples: expected an integer in [1, {profile}] (scenario 2's load profile), "
              f"found {args.samples}", file=sys.stderr)
        return 2
    res = perturbed_steps(args.samples, args.every_area)
    for kind in ("state", "load"):
        rec = res[kind]
        counts = {s: rec["status"].count(s) for s in sorted(set(rec["status"]))}
        paths = {p: rec["soft_path"].count(p) for p in sorted(set(map(str, rec["soft_path"])))}
        print(_line(f"{kind} wall", rec["time"]), counts, paths,
              f"verified {sum(rec['soft_verified'])}/{len(rec['soft_verified'])}")
        print(_line(f"{kind} cpu", rec["cpu"]))
        print(_line(f"{kind} fallback (Clarabel)", rec["fallback_time"]))
        print(f"{kind}: max |u - u_Clarabel| = {np.nanmax(np.abs(np.array(rec['u']) - rec['fallback_u'])):.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
