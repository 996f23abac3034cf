"""The controller on a loop where constraints bind and some steps are infeasible.

Scenario 2 with the load steps doubled and |dtheta| <= 0.004 (benchmarks.solvers):
angle and input bounds become active, the active set changes, and four steps have no
feasible point. Every plugin must give the same statuses and inputs; infeasible steps
must be reported as such (the exact-penalty re-solve needed slack), and a failed
qpOASES solve must not poison the following ones (its hot start is reset).
"""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.solvers import stressed_scenario2
from pnsmpc import continuous_model, discretize, simulate_closed_loop
from pnsmpc.control.centralized import CentralizedMpc
from pnsmpc.mpc.problem import mpc_problem


@pytest.fixture(scope="module")
def stressed():
    net = stressed_scenario2()
    model = discretize(continuous_model(net), "D", net.Ts)
    problem = mpc_problem(net, model)  # make_controller's problem: the network's [mpc] and bounds
    return net, model, problem


@pytest.fixture(scope="module")
def daqp_loop(stressed):
    net, model, problem = stressed
    ctrl = CentralizedMpc(problem, solver="daqp")
    return simulate_closed_loop(net, ctrl, model=model), ctrl


def test_stressed_loop_uses_the_qp_and_flags_infeasible_steps(daqp_loop, stressed):
    res, ctrl = daqp_loop
    net, _, problem = stressed
    assert ctrl.path_counts["qp"] > 5 and ctrl.path_counts["active_set_map"] > 50
    infeasible = [k for k, s in enumerate(res.status) if s != "optimal"]
    assert infeasible and all(res.status[k] == "infeasible" for k in infeasible)
    assert all(res.path[k] == "soft_qp" for k in infeasible)
    assert np.all(np.abs(res.u) <= net.u_max + 1e-12)


@pytest.mark.parametrize("solver", ["qpoases", "osqp", "hpipm", "proxqp"])
def test_every_plugin_gives_the_same_loop(daqp_loop, stressed, solver):
    net, model, problem = stressed
    ref, _ = daqp_loop
    ctrl = CentralizedMpc(problem, solver=solver)
    res = simulate_closed_loop(net, ctrl, model=model)
    assert res.status == ref.status  # qpOASES used to fail on every step after a failure
    np.testing.assert_allclose(res.u, ref.u, rtol=0, atol=1e-8)


def test_unpolished_answers_need_the_kkt_conditions(stressed):
    # the check behind the "qp_unpolished" path: the exact solver answer passes, a point
    # that is feasible but not optimal (or has wrong multipliers) fails
    net, model, problem = stressed
    ctrl = CentralizedMpc(problem, solver="daqp")
    res = simulate_closed_loop(net, CentralizedMpc(problem, solver="daqp"), model=model)
    k = next(k for k, p in enumerate(res.path) if p == "qp")
    theta = np.concatenate([res.x[k], res.load[k]])
    res_qp = ctrl.backend.solve(theta)
    z, lam_x, lam_a = res_qp.z, res_qp.lam_x, res_qp.lam_a
    assert res_qp.success and ctrl.qp.kkt_residual(theta, z, lam_x, lam_a) <= 1e-8
    z_feasible = 0.5 * (z + np.clip(z * 0.9, ctrl.qp.lbz, ctrl.qp.ubz))
    assert ctrl.qp.kkt_residual(theta, z_feasible, lam_x, lam_a) > 1e-6
    assert np.abs(lam_a).max() > 1e-3 and ctrl.qp.kkt_residual(theta, z, lam_x, -lam_a) > 1e-6
