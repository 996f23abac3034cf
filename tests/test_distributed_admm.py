"""ADMM (cooperative distributed MPC) against the centralized optimum, its statuses, its
communication and its local terminal sets."""

from __future__ import annotations

from types import SimpleNamespace

import cvxpy as cp
import numpy as np
import pytest

import pnsmpc
from pnsmpc.control.protocol import STATUSES
from pnsmpc.distributed.admm import AdmmMpc, AdmmOptions, area_terminal
from pnsmpc.factory import make_controller
from pnsmpc.network.synthetic import synthetic_network

TIGHT = AdmmOptions(rho=1000.0, eps_primal=1e-11, eps_dual=1e-11, max_iterations=5000)


def _random_states(net, rng, count):
    """States near the operating range (|theta| ~ 0.01) and loads within the benchmark's."""
    for _ in range(count):
        x = rng.normal(size=net.n_states) * np.tile([0.01, 0.005, 0.05, 0.05], net.n_areas)
        yield x, rng.uniform(-0.15, 0.15, net.n_areas)


@pytest.mark.parametrize("net", [pnsmpc.load_scenario("scenario2"), synthetic_network(10, seed=3)],
                         ids=lambda n: n.name)
def test_tight_admm_equals_centralized_optimum(net):
    cent = make_controller(net, "Dss", "zero")
    admm = AdmmMpc(net, cent.spec.model, TIGHT)
    N, M = net.mpc.N, net.n_areas
    for x, load in _random_states(net, np.random.default_rng(7), 2):
        ref = cent.step(x, load)
        assert ref.status == "optimal"
        admm.reset()
        got = admm.step(x, load)
        assert got.status == "optimal" and got.extras["stop"] == "converged"
        np.testing.assert_allclose(got.u, ref.u, rtol=0, atol=1e-6)
        # the whole plan, not just u(0)
        plan = np.array([a.y[:N] for a in admm.areas]).T.ravel()
        np.testing.assert_allclose(plan, cent._plan, rtol=0, atol=1e-6)
        assert got.extras["floats"].shape == (M,)


def test_max_iterations_is_reported_not_optimal():
    net = pnsmpc.load_scenario("scenario2")
    ctrl = make_controller(net, "Dss", "zero", controller="admm", options={"max_iterations": 2,
                                                                           "eps_primal": 1e-12})
    step = ctrl.step(np.full(net.n_states, 0.01), np.full(net.n_areas, 0.1))
    assert step.status == "solver_failed" and step.extras["reason"] == "max_iterations"
    assert step.extras["stop"] == "max_iterations" and step.extras["iterations"] == 2
    assert np.all(np.abs(step.u) <= net.u_max)


def test_communication_counts_follow_the_protocol():
    """First round N floats per neighbour, then 2 rounds of N-1 floats per neighbour per iteration."""
    net = pnsmpc.load_scenario("scenario1")
    ctrl = make_controller(net, "Dss", "zero", controller="admm")
    step = ctrl.step(np.full(net.n_states, 0.01), np.full(net.n_areas, 0.1))
    N, it = net.mpc.N, step.extras["iterations"]
    degree = np.array([len(net.neighbours(i)) for i in range(net.n_areas)])
    np.testing.assert_array_equal(step.extras["floats"], degree * (N + 2 * it * (N - 1)))
    np.testing.assert_array_equal(step.extras["messages"], degree * (1 + 2 * it))
    assert step.extras["rounds"] == 1 + 2 * it and step.extras["reduction_floats"] == 2 * net.n_areas * it


@pytest.fixture(scope="module")
def diag3():
    """admm MPCdiag on scenario 3 (the whole network's block-diagonal design)."""
    net = pnsmpc.load_scenario("scenario3")
    return net, make_controller(net, "Dss", "diag", controller="admm")


def test_local_ellipsoid_solve_matches_clarabel(diag3):
    """A local QP whose terminal ellipsoid is active at the area's level (the SOCP path), vs cvxpy."""
    _, ctrl = diag3
    area = ctrl.areas[1]
    solver = area.solver
    qp, cq = solver.condensed.qp, solver.condensed
    rng = np.random.default_rng(5)
    p = rng.normal(size=qp.nth) * 0.01
    p[:4] = [0.02, 0.005, 0.05, 0.05]
    free = solver.solve(p, np.inf)
    assert free.found and free.path != "socp"
    level = 0.25 * solver.terminal_value(free.z, p)  # the ellipsoid is active at this level
    sol = solver.solve(p, level)
    assert sol.found and sol.path == "socp" and sol.kkt <= 1e-8 and sol.extras["mu"] > 0
    yv = cp.Variable(qp.nz)
    d = cq.T @ yv + cq.Tth @ p
    L = np.linalg.cholesky(area.S)
    h = np.abs(qp.H).max()  # scaled objective and terminal row, for Clarabel's accuracy
    rows = qp.rows
    prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(yv, cp.psd_wrap(qp.H / h)) + (qp.F @ p / h) @ yv),
                      [rows.Ain @ yv <= rows.b0 + rows.bth @ p, qp.Aeq @ yv == qp.Eeq @ p,
                       cp.sum_squares(L.T @ d / np.sqrt(level)) <= 1.0])
    prob.solve(solver=cp.CLARABEL)
    assert prob.status == "optimal"
    np.testing.assert_allclose(sol.z, yv.value, rtol=0, atol=1e-5)
    ours = (0.5 * sol.z @ qp.H @ sol.z + (qp.F @ p) @ sol.z) / h
    assert ours <= prob.value + 1e-7 * max(1.0, abs(prob.value))
    assert solver.terminal_value(sol.z, p) == pytest.approx(level, rel=1e-8)


def test_diag_local_levels_never_sum_above_the_network_level(diag3):
    net, ctrl = diag3
    result = pnsmpc.simulate_closed_loop(net, ctrl)
    assert sum(a.level for a in ctrl.areas) <= ctrl.spec.terminal.level * (1.0 + 1e-12)
    assert min(a.level for a in ctrl.areas) < ctrl.spec.terminal.level / net.n_areas  # the levels did move
    assert result.status == ["optimal"] * net.Tsim and all(s in STATUSES for s in result.status)
    assert result.communication is not None and result.communication.iterations.shape == (net.Tsim,)


def test_area_terminal_reads_dense_and_by_id_designs_alike(diag3):
    """The per-area S_i, K_i of a dense block-diagonal design and of one keyed by area id agree."""
    net, ctrl = diag3
    dense = ctrl.spec.terminal
    rows = [slice(4 * i, 4 * i + 4) for i in range(net.n_areas)]
    by_id = SimpleNamespace(S={a: dense.S[r, r] for a, r in zip(net.area_ids, rows)},
                            K={a: dense.K[i:i + 1, r] for i, (a, r) in enumerate(zip(net.area_ids, rows))},
                            network_level=dense.level)
    for got, ref in zip(area_terminal(by_id, net), area_terminal(dense, net)):
        if isinstance(got, float):
            assert got == ref
        else:
            for g, r in zip(got, ref):
                np.testing.assert_array_equal(g, r)
    # the blocks are the ones the controller's areas use, and the off-diagonal blocks are zero
    for area, r in zip(ctrl.areas, rows):
        np.testing.assert_array_equal(area.S, dense.S[r, r])
    off = dense.S.copy()
    for r in rows:
        off[r, r] = 0.0
    assert np.abs(off).max() == 0.0
