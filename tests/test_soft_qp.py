"""The soft re-solve's paths against independent solves of the same soft QP: DAQP's own soft
rows (:mod:`pnsmpc.qp.soft_daqp`, the default), the dual active-set solver
(:mod:`pnsmpc.qp.soft_dual`), the verified layer (CasADi's DAQP plugin on v) and Clarabel
(interior point)."""

from __future__ import annotations

import numpy as np
import pytest

from pnsmpc import continuous_model, discretize, load_scenario
from pnsmpc.control.centralized import CentralizedMpc
from pnsmpc.errors import ControllerConfigError, ModelError
from pnsmpc.factory import make_controller
from pnsmpc.mpc.problem import MpcProblem
from pnsmpc.qp import soft_daqp
from pnsmpc.qp.parametric import ParametricQp
from pnsmpc.qp.soft import SoftQp
from pnsmpc.qp.soft_daqp import DaqpSoftSolver
from pnsmpc.qp.soft_dual import SoftDualSolver
from pnsmpc.settings import VERIFY_TOL


@pytest.fixture(scope="module")
def questions():
    """Scenario 2 (D, MPCzero) and the infeasible questions of ``bench_soft`` along its
    closed loop: area (k mod M)'s angle at 0.5 rad (state) or its load at 1.2 u_max (load)."""
    net = load_scenario(2)
    model = discretize(continuous_model(net), "D", net.Ts)
    pb = MpcProblem.for_power_network(model.A, model.B, model.L, theta_max=net.theta_max,
                                      u_max=net.u_max, N=net.mpc.N, q_diag=net.mpc.Q, r=net.mpc.R)
    ctrl = CentralizedMpc(pb)
    x, out = np.zeros(pb.n), []
    for k, load in enumerate(net.load_profile()[:12]):
        a = k % net.n_areas
        xs, ls = x.copy(), load.copy()
        xs[4 * a] = 0.5
        ls[a] = 1.2 * net.u_max[a]
        out += [("state", xs, load), ("load", x.copy(), ls)]
        x = model.A @ x + model.B @ ctrl.step(x, load).u + model.L @ load
    return pb, out


def test_default_soft_path_equals_dual_layer_and_clarabel(questions):
    pb, qs = questions
    ctrl = CentralizedMpc(pb)
    fast = SoftQp(ctrl.qp)
    dual, layer = SoftQp(ctrl.qp, method="dual"), SoftQp(ctrl.qp, method="layer")
    clarabel = SoftQp(ctrl.qp, method="clarabel")
    warm = 0
    for kind, x, load in qs:
        theta = pb.theta(x, load)
        got = fast.solve(theta)
        sol = got.solution
        assert got.found and got.verified and sol.path == "daqp_soft"
        # the KKT conditions of the soft QP, recomputed here from its data and the multipliers
        # that DAQP's answer was mapped to
        assert fast.soft.kkt_residual(theta, sol.z, sol.lam_x, sol.lam_a) <= VERIFY_TOL
        assert got.max_slack > 1e-3  # P^N is infeasible: the answer needs slack
        # the dual active-set solver (numpy, its own warm starts): the same exact optimum
        other = dual.solve(theta)
        assert other.verified and other.solution.path == "dual_active_set"
        warm += other.solution.extras["iterations"] < 20
        np.testing.assert_allclose(sol.z, other.solution.z, rtol=0, atol=1e-8)
        np.testing.assert_allclose(got.lam_rows, other.lam_rows, rtol=0, atol=1e-9 * other.lam_rows.max())
        ref = layer.solve(theta)  # CasADi's DAQP plugin on the soft QP in v
        assert ref.verified and ref.solution.path in ("qp", "qp_unpolished", "active_set_map")
        np.testing.assert_allclose(got.z, ref.z, rtol=0, atol=1e-6)  # two verified optima
        ip = clarabel.solve(theta)
        assert ip.found and not ip.verified
        # Clarabel (interior point, gap 1e-10 relative to an objective ~rho * slack) agrees on
        # the applied input to 1e-5, bench_soft's comparison (its plan differs by up to ~2e-5),
        # and finds no lower soft objective
        np.testing.assert_allclose(got.z[:pb.m], ip.z[:pb.m], rtol=0, atol=1e-5)
        res = clarabel._clarabel_solve(0, theta)
        v_ip = np.array(res.x)
        objective = lambda v: 0.5 * v @ fast.soft.H @ v + fast.soft.gradient(theta) @ v  # noqa: E731
        assert objective(sol.z) <= objective(v_ip) + 1e-9 * abs(objective(v_ip))
        st = ctrl.step(x, load)  # the controller's own answer: the same default path
        assert st.status == ("infeasible" if kind == "state" else "infeasible_load")
        assert st.path == "soft_qp" and st.extras["soft_verified"] and st.extras["soft_path"] == "daqp_soft"
        np.testing.assert_allclose(st.u_plan.ravel(), got.z, rtol=0, atol=1e-9)
        if kind == "state":  # certified by weak duality, never above the phase-1 LP optimum
            assert 1e-3 < st.extras["min_violation"] <= fast.min_violation(theta) + 1e-9
    assert warm >= len(qs) // 2  # the dual method: similar earlier answers start most solves


def test_unverified_daqp_answer_is_refined_by_the_dual_solver(questions, monkeypatch):
    pb, qs = questions
    qp = CentralizedMpc(pb).qp
    exact = SoftQp(qp)
    monkeypatch.setattr(soft_daqp, "SOFT_DAQP_PRIMAL_TOL", 1e-2)  # DAQP stops on rows violated by 1e-2
    loose = SoftQp(qp)
    for _, x, load in qs[:6]:
        theta = pb.theta(x, load)
        first = loose._daqp.solve(theta)
        assert not first.found and first.z is not None and first.extras["iterations"] > 0
        assert first.status == "solver_failed" and first.path is None
        got = loose.solve(theta)
        assert got.verified and got.solution.path == "dual_active_set"
        np.testing.assert_allclose(got.solution.z, exact.solve(theta).solution.z, rtol=0, atol=1e-8)


def test_warm_start_from_any_set_gives_the_cold_answer(questions):
    pb, qs = questions
    fast = SoftQp(CentralizedMpc(pb).qp, method="dual")
    solver = fast._dual
    thetas = [pb.theta(x, load) for _, x, load in qs[:6]]
    cold = [solver.solve(th) for th in thetas]
    assert all(c.found for c in cold)
    n_rows = solver.n_rows
    rng = np.random.default_rng(3)
    starts = [c.extras["working_set"] for c in cold[::-1]]  # other questions' sets
    starts.append((tuple(range(n_rows)), np.zeros(solver.n_slack, bool)))  # dependent rows
    starts.append((tuple(rng.choice(n_rows, 30, replace=False)), rng.random(solver.n_slack) < 0.3))
    for th, ref in zip(thetas, cold):
        for warm in starts:
            got = solver.solve(th, warm)
            assert got.found and got.kkt <= VERIFY_TOL
            np.testing.assert_allclose(got.z, ref.z, rtol=0, atol=1e-9)


@pytest.mark.parametrize("method, path", [("auto", "daqp_soft"), ("dual", "dual_active_set")])
def test_known_soft_solution_of_an_infeasible_qp(method, path):
    # z1 <= 1, z2 <= 0.5 but z1 + z2 >= 2: least violation 0.5 at z = (1, 0.5); the slack of
    # the row is 0.5, its multiplier rho + c * 0.5 (c = 1: max|H| = 1)
    qp = ParametricQp(H=np.eye(2), F=np.array([[-2.0], [-1.0]]), ubz=[1.0, 0.5], A=[[1.0, 1.0]],
                      lba=[2.0], uba=[np.inf])
    soft = SoftQp(qp, method=method)
    theta = np.array([1.0])
    got = soft.solve(theta)
    assert got.verified and got.solution.path == path
    np.testing.assert_allclose(got.solution.z, [1.0, 0.5, 0.5], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.lam_rows, [soft.rho + 0.5], rtol=1e-12)
    # the multipliers of the two upper bounds: stationarity 1 - 2 + lam1 - lam_row = 0, 0.5 - 1 + lam2 - lam_row = 0
    np.testing.assert_allclose(got.solution.lam_x, [soft.rho + 1.5, soft.rho + 1.0, 0.0], rtol=1e-12)
    if method == "dual":
        W, free = got.solution.extras["working_set"]
        assert free.tolist() == [True] and len(W) == 3  # two upper bounds and the row's lower side


def test_soft_solvers_refuse_bad_data():
    qp = ParametricQp(H=np.diag([1.0, 0.0]), F=np.zeros((2, 1)), ubz=[1.0, 1.0])
    for solver in (SoftDualSolver, DaqpSoftSolver):
        with pytest.raises(ModelError, match=r"H \(2 x 2\) should be positive definite"):
            solver(qp, qp, 1e6, 1.0)
    qp = ParametricQp(H=np.eye(2), F=np.zeros((2, 1)))
    for solver in (SoftDualSolver, DaqpSoftSolver):
        with pytest.raises(ModelError, match="quadratic is 0.0 but should be > 0"):
            solver(qp, qp, 1e6, 0.0)
    with pytest.raises(ModelError, match=r"method is 'daqp' but should be one of \('auto', 'dual', 'layer', 'clarabel'\)"):
        SoftQp(qp, method="daqp")


def test_positive_semidefinite_h_ends_at_clarabel():
    # H singular: neither DAQP's soft rows (eps_prox 0) nor the dual method apply, and the
    # layer's DAQP plugin fails on it too (status "0"): Clarabel's point. The row z1 + z2 >= 2
    # with z <= 1 fixes z = (1, 1) with no slack.
    qp = ParametricQp(H=np.diag([1.0, 0.0]), F=np.array([[-3.0], [0.0]]), ubz=[1.0, 1.0], lbz=[0.0, 0.0],
                      A=[[1.0, 1.0]], lba=[2.0], uba=[np.inf])
    soft = SoftQp(qp)
    assert soft._daqp is None and soft._dual_solver() is None
    got = soft.solve(np.array([1.0]))
    assert got.found and not got.verified and got.solution is None
    np.testing.assert_allclose(got.z, [1.0, 1.0], rtol=0, atol=1e-7)
    assert got.max_slack <= 1e-7


@pytest.mark.parametrize("method, path", [("auto", "daqp_soft"), ("dual", "dual_active_set")])
def test_qp_without_soft_rows_and_a_feasible_one(method, path):
    # bounds only (no slack at all): the clipped unconstrained optimum
    theta = np.array([1.0])
    qp = ParametricQp(H=np.eye(2), F=np.array([[-3.0], [-1.0]]), ubz=[1.0, 0.5])
    got = SoftQp(qp, method=method).solve(theta)
    assert got.solution.path == path and got.max_slack == 0.0
    np.testing.assert_allclose(got.z, [1.0, 0.5], rtol=0, atol=1e-12)
    # feasible rows: the soft answer is the QP's own (exact penalty), here the projection
    # of c = (3, 1) onto z1 + z2 <= 1 (z1 - z2 >= 0.5 inactive): z = (1.5, -0.5)
    qp = ParametricQp(H=np.eye(2), F=np.array([[-3.0], [-1.0]]), A=[[1.0, 1.0], [1.0, -1.0]],
                      lba=[-np.inf, 0.5], uba=[1.0, np.inf])
    got = SoftQp(qp, method=method).solve(theta)
    assert got.solution.path == path and got.max_slack <= 1e-12
    np.testing.assert_allclose(got.z, [1.5, -0.5], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.lam_rows, [1.5, 0.0], rtol=0, atol=1e-12)


def test_equalities_are_soft_with_one_slack_for_both_sides():
    # z1 = 2 (soft equality) with z1 <= 1: t = 1, multiplier of the equality's upper... lower
    # side rho + c (c = 1); z2 free of rows: its unconstrained optimum 1
    qp = ParametricQp(H=np.eye(2), F=np.array([[0.0], [-1.0]]), ubz=[1.0, 5.0], lbz=[-5.0, -5.0],
                      Aeq=[[1.0, 0.0]], beq=[2.0], Eeq=[[0.0]])
    theta = np.array([1.0])
    for method in ("auto", "dual"):
        got = SoftQp(qp, method=method).solve(theta)
        assert got.verified
        np.testing.assert_allclose(got.solution.z, [1.0, 1.0, 1.0], rtol=0, atol=1e-12)
        lam = got.lam_rows  # soft rows: equality upper (z1 - t <= 2), equality lower (-z1 - t <= -2)
        np.testing.assert_allclose(lam, [0.0, 1e6 + 1.0], rtol=1e-12, atol=1e-9)


def test_controller_refuses_an_unknown_soft_method_before_any_work(questions):
    pb, _ = questions
    with pytest.raises(ControllerConfigError, match=r"soft_method is 'daqp' but should be one of"):
        CentralizedMpc(pb, soft_method="daqp")
    assert issubclass(ControllerConfigError, ValueError)


@pytest.mark.parametrize("scenario", [1, 2, 3])
@pytest.mark.parametrize("discretization", ["D", "Dss"])
@pytest.mark.parametrize("mpc", ["zero", "full", "diag"])
def test_default_soft_path_on_the_18_benchmark_controllers(scenario, discretization, mpc):
    # the 18 experiments' controllers (the ellipsoid dropped, its cost kept, for full/diag):
    # angles at 0.3 and 1.0 rad, loads at 1.3 and 2 u_max, in two areas: DAQP's soft rows
    # answer every question verified and equal the dual method (an independent solver) to 1e-8;
    # with the ellipsoid dropped some of the full/diag questions are feasible (no slack)
    net = load_scenario(scenario)
    ctrl = make_controller(net, discretization, mpc)
    pb, fast, dual = ctrl.problem, ctrl._soft, SoftQp(ctrl.qp, method="dual")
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
                got, ref = fast.solve(theta), dual.solve(theta)
                assert got.verified and got.solution.path == "daqp_soft"
                assert ref.verified and ref.solution.path == "dual_active_set"
                np.testing.assert_allclose(got.solution.z, ref.solution.z, rtol=0, atol=1e-8)
                with_slack += got.max_slack > 1e-3
    assert with_slack >= (8 if mpc == "zero" else 2)  # x(N) = xO soft too for "zero"
