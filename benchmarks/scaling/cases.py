"""What one scaling child measures (``run_case``): model pipeline, MPC closed loops, LMI design."""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from benchmarks.measure import getrusage_peak_mb, peak_rss_mb, step_stats
from benchmarks.scaling.study import BARE_BUDGET, LOOP_BUDGET

__all__ = ["run_case"]

Emit = Callable[[dict], None]


def run_case(spec: dict, emit: Emit | None = None) -> dict:
    """Run one case in this process. ``spec`` keys: M, topology, scheme, case, seed, Tsim, budget."""
    from pnsmpc.network.synthetic import synthetic_network

    rss0 = peak_rss_mb()
    kind, _, what = spec["case"].partition(":")
    net = synthetic_network(int(spec["M"]), spec["topology"], seed=int(spec.get("seed", 0)), Tsim=int(spec["Tsim"]))
    if kind == "model":
        out = _run_model(net)
    else:
        out = _model(net, spec["scheme"])
        model = out.pop("model")
        if kind == "lmi":
            out.update(_run_lmi(net, model))
        else:
            def partial(res: dict) -> None:
                if emit is not None:
                    emit({**out, **res, "peak_rss_mb": peak_rss_mb(), "rss_after_imports_mb": rss0, "partial": True})
            out.update(_run_mpc(net, model, kind, what, float(spec["budget"]), partial))
    out.update(peak_rss_mb=peak_rss_mb(), peak_rss_getrusage_mb=getrusage_peak_mb(), rss_after_imports_mb=rss0)
    return out


def _model(net, scheme: str) -> dict:
    from pnsmpc import continuous_model, discretize

    t = time.perf_counter()
    model = discretize(continuous_model(net), scheme, net.Ts)
    return {"model": model, "n_states": net.n_states, "n_ties": len(net.ties),
            "discretize_time": time.perf_counter() - t, "nnz_A": int(model.A_sparse.count_nonzero())}


def _run_model(net) -> dict:
    """Write the network file, then time read + validate, continuous model and Dss."""
    from pnsmpc import continuous_model, discretize, read_network, write_network

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "net.toml"
        write_network(net, path)
        t0 = time.perf_counter()
        net2 = read_network(path)
    t1 = time.perf_counter()
    cont = continuous_model(net2)
    t2 = time.perf_counter()
    dss = discretize(cont, "Dss", net2.Ts)
    t3 = time.perf_counter()
    return {"n_states": net.n_states, "n_ties": len(net.ties), "read_validate_s": t1 - t0, "continuous_s": t2 - t1,
            "dss_s": t3 - t2, "pipeline_s": t3 - t0, "nnz_A_dss": int(dss.A_sparse.count_nonzero())}


def _controller(pb, kind: str, what: str):
    """(controller, build time, {plugin: (bare solve, setup time)}, size record).

    ``condensed:<plugin>[+<plugin>...]``: the condensed controller drives the loop, each
    plugin replays it bare on the controller's QP (:func:`benchmarks.solvers.condensed_conic`);
    ``sparse:schur[+<plugin>...]``: the sparse controller (Schur dual active set) drives it,
    each other plugin replays it bare on its QP (:func:`benchmarks.solvers.sparse_conic`).
    """
    from benchmarks.solvers import condensed_conic, sparse_conic

    t = time.perf_counter()
    plugins = [s for s in what.split("+") if s]
    bare = {}
    if kind == "condensed":
        from pnsmpc.control.centralized import CentralizedMpc

        ctrl = CentralizedMpc(pb)
        build = time.perf_counter() - t
        for name in plugins:
            t = time.perf_counter()
            solve = condensed_conic(ctrl.qp, name)[1]
            bare[name] = (lambda x, load, solve=solve: solve(np.concatenate((x, load))), time.perf_counter() - t)
        size = {"nz": int(ctrl.qp.nz), "n_rows": int(ctrl.qp.ng + ctrl.qp.ne)}
    elif kind == "sparse":
        from pnsmpc.control.sparse import SparseMpc

        ctrl = SparseMpc(pb)
        build = time.perf_counter() - t
        for name in plugins[1:]:
            t = time.perf_counter()
            bare[name] = (sparse_conic(ctrl, name)[1], time.perf_counter() - t)
        kkt = ctrl.qp.kkt_matrix
        size = {"nz": int(ctrl.nz), "nnz_H": ctrl.nnz_H, "nnz_C": ctrl.nnz_C, "kkt_solver": type(kkt).__name__}
        if hasattr(kkt, "interface_entries"):  # AreaKkt: the interface factor's entries, the root's areas
            size.update(kkt_interface_entries=kkt.interface_entries, kkt_root_areas=kkt.root_areas)
    else:
        raise ValueError(f"case kind: expected condensed or sparse, found {kind!r}")
    return ctrl, build, bare, size


class _Loop:
    """Figures of one closed loop and of the bare plugins replaying it."""

    def __init__(self, bare: dict) -> None:
        self.times: list[float] = []
        self.cpu: list[float] = []
        self.statuses: dict[str, int] = {}
        self.questions: list[tuple[np.ndarray, np.ndarray]] = []
        self.inputs: list[np.ndarray] = []
        self.worst_kkt = 0.0
        self.bare = {k: {"times": [], "cpu": [], "failures": 0, "du": 0.0} for k in bare}

    def result(self, ctrl, build: float, Tsim: int, size: dict, bare: dict) -> dict:
        res = {"build_time": build, "step": step_stats(self.times), "step_cpu": step_stats(self.cpu),
               "steps": len(self.times), "Tsim": Tsim, "statuses": self.statuses, "worst_kkt": self.worst_kkt, **size}
        if len(self.times) < Tsim:
            res["note"] = f"loop stopped after {len(self.times)} of {Tsim} steps (budget)"
        if hasattr(ctrl, "path_counts"):
            res["paths"] = {k: v for k, v in ctrl.path_counts.items() if v}
        if bare:
            res["bare_qp"] = {name: {"setup_time": bare[name][1], "step": step_stats(b["times"]),
                                     "step_cpu": step_stats(b["cpu"]), "failures": b["failures"],
                                     "max_input_difference": b["du"]} for name, b in self.bare.items()}
        return res


def _run_mpc(net, model, kind: str, what: str, budget: float, partial: Emit) -> dict:
    """Closed loop with one controller, then the bare QP of each comparison plugin."""
    from pnsmpc import continuous_model
    from pnsmpc.model.plant import make_plant
    from pnsmpc.mpc.problem import mpc_problem

    t = time.perf_counter()
    pb = mpc_problem(net, model)  # make_controller's problem (zero terminal)
    size = {"problem_time": time.perf_counter() - t}
    ctrl, build, bare, more = _controller(pb, kind, what)
    size.update(more)
    plant = make_plant(continuous_model(net), "exact_sparse", net.Ts)  # O(nnz): no dense n x n exponential
    loop = _Loop(bare)
    loop_budget = max(2.0, min(LOOP_BUDGET, 0.8 * budget - build - sum(v[1] for v in bare.values())))

    def report() -> None:
        partial(loop.result(ctrl, build, net.Tsim, size, bare))

    _closed_loop(ctrl, net, plant, loop, loop_budget, report)
    report()
    for name, (solve, _) in bare.items():
        _replay(solve, loop, loop.bare[name], pb.m, report)
    return loop.result(ctrl, build, net.Tsim, size, bare)


def _closed_loop(ctrl, net, plant, loop: _Loop, loop_budget: float, report: Callable[[], None]) -> None:
    loads = net.load_profile()
    x = np.zeros(net.n_states)
    t_loop = last = time.perf_counter()
    for k in range(net.Tsim):
        t, c = time.perf_counter(), time.process_time()
        st = ctrl.step(x, loads[k])
        loop.times.append(time.perf_counter() - t)
        loop.cpu.append(time.process_time() - c)
        loop.statuses[st.status] = loop.statuses.get(st.status, 0) + 1
        loop.worst_kkt = max(loop.worst_kkt, float(st.extras.get("kkt", 0.0)))
        loop.questions.append((x, loads[k]))
        loop.inputs.append(st.u)
        x = plant.step(x, st.u, loads[k])
        now = time.perf_counter()
        if now - last > 2.0:
            report()
            last = now
        if now - t_loop > loop_budget and k + 1 < net.Tsim:
            break


def _replay(solve, loop: _Loop, rec: dict, m: int, report: Callable[[], None]) -> None:
    """The loop's (x, load), in order, to a bare plugin (warm starts as in a loop)."""
    t_bare = last = time.perf_counter()
    for (x, load), u in zip(loop.questions, loop.inputs):
        t, c = time.perf_counter(), time.process_time()
        ok, z = solve(x, load)
        rec["times"].append(time.perf_counter() - t)
        rec["cpu"].append(time.process_time() - c)
        if ok:
            rec["du"] = max(rec["du"], float(np.abs(z[:m] - u).max()))
        else:
            rec["failures"] += 1
        now = time.perf_counter()
        if now - last > 2.0:
            report()
            last = now
        if now - t_bare > BARE_BUDGET:
            break


def _run_lmi(net, model) -> dict:
    from lmi import LmiError, design_terminal

    M = net.n_areas
    state_bound = np.full(net.n_states, np.inf)
    state_bound[net.theta_indices()] = net.theta_max
    input_bound = net.u_max - np.abs(net.load_profile()).max(axis=0)
    t = time.perf_counter()
    try:
        d = design_terminal(model.A, model.B, net.Q_matrix(), net.R_matrix(), state_bound=state_bound,
                            input_bound=input_bound, structure="block", partition=([4] * M, [1] * M))
    except LmiError as exc:
        return {"status": f"failed: {type(exc).__name__}: {exc}"[:400], "wall_time": time.perf_counter() - t}
    return {"status": str(d.status), "wall_time": time.perf_counter() - t, "compile_time": float(d.compile_time),
            "solve_time": float(d.solve_time), "logdet_S": float(d.extras.get("logdet_S", float("nan")))}
