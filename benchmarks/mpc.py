"""Per-step timing of the centralized MPC controllers on the states of one closed loop.

``python -m benchmarks.mpc [--scenario scenario2] [--disc D] [--mpc MPCzero] [--passes 3]``

The closed loop is run once by the fast controller; its (x, load) at every step are the
*questions*. Each method then answers all the questions in a pass of its own (the methods
take turns, ``--passes`` rounds), so one method's work does not flush another's caches:

* the *floor* of any explicit-law step of that size: ``theta = (x, load)``,
  ``z = K theta + k`` and the feasibility check ``min(G theta + g) >= 0`` with numpy, K, k,
  G, g the law the controller used at that step (z and the slacks of all rows);
* the controller itself (reset before each pass: it meets the questions in the loop's
  order, so its cache and paths are those of the loop);
* the bare DAQP call on the controller's QP (``casadi.conic``, no Python around it but the
  call);
* the cvxpy + Clarabel baseline (built once, parameterized) and Opti + qpOASES through
  ``to_function`` (``tests/support``).

A step's time is its fastest over the passes (the machine is shared); the table gives the
median, p95 and max over the steps and the ratios of the medians, all from this one run.
Inputs are compared too, so the timing is of equal answers. Run as a command it sets
``OPENBLAS_NUM_THREADS=1`` unless already set (the matrices are small; BLAS threads only
add noise).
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


def _floor_law(ctrl) -> tuple[np.ndarray, ...]:
    """K, k, G, g of the law the controller used last (module docstring)."""
    law = ctrl.map.recent_laws(1)[0]
    nz, c0, r = ctrl.qp.nz, ctrl.qp.nz + ctrl.qp.ne, ctrl.qp.rows.count
    return (law.Pc[:nz, :-1].copy(), law.Pc[:nz, -1].copy(), law.Pc[c0:c0 + r, :-1].copy(),
            law.Pc[c0:c0 + r, -1].copy())


def _floor_step(law, x, load) -> tuple[bool, np.ndarray]:
    K, k, G, g = law
    theta = np.concatenate((x, load))
    z = K @ theta + k
    return (G @ theta + g).min() >= 0.0, z


def _timed(answer, questions) -> tuple[list[float], list]:
    """Wall time of ``answer(i, x, load)`` on every question, and its answers."""
    times, out = [], []
    for i, (x, load) in enumerate(questions):
        t0 = time.perf_counter()
        out.append(answer(i, x, load))
        times.append(time.perf_counter() - t0)
    return times, out


def bench_mpc(problem: MpcProblem, plant_A, plant_B, plant_L, loads: np.ndarray, passes: int = 3) -> dict:
    """Median/p95/max wall time per step (microseconds) of the floor, the controller, bare
    DAQP, cvxpy + Clarabel and Opti on the questions of one loop, and the ratios of the medians."""
    from benchmarks.solvers import condensed_conic
    from pnsmpc.control.centralized import CentralizedMpc
    from tests.support.cvxpy_reference import ClarabelMpc
    from tests.support.opti_reference import OptiReferenceMpc

    fast = CentralizedMpc(problem)
    questions, steps, laws = [], [], []
    x = np.zeros(problem.n)
    for load in loads:  # the loop: its states are the questions
        questions.append((x, load))
        st = fast.step(x, load)
        steps.append(st)
        laws.append(_floor_law(fast) if st.path == "active_set_map" else None)
        x = plant_A @ x + plant_B @ st.u + plant_L @ load
    _, bare = condensed_conic(fast.qp, "daqp")
    others = {"cvxpy_clarabel": ClarabelMpc(problem), "opti_qpoases": OptiReferenceMpc(problem, solver="qpoases")}

    def controller(i, x, load):
        if i == 0:
            fast.reset()
        return fast.step(x, load)

    methods = {"floor": lambda i, x, load: _floor_step(laws[i], x, load) if laws[i] is not None else None,
               "controller": controller, "bare_daqp": lambda i, x, load: bare(np.concatenate((x, load))),
               **{name: (lambda i, x, load, c=c: c.step(x, load)) for name, c in others.items()}}
    best = {name: np.full(len(questions), np.inf) for name in methods}
    answers = {}
    for _ in range(passes):
        for name, answer in methods.items():
            times, answers[name] = _timed(answer, questions)
            best[name] = np.minimum(best[name], times)
    on_law = [i for i, law in enumerate(laws) if law is not None]
    best["floor"] = best["floor"][on_law]  # the floor exists where the controller used a cached law
    out = {name: step_stats_us(t) for name, t in best.items()}
    med = out["controller"]["median_us"]
    out["ratios"] = {"controller/floor": med / out["floor"]["median_us"],
                     **{f"{name}/controller": out[name]["median_us"] / med for name in ("bare_daqp", *others)}}
    out["max_input_difference"] = {
        "floor (same law)": max((float(np.abs(answers["floor"][i][1][:problem.m] - steps[i].u).max()) for i in on_law),
                                default=0.0),
        "controller (replayed)": max(float(np.abs(a.u - s.u).max()) for a, s in zip(answers["controller"], steps, strict=True)),
        **{name: max((float(np.abs(a.u - s.u).max()) for a, s in zip(answers[name], steps, strict=True) if a.status == "optimal"),
                     default=0.0) for name in others}}
    out["path_counts"] = {k: v for k, v in fast.path_counts.items() if v}
    out["status_counts"] = dict(fast.status_counts)
    out["solver"] = fast.solver_name
    out["passes"] = passes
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
    ap.add_argument("--passes", type=int, default=3, help="rounds in which every method answers every question")
    args = ap.parse_args(argv)
    if args.passes < 1:
        ap.error(f"--passes: expected an integer >= 1, found {args.passes}")
    pb, A, B, L, loads = scenario_problem(args.scenario, args.disc, args.mpc)
    with native_stdout_silenced():
        res = bench_mpc(pb, A, B, L, loads, args.passes)
    print(f"{args.scenario} {args.disc}_{args.mpc}, N = {pb.N}, {loads.shape[0]} steps, QP solver {res['solver']}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, load average "
          f"{os.getloadavg()[0]:.1f}; fastest of {res['passes']} passes per step, in microseconds")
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
