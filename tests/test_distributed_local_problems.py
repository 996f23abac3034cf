"""An area's local problem as an MpcProblem: the condensing with exogenous decisions, tightened
bounds and a polytopic terminal set against CasADi's symbolic route, and the checks of bad input."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

import pnsmpc
from pnsmpc.distributed.common import dss_blocks, local_problem
from pnsmpc.errors import ModelError
from pnsmpc.mpc.condensed import build_condensed
from pnsmpc.mpc.problem import MpcProblem


@pytest.fixture(scope="module")
def scenario2():
    net = pnsmpc.load_scenario("scenario2")
    model = pnsmpc.discretize(pnsmpc.continuous_model(net), "Dss", net.Ts)
    return net, dss_blocks(model, net)


def area_problem(scenario2, i: int = 1, **kw) -> MpcProblem:
    """Area i's part of P^N with its neighbours' angles as the exogenous input (3 of them for i = 1)."""
    net, pm = scenario2
    b = pm.blocks[i]
    return local_problem(net, i, b.A_ii, b.B_i, b.L_i, b.theta_coupling(), **kw)


def symbolic(pb: MpcProblem, first: int) -> dict[str, np.ndarray]:
    """The QP in y = (u(0..N-1), w(first..N-1)) and p = (x0, load, w(0..first-1)) by CasADi's
    symbolic route: cost, predicted states and terminal state as expressions, differentiated."""
    n, m, p, N, q = pb.n, pb.m, pb.p, pb.N, pb.q
    y, par = ca.MX.sym("y", N * m + (N - first) * q), ca.MX.sym("p", n + p + first * q)
    load = par[n:n + p]
    w = [par[n + p + k * q:n + p + (k + 1) * q] if k < first else y[N * m + (k - first) * q:N * m + (k - first + 1) * q]
         for k in range(N)]
    xO, uO = ca.mtimes(ca.DM(pb.Ex), load), ca.mtimes(ca.DM(pb.Eu), load)
    x, cost, states = par[:n], 0, []
    for k in range(N):
        u = y[k * m:(k + 1) * m]
        cost += ca.bilin(ca.DM(pb.Q), x - xO, x - xO) + ca.bilin(ca.DM(pb.R), u - uO, u - uO)
        x = ca.mtimes(ca.DM(pb.A), x) + ca.mtimes(ca.DM(pb.B), u) + ca.mtimes(ca.DM(pb.L), load) \
            + ca.mtimes(ca.DM(pb.W), w[k])
        states.append(x)
    cost += ca.bilin(ca.DM(pb.S), x - xO, x - xO)
    grad = ca.gradient(cost, y)
    bounded = np.flatnonzero(np.isfinite(pb.x_lower) | np.isfinite(pb.x_upper))
    rows = ca.vertcat(*[states[k - 1][int(i)] for k in range(1, N) for i in bounded])
    d = x - xO
    exprs = [ca.jacobian(grad, y), ca.jacobian(grad, par), ca.jacobian(rows, y), ca.jacobian(rows, par),
             ca.jacobian(d, y), ca.jacobian(d, par)]
    vals = [np.array(v, dtype=float) for v in ca.Function("f", [y, par], exprs)(0, 0)]
    return dict(zip(("H", "F", "rows_y", "rows_p", "T", "Tp"), vals))


def assert_same(a: np.ndarray, b: np.ndarray, name: str) -> None:
    assert a.shape == b.shape, (name, a.shape, b.shape)
    assert np.abs(a - b).max(initial=0.0) <= 1e-12 * max(1.0, np.abs(b).max(initial=0.0)), name


@pytest.mark.parametrize("first,terminal", [(1, "zero"), (1, "ellipsoid"), (4, "zero"), (0, "ellipsoid")])
def test_exogenous_decisions_equal_the_symbolic_route(scenario2, first, terminal):
    S = np.diag([300.0, 20.0, 5.0, 1.0]) if terminal == "ellipsoid" else None
    pb = area_problem(scenario2, S=S)
    cq = build_condensed(pb, decide_w_from=first)
    ref, qp = symbolic(pb, first), cq.qp
    nd = (pb.N - first) * pb.q
    np.testing.assert_array_equal(cq.decided, pb.n + pb.p + pb.q * np.arange(first, pb.N).repeat(pb.q)
                                  + np.tile(np.arange(pb.q), pb.N - first))
    for name, got in (("H", qp.H), ("F", qp.F), ("rows_y", qp.A), ("rows_p", -qp.Ath), ("T", cq.T), ("Tp", cq.Tth)):
        assert_same(got, ref[name], name)
    if terminal == "zero":
        assert_same(qp.Aeq, ref["T"], "Aeq")
        assert_same(qp.Eeq, -ref["Tp"], "Eeq")
    else:
        assert qp.ne == 0
    assert np.all(np.isinf(qp.lbz[-nd:])) and np.all(np.isinf(qp.ubz[-nd:]))  # the copies are free
    np.testing.assert_array_equal(qp.ubz[:pb.N], np.full(pb.N, pb.u_upper[0]))


def test_tightened_bounds_and_the_polytope_equal_the_symbolic_route(scenario2):
    base = area_problem(scenario2, i=4)
    N, rng = base.N, np.random.default_rng(3)
    tx = np.zeros((N - 1, 4))
    tx[:, 0] = np.linspace(0.001, 0.05, N - 1)
    tu = np.linspace(0.0, 0.2, N)[:, None]
    Hf = rng.normal(size=(6, 4))
    pb = dataclasses.replace(base, terminal="polytope", S=np.eye(4), Hf=Hf, hf=np.linspace(0.1, 0.6, 6),
                             x_tightening=tx, u_tightening=tu)
    qp, ref = build_condensed(pb).qp, symbolic(pb, N)
    ns = N - 1  # the angle rows first, then the polytope's
    assert_same(qp.A[:ns], ref["rows_y"], "angle rows")
    np.testing.assert_allclose(qp.uba[:ns], 0.1 - tx[:, 0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(qp.lba[:ns], -0.1 + tx[:, 0], rtol=0, atol=1e-15)
    assert_same(qp.A[ns:], Hf @ ref["T"], "polytope rows")
    assert_same(qp.Ath[ns:], -Hf @ ref["Tp"], "polytope shift")
    np.testing.assert_array_equal(qp.uba[ns:], pb.hf)
    assert np.all(np.isinf(qp.lba[ns:]))
    np.testing.assert_allclose(qp.ubz, base.u_upper[0] - tu[:, 0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(qp.lbz, -base.u_upper[0] + tu[:, 0], rtol=0, atol=1e-15)
    assert_same(qp.H, ref["H"], "H")  # S is the terminal weight
    assert qp.ne == 0


def test_maps_in_the_qp_coordinates_follow_a_simulation(scenario2):
    """predicted(k) and the terminal map, with w(1..N-1) decided and trailing parameters, against pb.predict."""
    pb = area_problem(scenario2)
    cq = build_condensed(pb, decide_w_from=1).with_parameters(2)
    rng = np.random.default_rng(4)
    y, p = rng.normal(size=cq.qp.nz), rng.normal(size=cq.qp.nth)
    N, q = pb.N, pb.q
    w = np.vstack((p[5:5 + q], y[N:].reshape(N - 1, q)))
    xs = pb.predict(p[:4], p[4:5], y[:N, None], w)
    for k in (0, 1, 6, N):
        Gy, Gp = cq.predicted(k, [0, 3])
        np.testing.assert_allclose(Gy @ y + Gp @ p, xs[k][[0, 3]], rtol=0, atol=1e-13)
    xO = np.array([0.0, 0.0, p[4], p[4]])
    np.testing.assert_allclose(cq.T @ y + cq.Tth @ p, xs[N] - xO, rtol=0, atol=1e-13)
    with pytest.raises(ModelError, match=r"decide_w_from is 16 but should be an integer in 0\.\.15"):
        build_condensed(pb, decide_w_from=16)


def test_bad_tightening_or_terminal_polytope_is_named(scenario2):
    pb = area_problem(scenario2)
    N = pb.N
    cases = [
        (dict(x_tightening=np.zeros((N, 4))), r"x_tightening has shape \(15, 4\) but should be \(14, 4\)"),
        (dict(u_tightening=-np.ones((N, 1))), r"u_tightening should be >= 0 \(found -1\)"),
        (dict(u_tightening=np.ones((N, 1))), r"u_tightening\[0\] leaves no room between the bounds"),
        (dict(terminal="polytope"), "terminal 'polytope' needs Hf and hf"),
        (dict(terminal="polytope", Hf=np.eye(3), hf=np.ones(3)), r"Hf has shape \(3, 3\) but should be \(r, 4\)"),
        (dict(terminal="polytope", Hf=np.eye(4), hf=np.ones(3)), r"hf has shape \(3,\) but should be \(4,\)"),
        (dict(Hf=np.eye(4), hf=np.ones(4)), "Hf and hf belong to terminal 'polytope', not 'zero'"),
    ]
    for change, message in cases:
        with pytest.raises(ModelError, match=message):
            dataclasses.replace(pb, **change)
