"""The soft re-solve (:mod:`pnsmpc.qp.soft`): DAQP's own soft rows (KKT-verified on the soft
QP) against Clarabel on the same soft problem in sparse form (an independent interior-point
solve), hand-derived soft solutions, and the controller's use of both."""

from __future__ import annotations

import numpy as np
import pytest

from pnsmpc import continuous_model, discretize, load_scenario
from pnsmpc.control.centralized import CentralizedMpc
from pnsmpc.errors import ModelError
from pnsmpc.factory import make_controller
from pnsmpc.mpc.problem import MpcProblem
from pnsmpc.qp.parametric import ParametricQp
from pnsmpc.qp.soft import SoftQp, SparseSoftQp
from pnsmpc.qp.soft_daqp import DaqpSoftSolver
from pnsmpc.settings import VERIFY_TOL


@pytest.fixture(scope="module")
def questions():
    """Scenario 2 (D, MPCzero) and the infeasible questions of ``benchmarks.soft`` along its
    closed loop: area (k mod M)'s angle at 0.5 rad (state) or its load at 1.2 u_max (load)."""
    net = load_scenario(2)
    model = discretize(continuous_model(net), "D", net.Ts)
    pb = MpcProblem.for_power_network(model.A, model.B, model.L, theta_max=net.theta_max,
                                      u_max=net.u_max, N=net.mpc.N, q_diag=net.mpc.Q, r=net.mpc.R)
    ctrl = CentralizedMpc(pb)
    x, out = np.zeros(pb.n), []
    for k, load in enumerate(net.load_profile()[:8]):
        a = k % net.n_areas
        xs, ls = x.copy(), load.copy()
        xs[4 * a] = 0.5
        ls[a] = 1.2 * net.u_max[a]
        out += [("state", xs, load), ("load", x.copy(), ls)]
        x = model.A @ x + model.B @ ctrl.step(x, load).u + model.L @ load
    return pb, ctrl, out


def test_daqp_soft_rows_are_verified_and_equal_clarabel(questions):
    pb, ctrl, qs = questions
    soft = ctrl._soft
    objective = lambda v, theta: 0.5 * v @ soft.soft.H @ v + soft.soft.gradient(theta) @ v  # noqa: E731
    for kind, x, load in qs:
        theta = pb.theta(x, load)
        got = soft.solve(theta)
        sol = got.solution
        assert got.found and got.verified and sol.path == "daqp_soft" and got.path == "daqp_soft"
        # the KKT conditions of the soft QP, recomputed here from its data and the multipliers
        # that DAQP's answer was mapped to
        assert soft.soft.kkt_residual(theta, sol.z, sol.lam_x, sol.lam_a) <= VERIFY_TOL
        assert got.max_slack > 1e-3  # P^N is infeasible: the answer needs slack
        ip = soft.fallback(theta)  # Clarabel on the same problem (sparse form, own slacks)
        assert ip.found and not ip.verified and ip.path == "clarabel"
        # Clarabel (gap 1e-10 relative to an objective ~rho * slack) agrees on the input to 1e-5
        np.testing.assert_allclose(got.z[:pb.m], ip.z[:pb.m], rtol=0, atol=1e-5)
        assert abs(got.max_slack - ip.max_slack) <= 1e-6
        st = ctrl.step(x, load)  # the controller's own answer: the same path
        assert st.status == ("infeasible" if kind == "state" else "infeasible_load")
        assert st.path == "soft_qp" and st.extras["soft_verified"] and st.extras["soft_path"] == "daqp_soft"
        np.testing.assert_array_equal(st.u_plan.ravel(), got.z)
        if kind == "state":  # certified by weak duality, never above the phase-1 LP optimum
            assert 1e-3 < st.extras["min_violation"] <= soft.min_violation(theta) + 1e-9
    # no lower soft objective than DAQP's verified optimum: Clarabel's point mapped to v
    theta = pb.theta(*qs[0][1:])
    v = np.concatenate((soft.fallback(theta).z, soft.solve(theta).solution.z[pb.N * pb.m:]))
    assert objective(soft.solve(theta).solution.z, theta) <= objective(v, theta) + 1e-9 * abs(objective(v, theta))


def test_known_soft_solution_of_an_infeasible_qp():
    # z1 <= 1, z2 <= 0.5 but z1 + z2 >= 2: least violation 0.5 at z = (1, 0.5); the slack of
    # the row is 0.5, its multiplier rho + c * 0.5 (c = 1: max|H| = 1)
    qp = ParametricQp(H=np.eye(2), F=np.array([[-2.0], [-1.0]]), ubz=[1.0, 0.5], A=[[1.0, 1.0]],
                      lba=[2.0], uba=[np.inf])
    soft = SoftQp(qp)
    theta = np.array([1.0])
    got = soft.solve(theta)
    assert got.verified and got.solution.path == "daqp_soft"
    np.testing.assert_allclose(got.solution.z, [1.0, 0.5, 0.5], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.lam_rows, [soft.rho + 0.5], rtol=1e-12)
    # the multipliers of the two upper bounds: stationarity 1 - 2 + lam1 - lam_row = 0, 0.5 - 1 + lam2 - lam_row = 0
    np.testing.assert_allclose(got.solution.lam_x, [soft.rho + 1.5, soft.rho + 1.0, 0.0], rtol=1e-12)
    ip = soft.fallback(theta)
    np.testing.assert_allclose(ip.z, [1.0, 0.5], rtol=0, atol=1e-8)
    assert ip.max_slack == pytest.approx(0.5, abs=1e-8)
    assert soft.min_violation(theta) == pytest.approx(0.5, abs=1e-8)  # Clarabel's phase-1 LP


def test_soft_solvers_refuse_bad_data():
    qp = ParametricQp(H=np.diag([1.0, 0.0]), F=np.zeros((2, 1)), ubz=[1.0, 1.0])
    with pytest.raises(ModelError, match=r"H \(2 x 2\) should be positive definite"):
        DaqpSoftSolver(qp, qp, 1e6, 1.0)
    qp = ParametricQp(H=np.eye(2), F=np.zeros((2, 1)))
    with pytest.raises(ModelError, match="quadratic is 0.0 but should be > 0"):
        DaqpSoftSolver(qp, qp, 1e6, 0.0)
    with pytest.raises(ModelError, match=r"G has shape \(1, 3\) and E \(0, 2\): expected \(1, 2\)"):
        SparseSoftQp(np.eye(2), np.ones((1, 3)), [True], [True], np.zeros(2), np.ones(2))


def test_positive_semidefinite_h_ends_at_clarabel():
    # H singular: DAQP's soft rows (eps_prox 0) do not apply: Clarabel's point. The row
    # z1 + z2 >= 2 with z <= 1 fixes z = (1, 1) with no slack.
    qp = ParametricQp(H=np.diag([1.0, 0.0]), F=np.array([[-3.0], [0.0]]), ubz=[1.0, 1.0], lbz=[0.0, 0.0],
                      A=[[1.0, 1.0]], lba=[2.0], uba=[np.inf])
    soft = SoftQp(qp)
    assert soft._daqp is None
    got = soft.solve(np.array([1.0]))
    assert got.found and not got.verified and got.solution is None
    np.testing.assert_allclose(got.z, [1.0, 1.0], rtol=0, atol=1e-7)
    assert got.max_slack <= 1e-7


def test_qp_without_soft_rows_and_a_feasible_one():
    # bounds only (no slack at all): the clipped unconstrained optimum
    theta = np.array([1.0])
    qp = ParametricQp(H=np.eye(2), F=np.array([[-3.0], [-1.0]]), ubz=[1.0, 0.5])
    got = SoftQp(qp).solve(theta)
    assert got.solution.path == "daqp_soft" and got.max_slack == 0.0
    np.testing.assert_allclose(got.z, [1.0, 0.5], rtol=0, atol=1e-12)
    # feasible rows: the soft answer is the QP's own (exact penalty), here the projection
    # of c = (3, 1) onto z1 + z2 <= 1 (z1 - z2 >= 0.5 inactive): z = (1.5, -0.5)
    qp = ParametricQp(H=np.eye(2), F=np.array([[-3.0], [-1.0]]), A=[[1.0, 1.0], [1.0, -1.0]],
                      lba=[-np.inf, 0.5], uba=[1.0, np.inf])
    soft = SoftQp(qp)
    got = soft.solve(theta)
    assert got.solution.path == "daqp_soft" and got.max_slack <= 1e-12
    np.testing.assert_allclose(got.z, [1.5, -0.5], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.lam_rows, [1.5, 0.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(soft.fallback(theta).z, [1.5, -0.5], rtol=0, atol=1e-8)


def test_equalities_are_soft_with_one_slack_for_both_sides():
    # z1 = 2 (soft equality) with z1 <= 1: t = 1, multiplier of the equality's lower side
    # rho + c (c = 1); z2 free of rows: its unconstrained optimum 1
    qp = ParametricQp(H=np.eye(2), F=np.array([[0.0], [-1.0]]), ubz=[1.0, 5.0], lbz=[-5.0, -5.0],
                      Aeq=[[1.0, 0.0]], beq=[2.0], Eeq=[[0.0]])
    theta = np.array([1.0])
    soft = SoftQp(qp)
    got = soft.solve(theta)
    assert got.verified
    np.testing.assert_allclose(got.solution.z, [1.0, 1.0, 1.0], rtol=0, atol=1e-12)
    lam = got.lam_rows  # soft rows: equality upper (z1 - t <= 2), equality lower (-z1 - t <= -2)
    np.testing.assert_allclose(lam, [0.0, 1e6 + 1.0], rtol=1e-12, atol=1e-9)
    ip = soft.fallback(theta)  # to Clarabel's accuracy (gap 1e-10 of an objective ~rho)
    np.testing.assert_allclose(ip.z, [1.0, 1.0], rtol=0, atol=1e-5)
    assert ip.max_slack == pytest.approx(1.0, abs=1e-8)


@pytest.mark.parametrize("scenario, discretization, mpc", [(2, "D", "zero"), (1, "Dss", "diag"), (3, "D", "full")])
def test_default_soft_path_on_the_benchmark_controllers(scenario, discretization, mpc):
    # benchmark controllers (the ellipsoid dropped, its cost kept, for full/diag): angles at
    # 0.3 and 1.0 rad, loads at 1.3 and 2 u_max, in two areas: DAQP's soft rows answer every
    # question verified and equal Clarabel's (independent) answer; with the ellipsoid dropped
    # some of the full/diag questions are feasible (no slack)
    net = load_scenario(scenario)
    ctrl = make_controller(net, discretization, mpc)
    pb, soft = ctrl.problem, ctrl._soft
    load0 = net.load_profile()[30]
    with_slack = 0
    for area in (0, net.n_areas - 1):
        for magnitude in (0.3, 1.0):
            x = np.zeros(pb.n)
            x[4 * area] = magnitude
            load = load0.copy()
            load[area] = (1.0 + magnitude) * net.u_max[area]
            for xq, lq in ((x, load0), (np.zeros(pb.n), load)):
                theta = pb.theta(xq, lq)
                got, ref = soft.solve(theta), soft.fallback(theta)
                assert got.verified and got.solution.path == "daqp_soft" and ref.found
                np.testing.assert_allclose(got.z[:pb.m], ref.z[:pb.m], rtol=0, atol=1e-5)
                with_slack += got.max_slack > 1e-3
    assert with_slack >= (8 if mpc == "zero" else 2)  # x(N) = xO soft too for "zero"
