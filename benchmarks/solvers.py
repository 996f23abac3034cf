"""QP plugins compared on the controller's own QPs, by calling ``casadi.conic`` directly.

The product solves the condensed QP with DAQP and the sparse one with its Schur dual
active-set method (:mod:`pnsmpc.qp.sparse_box`); other ``casadi.conic`` plugins are kept
here, for comparison only. :class:`BareConic` is one plugin on a QP ``min 1/2 z'Hz + g'z,
lba <= A z <= uba, lbx <= z <= ubx`` (dense for the condensed QP, sparse for the sparse
one), warm-started from its previous answer.

On the benchmark itself the active-set map answers every step (the QP solver never runs),
so ``python -m benchmarks.solvers`` stresses the controller: scenario 2 with the load steps
doubled and ``theta_max`` = 0.004, which makes angle and input constraints active and a few
steps infeasible. On the controller's closed loop it reports, per plugin, the bare time of
one solve at the states where the active set changed: warm (the same instance, started from
the previous answer) and cold (the first solve of a fresh instance, built untimed just
before), and the largest difference of u(0) from the controller's verified input.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import casadi as ca
import numpy as np
import scipy.sparse as sp

from pnsmpc.io.native import native_stdout_silenced
from tests.support.networks import stressed_scenario2

__all__ = ["PLUGINS", "PLUGIN_OPTIONS", "SPARSE_PLUGIN_OPTIONS", "BareConic", "bench_solvers", "condensed_conic",
           "main", "sparse_conic", "stressed_scenario2"]

#: options of the condensed (dense) comparison plugins
PLUGIN_OPTIONS: dict[str, dict] = {
    "daqp": {"error_on_fail": False},
    "qpoases": {"printLevel": "none", "sparse": False, "error_on_fail": False},
    "osqp": {"error_on_fail": False, "warm_start_primal": True, "warm_start_dual": True,
             "osqp": {"verbose": False, "eps_abs": 1e-10, "eps_rel": 1e-10, "polish": True, "max_iter": 100000}},
    "proxqp": {"error_on_fail": False, "proxqp": {"eps_abs": 1e-10, "max_iter": 10000}},
    "hpipm": {"error_on_fail": False, "hpipm": {"res_g_max": 1e-11, "res_b_max": 1e-11, "res_d_max": 1e-11,
                                                "res_m_max": 1e-11, "iter_max": 200}},
}
#: options of the sparse comparison plugins (on the sparse formulation's H and C)
SPARSE_PLUGIN_OPTIONS: dict[str, dict] = {
    "osqp": {"error_on_fail": False, "warm_start_primal": True, "warm_start_dual": True,
             "osqp": {"verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6, "polish": True,
                      "polish_refine_iter": 5, "max_iter": 200000}},
    "qrqp": {"error_on_fail": False, "print_iter": False, "print_header": False, "print_info": False,
             "max_iter": 5000},
    "proxqp": {"error_on_fail": False, "proxqp": {"eps_abs": 1e-9, "max_iter": 10000, "backend": "sparse"}},
    "qpoases": {"error_on_fail": False, "printLevel": "none", "sparse": True},
}
PLUGINS = tuple(PLUGIN_OPTIONS)


def _dm(M) -> ca.DM:
    """CasADi DM with exactly the sparsity pattern of M (dense arrays: dense)."""
    if not sp.issparse(M):
        return ca.DM(np.asarray(M, dtype=float))
    M = sp.csc_matrix(M)
    M.sort_indices()
    return ca.DM(ca.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist()), M.data.tolist())


class BareConic:
    """One ``casadi.conic`` plugin on fixed H, A and bounds on z, warm-started from its last answer.

    :meth:`solve` takes the linear term and the row bounds; it returns ``(success, z)``.
    qpOASES keeps its working set between calls (CasADi hot-starts it) and is rebuilt after a
    failure (every later call would fail: "Unable to perform homotopy as previous QP is not
    solved").
    """

    def __init__(self, name: str, H, A, lbx, ubx, options: dict) -> None:
        self.name = name
        self._H, self._A = _dm(H), _dm(A)
        self._lbx, self._ubx = ca.DM(np.asarray(lbx, float)), ca.DM(np.asarray(ubx, float))
        self._build = lambda: ca.conic(f"bench_{name}", name, {"h": self._H.sparsity(), "a": self._A.sparsity()},
                                       options)
        with native_stdout_silenced():  # qpOASES prints its banner at construction
            self.solver = self._build()
        self._warm: dict = {}

    def solve(self, g, lba, uba) -> tuple[bool, np.ndarray | None]:
        args = {"h": self._H, "a": self._A, "g": g, "lbx": self._lbx, "ubx": self._ubx, "lba": lba, "uba": uba,
                **self._warm}
        with native_stdout_silenced():  # qpOASES prints errors whatever printLevel says
            res = self.solver(**args)
        z = np.array(res["x"]).ravel()
        ok = bool(self.solver.stats().get("success", False)) and bool(np.all(np.isfinite(z)))
        self._warm = {"x0": res["x"], "lam_x0": res["lam_x"], "lam_a0": res["lam_a"]} if ok else {}
        if not ok and self.name == "qpoases":
            with native_stdout_silenced():
                self.solver = self._build()
        return ok, (z if ok else None)


def condensed_conic(qp, name: str):
    """``(bare plugin, solve(theta) -> (success, z))`` on a controller's condensed ParametricQp."""
    opts = dict(PLUGIN_OPTIONS[name])
    if name == "hpipm":  # one stage holding all variables (dense QP)
        opts.update({"N": 0, "nx": [qp.nz], "nu": [0], "ng": [qp.ng + qp.ne]})
    bare = BareConic(name, qp.H, np.vstack((qp.A, qp.Aeq)), qp.lbz, qp.ubz, opts)
    return bare, lambda theta: bare.solve(qp.gradient(theta), *qp.row_bounds(theta))


def sparse_conic(ctrl, name: str):
    """``(bare plugin, solve(x, load) -> (success, z))`` on a SparseMpc's QP (H, C z = d, bounds)."""
    bare = BareConic(name, ctrl.H, ctrl.C, ctrl.lb, ctrl.ub, SPARSE_PLUGIN_OPTIONS[name])

    def solve(x, load):
        g, d = ctrl.qp_data(x, load)
        return bare.solve(g, d, d)

    return bare, solve


def _timed(solve, theta) -> tuple[float, bool, np.ndarray | None]:
    t0 = time.perf_counter()
    ok, z = solve(theta)
    return time.perf_counter() - t0, ok, z


def bench_solvers(repeats: int = 20, plugins: Sequence[str] = PLUGINS) -> list[dict]:
    """The controller's closed loop on the stressed scenario 2, then per plugin the bare solve
    times (warm, and cold on a fresh instance) at the steps where the active set changed."""
    from pnsmpc import make_controller, simulate_closed_loop

    net = stressed_scenario2()
    ctrl = make_controller(net, "D", "zero")
    res = simulate_closed_loop(net, ctrl)
    steps = [k for k, p in enumerate(res.path) if p == "qp"]
    thetas = [np.concatenate([res.x[k], res.load[k]]) for k in steps]
    rows = []
    for name in plugins:
        _, warm_solve = condensed_conic(ctrl.qp, name)
        warm, cold, failures, du = [], [], 0, 0.0
        for _ in range(repeats):
            for k, theta in zip(steps, thetas):
                t, ok, z = _timed(warm_solve, theta)  # started from the previous theta's answer
                warm.append(t)
                failures += not ok
                if ok:
                    du = max(du, float(np.abs(z[:ctrl.problem.m] - res.u[k]).max()))
                cold.append(_timed(condensed_conic(ctrl.qp, name)[1], theta)[0])  # a fresh instance
        rows.append({"solver": name, "qp_steps": len(thetas), "statuses": dict(ctrl.status_counts),
                     "failures": failures, "max_input_difference": du,
                     "hot_median_ms": 1e3 * float(np.median(warm)), "cold_median_ms": 1e3 * float(np.median(cold)),
                     "cold": "first solve of a fresh casadi.conic instance"})
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    argparse.ArgumentParser(prog="python -m benchmarks.solvers",
                            description="QP plugins on the stressed scenario 2, timed.").parse_args(argv)
    rows = bench_solvers()
    print(f"controller statuses: {rows[0]['statuses']}; {rows[0]['qp_steps']} steps on the QP path")
    print("| solver | failed solves | max abs(u - u_controller) | bare solve, warm (ms) | bare solve, cold: fresh instance (ms) |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['solver']} | {r['failures']} | {r['max_input_difference']:.1e} | "
              f"{r['hot_median_ms']:.3f} | {r['cold_median_ms']:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
