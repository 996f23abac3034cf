"""Per-step timing of the centralized MPC controllers on one closed loop.

``python -m benchmarks.mpc [--scenario scenario2] [--disc D] [--mpc MPCzero]``

The closed loop is driven by the fast controller; at every step the same (x, load) is
also given to

* the *floor* of any explicit-law step of that size: ``theta = (x, load)``,
  ``z = K theta + k`` and the feasibility check ``min(G theta + g) >= 0`` with numpy, K, k,
  G, g the controller's current law (z and the slacks of all rows);
* the bare DAQP call on the controller's QP (``casadi.conic``, no Python around it but the
  call);
* the cvxpy + Clarabel baseline (built once, parameterized) and Opti + qpOASES through
  ``to_function`` (``tests/support``).

Inputs are compared too, so the timing is of equal answers; the ratios are of medians in
this one run. Run as a command it sets ``OPENBLAS_NUM_THREADS=1`` unless already set (the
matrices are small; BLAS threads only add noise).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from collections.abc import Sequence  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks.measure import step_stats_us  # noqa: E402
from pnsmpc.errors import PnsmpcError  # noqa: E402
from pnsmpc.io.native import native_stdout_silenced  # noqa: E402
from pnsmpc.mpc.problem import MpcProblem  # noqa: E402

__all__ = ["CONTROLLERS", "bench_mpc", "bench_variant", "main", "scenario_problem"]

#: the three timed controllers of each variant, in table order
CONTROLLERS = ("controller", "cvxpy_clarabel", "opti_qpoases")


def _floor(ctrl):
    """The floor step of the controller's current law (module docstring): (x, load) -> ok."""
    law = ctrl.map.recent_laws(1)[0]
    nz, c0, r = ctrl.qp.nz, ctrl.qp.nz + ctrl.qp.ne, ctrl.qp.rows.count
    K, k = law.Pc[:nz, :-1].copy(), law.Pc[:nz, -1].copy()
    G, g = law.Pc[c0:c0 + r, :-1].copy(), law.Pc[c0:c0 + r, -1].copy()

    def step(x, load):
        theta = np.concatenate((x, load))
        z = K @ theta + k
        return (G @ theta + g).min() >= 0.0, z

    return step


def bench_mpc(problem: MpcProblem, plant_A, plant_B, plant_L, loads: np.ndarray) -> dict:
    """Median/p95/max wall time per step (microseconds) of the floor, the controller, bare
    DAQP, cvxpy + Clarabel and Opti on one loop, and the ratios of the medians."""
    from benchmarks.solvers import condensed_conic
    from pnsmpc.control.centralized import CentralizedMpc
    from tests.support.cvxpy_reference import ClarabelMpc
    from tests.support.opti_reference import OptiReferenceMpc

    fast = CentralizedMpc(problem)
    _, bare = condensed_conic(fast.qp, "daqp")
    others = {"cvxpy_clarabel": ClarabelMpc(problem), "opti_qpoases": OptiReferenceMpc(problem, solver="qpoases")}
    times = {"floor": [], "controller": [], "bare_daqp": [], **{k: [] for k in others}}
    max_du = {k: 0.0 for k in others}
    floor_z = 0.0
    x = np.zeros(problem.n)
    for load in loads:
        floor = _floor(fast)  # the law of the last step (the one this step will most likely use)
        t0 = time.perf_counter()
        _, z_floor = floor(x, load)
        times["floor"].append(time.perf_counter() - t0)
        st = fast.step(x, load)
        times["controller"].append(st.solve_time)
        if st.path == "active_set_map":
            floor_z = max(floor_z, float(np.abs(z_floor[:problem.m] - st.u).max()))
        theta = np.concatenate((x, load))
        t0 = time.perf_counter()
        bare(theta)
        times["bare_daqp"].append(time.perf_counter() - t0)
        for name, ctrl in others.items():
            t0 = time.perf_counter()
            other = ctrl.step(x, load)
            times[name].append(time.perf_counter() - t0)
            if other.status == "optimal":
                max_du[name] = max(max_du[name], float(np.abs(other.u - st.u).max()))
        x = plant_A @ x + plant_B @ st.u + plant_L @ load
    out = {name: step_stats_us(t) for name, t in times.items()}
    med = out["controller"]["median_us"]
    out["ratios"] = {"controller/floor": med / out["floor"]["median_us"],
                     **{f"{name}/controller": out[name]["median_us"] / med
                        for name in ("bare_daqp", *others)}}
    out["max_input_difference"] = {"floor (same law)": floor_z, **max_du}
    out["path_counts"] = {k: v for k, v in fast.path_counts.items() if v}
    out["status_counts"] = dict(fast.status_counts)
    out["solver"] = fast.solver_name
    return out


def scenario_problem(scenario: str, disc: str, mpc: str):
    """MPC problem, plant (exact D) and load profile of a built-in scenario.

    The terminal S of MPCfull/MPCdiag is the sweep's design
    (:func:`pnsmpc.mpc.terminal.terminal_design`).
    """
    from pnsmpc import continuous_model, discretize, load_scenario
    from pnsmpc.mpc.problem import mpc_problem
    from pnsmpc.mpc.terminal import terminal_design

    net = load_scenario(scenario)
    cont = continuous_model(net)
    model, plant = discretize(cont, disc, net.Ts), discretize(cont, "D", net.Ts)
    design = terminal_design(net, model, mpc.removeprefix("MPC"))
    pb = mpc_problem(net, model) if design is None else mpc_problem(net, model, design.S, design.level)
    return pb, plant.A, plant.B, plant.L, net.load_profile()


def bench_variant(net, model, plant, terminal: str, design, steps: int | None) -> dict:
    """One record of section 1: :func:`bench_mpc` on ``net`` with terminal zero/full/diag."""
    from pnsmpc.mpc.problem import mpc_problem

    rec: dict = {"scenario": net.name, "discretization": model.scheme, "mpc": f"MPC{terminal}"}
    if terminal != "zero":
        if design is None:
            rec["error"] = "no terminal S: the LMI design of this run failed (see the LMI section)"
            return rec
        rec["S_source"] = "lmi design (this run)"
    pb = mpc_problem(net, model) if terminal == "zero" else mpc_problem(net, model, design.S, design.level)
    loads = net.load_profile() if steps is None else net.load_profile()[:steps]
    t = time.perf_counter()
    try:
        with native_stdout_silenced():
            res = bench_mpc(pb, plant.A, plant.B, plant.L, loads)
    except (PnsmpcError, ArithmeticError, LookupError, RuntimeError, ValueError) as exc:  # recorded; the run goes on
        rec["error"] = f"{type(exc).__name__}: {exc}"[:400]
        rec["traceback"] = traceback.format_exc(limit=3)[-800:]
        return rec
    rec["wall_time"] = time.perf_counter() - t
    rec["steps"] = int(loads.shape[0])
    rec.update(res)
    return rec


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.mpc", description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="scenario2", choices=["scenario1", "scenario2", "scenario3"])
    ap.add_argument("--disc", default="D", choices=["D", "Dss"])
    ap.add_argument("--mpc", default="MPCzero", choices=["MPCzero", "MPCfull", "MPCdiag"])
    args = ap.parse_args(argv)
    pb, A, B, L, loads = scenario_problem(args.scenario, args.disc, args.mpc)
    with native_stdout_silenced():
        res = bench_mpc(pb, A, B, L, loads)
    print(f"{args.scenario} {args.disc}_{args.mpc}, N = {pb.N}, {loads.shape[0]} steps, QP solver {res['solver']}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, load average "
          f"{os.getloadavg()[0]:.1f}; times per step in microseconds")
    print(f"{'':24s}{'median':>10s}{'p95':>10s}{'max':>10s}")
    for name in ("floor", "controller", "bare_daqp", "cvxpy_clarabel", "opti_qpoases"):
        s = res[name]
        print(f"{name:24s}{s['median_us']:10.1f}{s['p95_us']:10.1f}{s['max_us']:10.1f}")
    for name, r in res["ratios"].items():
        print(f"median ratio {name:30s} {r:8.1f}")
    print("paths:", res["path_counts"], "statuses:", res["status_counts"])
    print("max |u - u_controller|:", {k: f"{v:.1e}" for k, v in res["max_input_difference"].items()})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
