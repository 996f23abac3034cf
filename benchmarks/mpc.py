"""Per-step timing of the centralized MPC controllers on one closed loop.

``python -m benchmarks.mpc [--scenario scenario2] [--disc D] [--mpc MPCzero]``

The closed loop is driven by the fast controller; at every step the same (x, load) is
also given to the cvxpy + Clarabel baseline (built once, parameterized), to Opti +
qpOASES through ``to_function`` and to the bare ``casadi.conic`` call of the fast
controller's QP (its solver alone, no Python around it but the call). Inputs are
compared too, so the timing is of equal answers.
"""

from __future__ import annotations

import argparse
import time
import traceback
from collections.abc import Sequence

import numpy as np

from benchmarks.measure import step_stats_us
from pnsmpc.errors import PnsmpcError
from pnsmpc.io.native import native_stdout_silenced
from pnsmpc.mpc.problem import MpcProblem

__all__ = ["CONTROLLERS", "bench_mpc", "bench_variant", "main", "scenario_problem"]

#: the three timed controllers of each variant, in table order
CONTROLLERS = ("controller", "cvxpy_clarabel", "opti_qpoases")


def bench_mpc(problem: MpcProblem, plant_A, plant_B, plant_L, loads: np.ndarray, solver: str = "auto") -> dict:
    """Median/p95/max wall time per step (microseconds) of the controllers on one loop."""
    from pnsmpc.control.centralized import CentralizedMpc
    from pnsmpc.qp.backend import ConicBackend
    from tests.support.cvxpy_reference import ClarabelMpc
    from tests.support.opti_reference import OptiReferenceMpc

    fast = CentralizedMpc(problem, solver=solver)
    bare = ConicBackend(fast.qp, fast.solver_name)
    others = {"cvxpy_clarabel": ClarabelMpc(problem), "opti_qpoases": OptiReferenceMpc(problem, solver="qpoases")}
    times = {"controller": [], "bare_solver": [], **{k: [] for k in others}}
    max_du = {k: 0.0 for k in others}
    x = np.zeros(problem.n)
    for load in loads:
        st = fast.step(x, load)
        times["controller"].append(st.solve_time)
        theta = np.concatenate((x, load))
        t0 = time.perf_counter()
        bare.solve(theta)
        times["bare_solver"].append(time.perf_counter() - t0)
        for name, ctrl in others.items():
            t0 = time.perf_counter()
            other = ctrl.step(x, load)
            times[name].append(time.perf_counter() - t0)
            if other.status == "optimal":
                max_du[name] = max(max_du[name], float(np.abs(other.u - st.u).max()))
        x = plant_A @ x + plant_B @ st.u + plant_L @ load
    out = {name: step_stats_us(t) for name, t in times.items()}
    med = out["controller"]["median_us"]
    out["ratios"] = {f"{name}/controller": out[name]["median_us"] / med for name in times if name != "controller"}
    out["max_input_difference"] = max_du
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
    ap.add_argument("--solver", default="auto")
    args = ap.parse_args(argv)
    pb, A, B, L, loads = scenario_problem(args.scenario, args.disc, args.mpc)
    res = bench_mpc(pb, A, B, L, loads, solver=args.solver)
    print(f"\n{args.scenario} {args.disc}_{args.mpc}, N = {pb.N}, {loads.shape[0]} steps, "
          f"QP solver {res['solver']}; times per step in microseconds")
    print(f"{'':24s}{'median':>10s}{'p95':>10s}{'max':>10s}")
    for name in ("controller", "bare_solver", "cvxpy_clarabel", "opti_qpoases"):
        s = res[name]
        print(f"{name:24s}{s['median_us']:10.1f}{s['p95_us']:10.1f}{s['max_us']:10.1f}")
    for name, r in res["ratios"].items():
        print(f"median ratio {name:30s} {r:8.1f}")
    print("paths:", res["path_counts"], "statuses:", res["status_counts"])
    print("max |u - u_controller|:", {k: f"{v:.1e}" for k, v in res["max_input_difference"].items()})
    return 0
