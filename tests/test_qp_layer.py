"""The verified parametric QP layer on its own, the numpy condensing against CasADi's
symbolic route, the exogenous input of MpcProblem, and a real reset of the controller.

Model matrices of scenario 2 come from ``tests/data/hycon2_reference.npz`` (derived by
``tests/derive_reference.py`` from the benchmark's Matlab runs).
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from pnsmpc import continuous_model, discretize
from pnsmpc.control.centralized import CentralizedMpc
from pnsmpc.errors import ModelError
from pnsmpc.mpc.condensed import build_condensed, predicted_states
from pnsmpc.mpc.problem import MpcProblem
from pnsmpc.network.synthetic import synthetic_network

DATA = np.load(Path(__file__).resolve().parent / "data" / "hycon2_reference.npz")
U_MAX2 = (0.5, 0.65, 0.65, 0.55, 0.5)


def scenario2(mpc: str = "MPCzero", **kw) -> MpcProblem:
    key = f"scenario2/D_{mpc}/"
    terminal = "zero" if mpc == "MPCzero" else "ellipsoid"
    return MpcProblem.for_power_network(
        DATA[key + "A"], DATA[key + "B"], DATA[key + "L"], theta_max=0.1, u_max=U_MAX2,
        terminal=terminal, S=None if terminal == "zero" else DATA[key + "S"], **kw)


def synthetic10() -> MpcProblem:
    net = synthetic_network(10, "ring_chords", seed=3, Tsim=20)
    mod = discretize(continuous_model(net), "Dss", net.Ts)
    return MpcProblem.for_power_network(mod.A, mod.B, mod.L, theta_max=net.theta_max,
                                        u_max=net.u_max, N=net.mpc.N)


# --------------------------------------------------------------------------- condensing
def symbolic_condensed(pb: MpcProblem) -> dict[str, np.ndarray]:
    """The condensed QP by CasADi's symbolic route (the construction used before the numpy
    assembly): the cost and the predicted states as MX expressions, differentiated."""
    n, m, p, N, q = pb.n, pb.m, pb.p, pb.N, pb.q
    z, th = ca.MX.sym("z", N * m), ca.MX.sym("th", pb.n_theta)
    load = th[n:n + p]
    xO, uO = ca.mtimes(ca.DM(pb.Ex), load), ca.mtimes(ca.DM(pb.Eu), load)
    x, cost, states = th[:n], 0, []
    for k in range(N):
        u = z[k * m:(k + 1) * m]
        cost += ca.bilin(ca.DM(pb.Q), x - xO, x - xO) + ca.bilin(ca.DM(pb.R), u - uO, u - uO)
        x = ca.mtimes(ca.DM(pb.A), x) + ca.mtimes(ca.DM(pb.B), u) + ca.mtimes(ca.DM(pb.L), load)
        if q:
            x += ca.mtimes(ca.DM(pb.W), th[n + p + k * q:n + p + (k + 1) * q])
        states.append(x)
    cost += ca.bilin(ca.DM(pb.S), x - xO, x - xO)
    grad = ca.gradient(cost, z)
    bounded = np.flatnonzero(np.isfinite(pb.x_lower) | np.isfinite(pb.x_upper))
    rows = ca.vertcat(*[states[k - 1][int(i)] for k in range(1, N) for i in bounded])
    d = x - xO
    exprs = [ca.jacobian(grad, z), ca.jacobian(grad, th), ca.jacobian(rows, z), ca.jacobian(rows, th),
             ca.jacobian(d, z), ca.jacobian(d, th)]
    fun = ca.Function("f", [z, th], exprs)
    vals = [np.array(v, dtype=float) for v in fun(np.zeros(N * m), np.zeros(pb.n_theta))]
    return dict(zip(("H", "F", "rows_z", "rows_th", "T", "Tth"), vals))


def assert_same(a: np.ndarray, b: np.ndarray, name: str) -> None:
    scale = max(1.0, np.abs(b).max(initial=0.0))
    assert a.shape == b.shape, name
    assert np.abs(a - b).max(initial=0.0) <= 1e-12 * scale, f"{name}: {np.abs(a - b).max():.3g}"


@pytest.mark.parametrize("case", ["scenario2_zero", "scenario2_full", "synthetic10", "exogenous"])
def test_numpy_condensing_equals_the_symbolic_route(case):
    if case == "synthetic10":
        pb = synthetic10()
    elif case == "exogenous":
        rng = np.random.default_rng(0)
        pb = scenario2("MPCfull", W=rng.normal(size=(20, 3)))
    else:
        pb = scenario2("MPCzero" if case == "scenario2_zero" else "MPCfull")
    cq = build_condensed(pb)
    ref = symbolic_condensed(pb)
    qp = cq.qp
    assert_same(qp.H, ref["H"], "H")
    assert_same(qp.F, ref["F"], "F")
    assert_same(qp.A, ref["rows_z"], "A")
    assert_same(qp.Ath, -ref["rows_th"], "Ath")
    assert_same(cq.T, ref["T"], "T")
    assert_same(cq.Tth, ref["Tth"], "Tth")
    if pb.terminal == "zero":
        assert_same(qp.Aeq, ref["T"], "Aeq") and assert_same(qp.Eeq, -ref["Tth"], "Eeq")
    else:
        assert qp.ne == 0
    bounded = np.isfinite(pb.x_upper)
    np.testing.assert_array_equal(qp.uba, np.tile(pb.x_upper[bounded], pb.N - 1))
    np.testing.assert_array_equal(qp.lbz, np.tile(pb.u_lower, pb.N))


def test_predicted_states_map_matches_a_simulation():
    rng = np.random.default_rng(1)
    pb = scenario2(W=rng.normal(size=(20, 2)))
    z, x0, load, w = (rng.normal(size=pb.N * pb.m), rng.normal(size=pb.n), rng.normal(size=pb.p),
                      rng.normal(size=(pb.N, pb.q)))
    xs = pb.predict(x0, load, z.reshape(pb.N, pb.m), w)
    theta = pb.theta(x0, load, w)
    for k in (0, 1, 7, pb.N):
        Gz, Gth = predicted_states(pb, k, rows=[0, 4, 9])
        np.testing.assert_allclose(Gz @ z + Gth @ theta, xs[k][[0, 4, 9]], rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- exogenous input
def folded(pb: MpcProblem) -> MpcProblem:
    """The problem with w(0..N-1) folded into the dynamics: a shift register xi of the
    future w's is appended to the state, x(k+1) = A x + B u + L l + W xi_0(k)."""
    n, N, q = pb.n, pb.N, pb.q
    na = n + N * q
    A = np.zeros((na, na))
    A[:n, :n] = pb.A
    A[:n, n:n + q] = pb.W
    A[n:na - q, n + q:] = np.eye((N - 1) * q)  # xi(k+1) = (w(k+1), ..., w(N-1), 0)
    pad = lambda M, cols: np.vstack((M, np.zeros((N * q, cols))))  # noqa: E731
    S = None
    if pb.terminal == "ellipsoid":  # xi(N) = 0 exactly, so its block of S changes nothing
        S = np.eye(na)
        S[:n, :n] = pb.S
    Q = np.zeros((na, na))
    Q[:n, :n] = pb.Q
    inf = np.full(N * q, np.inf)
    return MpcProblem(A=A, B=pad(pb.B, pb.m), L=pad(pb.L, pb.p), Q=Q, R=pb.R, N=N,
                      x_lower=np.concatenate((pb.x_lower, -inf)), x_upper=np.concatenate((pb.x_upper, inf)),
                      u_lower=pb.u_lower, u_upper=pb.u_upper, Ex=pad(pb.Ex, pb.p), Eu=pb.Eu,
                      terminal=pb.terminal, S=S, level=pb.level)


@pytest.mark.parametrize("mpc,level", [("MPCzero", 1.0), ("MPCfull", 1.0), ("MPCfull", 2e-4)])
def test_exogenous_input_equals_the_input_folded_into_the_dynamics(mpc, level):
    rng = np.random.default_rng(5)
    W = np.zeros((20, 2))
    W[1::4] = 0.03 * rng.normal(size=(5, 2))  # enters the frequencies, like a tie-line flow
    pb = scenario2(mpc, level=level, W=W)
    ctrl, ref = CentralizedMpc(pb), CentralizedMpc(folded(pb))
    paths, optimal = set(), 0
    for _ in range(10):
        x = rng.normal(size=pb.n) * np.tile([0.03, 0.05, 0.1, 0.1], 5)
        load = rng.uniform(-0.3, 0.3, pb.p)
        w = 0.15 * rng.normal(size=(pb.N, pb.q))
        got = ctrl.step(x, load, w)
        want = ref.step(np.concatenate((x, w.ravel())), load)
        assert got.status == want.status
        if got.status != "optimal":
            continue
        optimal += 1
        np.testing.assert_allclose(got.u_plan, want.u_plan, rtol=0, atol=1e-10)
        np.testing.assert_allclose(got.x_plan, want.x_plan[:, :pb.n], rtol=0, atol=1e-10)
        np.testing.assert_allclose(got.x_plan[0], x, rtol=0, atol=0)
        paths.add(got.path)
        if got.path == "socp" or ctrl.map.recent()[0]:
            paths.add("constrained")
    assert optimal >= 6 and "constrained" in paths  # some bound or the ellipsoid was active
    if level < 1.0:
        assert "socp" in paths


def test_exogenous_input_shape_is_checked_before_any_work():
    pb = scenario2(W=np.ones((20, 2)))
    ctrl = CentralizedMpc(pb)
    x, load = np.zeros(20), np.zeros(5)
    with pytest.raises(ModelError, match=r"w is missing but should have shape \(15, 2\)"):
        ctrl.step(x, load)
    with pytest.raises(ModelError, match=r"w has shape \(15, 3\) but should be \(15, 2\)"):
        ctrl.step(x, load, np.zeros((15, 3)))
    with pytest.raises(ValueError, match="finite"):
        ctrl.step(x, load, np.full((15, 2), np.nan))
    assert ctrl.status_counts == {}
    with pytest.raises(ModelError, match=r"w has shape \(15, 2\) but should be \(15, 0\)"):
        CentralizedMpc(scenario2()).step(x, load, np.zeros((15, 2)))


@pytest.mark.parametrize("cls", ["SparseMpc", "ClarabelMpc"])
def test_formulations_without_exogenous_input_refuse_one(cls):
    """The sparse formulation and the cvxpy reference do not model W w(k): refused, not ignored."""
    from pnsmpc.control.sparse import SparseMpc
    from support.cvxpy_reference import ClarabelMpc

    make = {"SparseMpc": SparseMpc, "ClarabelMpc": ClarabelMpc}[cls]
    with pytest.raises(ModelError, match=r"W has shape \(20, 2\) but should be \(20, 0\)"):
        make(scenario2(W=np.ones((20, 2))))


# --------------------------------------------------------------------------- the QP layer alone
from pnsmpc.qp.parametric import ParametricQp  # noqa: E402
from pnsmpc.qp.soft import SoftQp  # noqa: E402
from pnsmpc.qp.verified import VerifiedQpSolver  # noqa: E402


def toy_qp(**kw) -> ParametricQp:
    """min 1/2 |z - c theta|^2, c = (2, 1) unless F is given: H = I, F = -c."""
    data = dict(H=np.eye(2), F=np.array([[-2.0], [-1.0]]))
    data.update(kw)
    return ParametricQp(**data)


# Hand-derived (z, lam_x, lam_a, constraint of each active one-sided row: j < 2 bound j,
# 2 + i general row i). CasADi's convention: > 0 on an active upper side, < 0 on a lower one.
#  A: theta = 1, z1 <= 1 and z1 + z2 <= 1.5: both active, z = (1, 0.5); stationarity
#     z - c + lam_x + A'lam_a = 0 gives lam_a = 0.5 (z2), lam_x1 = 1 - lam_a = 0.5.
#  B: theta = -1, -0.5 <= z1 + z2: the projection of c = (-2, -1) onto z1 + z2 = -0.5 is
#     z = c + 1.25 (1, 1) = (-0.75, 0.25) (z1 >= -1 inactive), lam_a = -1.25.
#  C: theta = 1, c = (3, 1), z1 <= 1, z1 + z2 = theta: z = (1, 0), nu = 1 (z2), lam_x1 = 1.
TOY_CASES = {
    "bound_and_row": (dict(ubz=[1.0, np.inf], A=[[1.0, 1.0]], lba=[-np.inf], uba=[1.5]), 1.0,
                      (1.0, 0.5), (0.5, 0.0), (0.5,), {0, 2}),
    "row_lower_side": (dict(lbz=[-1.0, -np.inf], ubz=[1.0, np.inf], A=[[1.0, 1.0]], lba=[-0.5],
                            uba=[1.5]), -1.0, (-0.75, 0.25), (0.0, 0.0), (-1.25,), {2}),
    "equality": (dict(F=np.array([[-3.0], [-1.0]]), ubz=[1.0, np.inf], Aeq=[[1.0, 1.0]],
                      Eeq=[[1.0]]), 1.0, (1.0, 0.0), (1.0, 0.0), (1.0,), {0}),
}


@pytest.mark.parametrize("case", sorted(TOY_CASES))
def test_known_qp_solution_and_multipliers(case):
    data, theta, z, lam_x, lam_a, active = TOY_CASES[case]
    qp = toy_qp(**data)
    sol_solver = VerifiedQpSolver(qp)
    for path in ("qp", "active_set_map"):  # the second call is answered by the cached law
        sol = sol_solver.solve(np.array([theta]))
        assert sol.found and sol.status == "optimal" and sol.path == path
        np.testing.assert_allclose(sol.z, z, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sol.lam_x, lam_x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sol.lam_a, lam_a, rtol=0, atol=1e-12)
        assert set(qp.rows.source[list(sol.active)]) == active
        assert sol.kkt <= 1e-12
        assert qp.kkt_residual(np.array([theta]), sol.z, sol.lam_x, sol.lam_a) <= 1e-12


def test_kkt_residual_refuses_wrong_answers():
    data, theta, z, lam_x, lam_a = TOY_CASES["bound_and_row"][:5]
    qp, th = toy_qp(**data), np.array([theta])
    z, lam_x, lam_a = np.array(z), np.array(lam_x), np.array(lam_a)
    assert qp.kkt_residual(th, z, lam_x, lam_a) <= 1e-15
    assert qp.kkt_residual(th, np.array([0.9, 0.5]), lam_x, lam_a) >= 0.05  # feasible, not optimal
    assert qp.kkt_residual(th, z, lam_x, -lam_a) >= 0.5  # wrong side
    assert qp.kkt_residual(th, z + 0.1, lam_x, lam_a) >= 0.1  # infeasible


def test_infeasible_qp_gives_a_status_and_the_soft_layer_a_certificate():
    # z1 <= 1, z2 <= 0.5 but z1 + z2 >= 2: infeasible, least violation 0.5 at z = (1, 0.5).
    # DAQP's bare "-1" is not taken as a proof: the status stays "solver_failed".
    qp = toy_qp(ubz=[1.0, 0.5], A=[[1.0, 1.0]], lba=[2.0], uba=[np.inf])
    th = np.array([1.0])
    sol = VerifiedQpSolver(qp).solve(th)
    assert not sol.found and sol.z is None and sol.status == "solver_failed" and np.isinf(sol.kkt)
    soft = SoftQp(qp)
    res = soft.solve(th)
    assert res.found and res.verified
    np.testing.assert_allclose(res.z, [1.0, 0.5], rtol=0, atol=1e-9)
    assert res.max_slack == pytest.approx(0.5, abs=1e-8)
    bound = soft.violation_bound(th, res.lam_rows)  # weak duality: never above the LP optimum
    assert 0.5 - 1e-9 <= bound <= 0.5 + 1e-12
    assert soft.min_violation(th) == pytest.approx(0.5, abs=1e-8)  # Clarabel's phase-1 LP


def test_add_cost_on_extra_parameters_equals_the_closed_form():
    # 1/2|z - c|^2 + w/2 |z - d|^2 with d two new parameters: z = (c + w d) / (1 + w)
    qp = toy_qp().with_parameters(2)
    qp = qp.add_cost(np.eye(2), np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]), weight=3.0)
    d = np.array([0.4, -2.0])
    sol = VerifiedQpSolver(qp).solve(np.concatenate(([1.0], d)))
    np.testing.assert_allclose(sol.z, (np.array([2.0, 1.0]) + 3.0 * d) / 4.0, rtol=0, atol=1e-12)
    wide = qp.with_variables(1, lower=-1.0, upper=1.0)  # a free extra variable with zero cost
    assert wide.nz == 3 and wide.H[2, 2] == 0.0 and wide.ubz[2] == 1.0


def test_parametric_qp_validation_names_the_field():
    with pytest.raises(ModelError, match=r"F has shape \(3, 1\) but should be \(2, nth\)"):
        ParametricQp(H=np.eye(2), F=np.zeros((3, 1)))
    with pytest.raises(ModelError, match=r"A has shape \(1, 3\) but should be \(ng, 2\)"):
        toy_qp(A=np.zeros((1, 3)))
    with pytest.raises(ModelError, match="lbz/ubz"):
        toy_qp(lbz=[1.0, 0.0], ubz=[0.0, 0.0])


# --------------------------------------------------------------------------- reset
def test_reset_gives_the_steps_of_a_new_controller():
    pb = scenario2()
    points = []
    for i in range(6):  # a frequency deviation after which an angle bound becomes active
        x = np.zeros(pb.n)
        x[1 + 4 * (i % 5)] = 0.08 + 0.01 * i
        points.append((x, np.zeros(pb.p)))
    used = CentralizedMpc(pb)
    for x, load in points[::-1]:  # learn laws and warm starts on other points
        used.step(x, load)
    assert len(used.map.recent()) > 1
    used.reset()
    assert used.map.recent() == [()] and used.status_counts == {} and not any(used.path_counts.values())
    fresh = CentralizedMpc(pb)
    paths = []
    for x, load in points:
        a, b = used.step(x, load), fresh.step(x, load)
        assert (a.status, a.path) == (b.status, b.path)
        np.testing.assert_array_equal(a.u, b.u)
        paths.append(a.path)
    assert "qp" in paths  # a kept law would have answered these (path "active_set_map")


def test_soft_resolve_is_verified_and_agrees_with_clarabel():
    pb = scenario2()
    ctrl = CentralizedMpc(pb)
    x = np.zeros(pb.n)
    x[0] = 0.5  # beyond what the inputs can bring back in N steps
    st = ctrl.step(x, np.zeros(pb.p))
    assert st.status == "infeasible" and st.path == "soft_qp" and st.extras["soft_verified"]
    assert st.extras["min_violation"] > 1e-3  # a certified lower bound (weak duality)
    theta = pb.theta(x, np.zeros(pb.p))
    soft = SoftQp(ctrl.qp)
    verified, clarabel = soft.solve(theta), soft.fallback(theta)
    assert verified.verified and not clarabel.verified
    np.testing.assert_array_equal(verified.z, st.u_plan.ravel())
    np.testing.assert_allclose(verified.z, clarabel.z, rtol=0, atol=1e-5)  # Clarabel to its tolerance
    sol = verified.solution
    assert soft.soft.kkt_residual(theta, sol.z, sol.lam_x, sol.lam_a) <= 1e-8
    assert st.extras["min_violation"] <= soft.min_violation(theta) + 1e-9  # below the LP optimum


@pytest.mark.parametrize("mpc", ["MPCzero", "MPCfull"])
def test_exogenous_input_equals_the_opti_reference(mpc):
    # a second, independent formulation: casadi.Opti written from the problem statement
    from support.opti_reference import OptiReferenceMpc

    rng = np.random.default_rng(8)
    W = np.zeros((20, 2))
    W[1::4] = 0.03 * rng.normal(size=(5, 2))
    pb = scenario2(mpc, W=W)
    ctrl, opti = CentralizedMpc(pb), OptiReferenceMpc(pb)
    compared = 0
    for _ in range(6):
        x = rng.normal(size=pb.n) * np.tile([0.02, 0.04, 0.05, 0.05], 5)
        load = rng.uniform(-0.2, 0.2, pb.p)
        w = 0.1 * rng.normal(size=(pb.N, pb.q))
        got, want = ctrl.step(x, load, w), opti.step(x, load, w)
        assert got.status == want.status
        if got.status == "optimal":
            np.testing.assert_allclose(got.u, want.u, rtol=0, atol=1e-8)
            compared += 1
    assert compared >= 4
