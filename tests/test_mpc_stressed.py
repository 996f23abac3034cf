"""The condensed controller on a loop where constraints bind and some steps are infeasible.

Scenario 2 with the load steps doubled and |dtheta| <= 0.004: angle and input bounds become
active, the active set changes (DAQP runs, its answer polished by its active set's law), and
four steps have no feasible point: they must be reported ``infeasible`` (certified: the
exact-penalty re-solve needed slack and the phase-1 bound is positive), with u from the
soft re-solve.
"""

from __future__ import annotations

import numpy as np
import pytest

from pnsmpc import continuous_model, discretize, simulate_closed_loop
from pnsmpc.control.centralized import CentralizedMpc
from pnsmpc.mpc.problem import mpc_problem
from support.networks import stressed_scenario2


@pytest.fixture(scope="module")
def stressed():
    net = stressed_scenario2()
    model = discretize(continuous_model(net), "D", net.Ts)
    problem = mpc_problem(net, model)  # make_controller's problem: the network's [mpc] and bounds
    ctrl = CentralizedMpc(problem)
    return net, problem, ctrl, simulate_closed_loop(net, ctrl, model=model)


def test_stressed_loop_uses_the_qp_and_flags_infeasible_steps(stressed):
    net, _, ctrl, res = stressed
    assert ctrl.path_counts["qp"] > 5 and ctrl.path_counts["active_set_map"] > 50
    infeasible = [k for k, s in enumerate(res.status) if s != "optimal"]
    assert len(infeasible) == 4 and all(res.status[k] == "infeasible" for k in infeasible)
    assert all(res.path[k] == "soft_qp" for k in infeasible)
    assert np.all(np.abs(res.u) <= net.u_max + 1e-12)


def test_unpolished_answers_need_the_kkt_conditions(stressed):
    # the check behind the "qp_unpolished" path: DAQP's exact answer passes, a point that is
    # feasible but not optimal (or has wrong multipliers) fails
    _, problem, _, res = stressed
    ctrl = CentralizedMpc(problem)
    k = next(k for k, p in enumerate(res.path) if p == "qp")
    theta = np.concatenate([res.x[k], res.load[k]])
    res_qp = ctrl.backend.solve(theta)
    z, lam_x, lam_a = res_qp.z, res_qp.lam_x, res_qp.lam_a
    assert res_qp.success and ctrl.qp.kkt_residual(theta, z, lam_x, lam_a) <= 1e-8
    z_feasible = 0.5 * (z + np.clip(z * 0.9, ctrl.qp.lbz, ctrl.qp.ubz))
    assert ctrl.qp.kkt_residual(theta, z_feasible, lam_x, lam_a) > 1e-6
    assert np.abs(lam_a).max() > 1e-3 and ctrl.qp.kkt_residual(theta, z, lam_x, -lam_a) > 1e-6
