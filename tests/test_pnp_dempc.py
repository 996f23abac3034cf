"""pnp-dempc: local tube ingredients checked independently, closed loops, plug-in and unplug."""

from __future__ import annotations

import functools
import itertools
from dataclasses import replace

import cvxpy as cp
import numpy as np
import pytest
from conftest import short_pnp
from scipy.optimize import linprog

from pnsmpc.control.protocol import STATUSES
from pnsmpc.distributed.common import dss_blocks
from pnsmpc.distributed.pnp_dempc import PnpDempc, local_data
from pnsmpc.errors import DesignError
from pnsmpc.model.continuous import continuous_model
from pnsmpc.model.discretize import discretize
from pnsmpc.network.events import Event, network_at, restrict
from pnsmpc.network.network import LoadStep
from pnsmpc.network.scenarios import load_scenario
from pnsmpc.sim.closed_loop import simulate_closed_loop


def controller(net):
    return PnpDempc(net, discretize(continuous_model(net), "Dss", net.Ts))


@functools.cache
def designed(number):
    """A controller of scenario ``number`` whose designs the tests only read (built once)."""
    net = load_scenario(number)
    return net, controller(net)


@pytest.fixture(scope="module")
def scenario2():
    return designed(2)


def test_tightening_equals_the_brute_force_support(scenario2):
    """sigma_x(k), sigma_v(k): max over every vertex sequence of the neighbours' angles (k = 1..3)."""
    net, ctrl = scenario2
    for area in (2, 5):
        loc = ctrl.local[area]
        d, des = loc.data, loc.design
        F = d.A + np.outer(d.b, des.K)
        corners = [np.array(s) for s in itertools.product((-1.0, 1.0), repeat=d.G.shape[1])]
        for k in (1, 2, 3):
            best_x = best_v = 0.0
            for seq in itertools.product(corners, repeat=k):
                e = sum(np.linalg.matrix_power(F, l) @ d.G @ seq[l] for l in range(k))
                best_x, best_v = max(best_x, abs(e[0])), max(best_v, abs(des.K.ravel() @ e))
            assert des.sigma_x[k] == pytest.approx(best_x, rel=1e-12)
            assert des.sigma_v[k] == pytest.approx(best_v, rel=1e-12)


def lp_max(H, h, r):
    res = linprog(-r, A_ub=np.vstack((H, -H)), b_ub=np.concatenate((h, h)), bounds=[(None, None)] * H.shape[1])
    assert res.status == 0
    return -res.fun


def test_terminal_set_is_robust_invariant_and_inside_the_tightened_constraints(scenario2):
    """For every row r of X_f: max r'F z over X_f + max r'w over F^N W <= h (exact, by LPs and vertices)."""
    net, ctrl = scenario2
    N = net.mpc.N
    for area, loc in ctrl.local.items():
        d, des = loc.data, loc.design
        F = d.A + np.outer(d.b, des.K)
        FN_G = np.linalg.matrix_power(F, N) @ d.G
        for r, h in zip(des.Hf, des.hf):
            lhs = lp_max(des.Hf, des.hf, F.T @ r) + np.abs(r @ FN_G).sum()
            assert lhs <= h * (1 + 1e-9), f"area {area}"
        assert lp_max(des.Hf, des.hf, np.eye(4)[0]) <= d.theta_max - des.sigma_x[N] + 1e-12
        assert lp_max(des.Hf, des.hf, des.K.ravel()) <= d.u_max - d.margin - des.sigma_v[N] + 1e-12


@pytest.mark.parametrize("number", [1, 2])
def test_decentralized_linear_law_is_stable(number):
    """The small-gain conclusion of the local tests, by eigenvalues: rho(A + B blkdiag(K_i)) < 1."""
    net, ctrl = designed(number)
    model = ctrl.model
    K = np.zeros((net.n_areas, net.n_states))
    for i, a in enumerate(net.area_ids):
        K[i, 4 * i:4 * i + 4] = ctrl.local[a].design.K
        assert max(ctrl.local[a].design.gain_x, ctrl.local[a].design.gain_v) <= 0.95
    assert np.abs(np.linalg.eigvals(model.A + model.B @ K)).max() < 1.0


@pytest.fixture(scope="module")
def run2(scenario2):
    net, ctrl = scenario2
    return simulate_closed_loop(net, ctrl)


def test_local_qp_equals_an_independent_cvxpy_formulation(scenario2, run2):
    """The local problem (an MpcProblem in u) against the tube MPC written in the decision
    c of ``v = K z + c`` (the prestabilized form of the paper), in cvxpy."""
    net, ctrl = scenario2
    k, area = 22, 2
    i = net.area_index(area)
    loc = ctrl.local[area]
    x_i, d = run2.x[k, 4 * i:4 * i + 4], run2.load[k, i]
    u_ours, status, _, _ = loc.control(x_i, d)
    assert status == "optimal"
    dat, des, N = loc.data, loc.design, net.mpc.N
    F = dat.A + np.outer(dat.b, des.K)
    z = cp.Variable((N + 1, 4))
    c = cp.Variable(N)
    Q, R = np.diag(net.mpc.Q), net.mpc.R
    cons = [z[0] == x_i - np.array([0, 0, d, d])]
    cost = 0
    for j in range(N):
        v = des.K.ravel() @ z[j] + c[j]
        cons += [z[j + 1] == F @ z[j] + dat.b * c[j], cp.abs(v + d) <= dat.u_max - des.sigma_v[j]]
        if j >= 1:
            cons.append(cp.abs(z[j][0]) <= dat.theta_max - des.sigma_x[j])
        cost += cp.quad_form(z[j], Q) + R * cp.square(v)
    cons.append(cp.abs(des.Hf @ z[N]) <= des.hf)
    cost += cp.quad_form(z[N], des.P)
    cp.Problem(cp.Minimize(cost), cons).solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10,
                                              tol_feas=1e-10)
    u_cvx = d + des.K.ravel() @ z.value[0] + c.value[0]
    assert u_ours == pytest.approx(u_cvx, abs=1e-6)


def test_closed_loop_is_deterministic_and_recorded(scenario2, run2):
    net, _ = scenario2
    a, b = run2, simulate_closed_loop(net, controller(net))
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)
    assert len(a.status) == net.Tsim and set(a.status) <= set(STATUSES)
    assert a.all_optimal
    assert np.all(np.abs(a.u) <= net.u_max)
    assert np.all(np.abs(a.x[:, net.theta_indices()]) <= net.theta_max)


def test_tightening_respected_in_closed_loop_on_the_prediction_model():
    """Plant = the Dss model (the guarantee's setting), stressed: angles close to their bound.

    Every step stays feasible and optimal, |dtheta_i| <= theta_max_i at every sample, and each
    area's one-step prediction error is the neighbours' coupling, inside the sigma_x(1) band.
    """
    base = load_scenario(1)
    steps = tuple(LoadStep(0, a.id, 0.1 * (-1) ** k) for k, a in enumerate(base.areas))  # constant loads
    net = replace(base, areas=tuple(replace(a, theta_max=0.012) for a in base.areas), Tsim=40, load_steps=steps)
    ctrl = controller(net)
    model = ctrl.model
    x = np.zeros(net.n_states)
    x[net.theta_indices()] = [0.009, -0.009, 0.009, -0.009]
    loads = net.load_profile()
    for k in range(net.Tsim):
        step = ctrl.step(x, loads[k])
        assert step.status == "optimal", (k, step.extras["area_status"])
        x_next = model.A @ x + model.B @ step.u + model.L @ loads[k]
        for i, a in enumerate(net.area_ids):
            loc = ctrl.local[a]
            own = loc.data.A @ x[4 * i:4 * i + 4] + loc.data.b * step.u[i] + model.L[4 * i:4 * i + 4, i] * loads[k, i]
            w = x_next[4 * i:4 * i + 4] - own  # the coupling that acted
            assert abs(w[0]) <= loc.design.sigma_x[1] + 1e-12
        x = x_next
        assert np.all(np.abs(x[net.theta_indices()]) <= net.theta_max + 1e-12)
        assert np.all(np.abs(step.u) <= net.u_max)


def test_pnp_events_redesign_only_the_neighbourhood():
    net = load_scenario("pnp")
    ctrl = controller(network_at(net, 0))
    before = dict(ctrl.local)
    out = ctrl.handle_event(Event(50, "plug_in", 5), network_at(net, 50))
    assert out["accepted"] and out["redesigned"] == [2, 4, 5]
    assert ctrl.local[1] is before[1] and ctrl.local[3] is before[3]
    mid = dict(ctrl.local)
    out = ctrl.handle_event(Event(100, "unplug", 4), network_at(net, 100))
    assert out["accepted"] and set(out["redesigned"]) <= {3, 5}
    assert ctrl.local[1] is mid[1] and ctrl.local[2] is mid[2] and 4 not in ctrl.local
    assert ctrl.network.area_ids == (1, 2, 3, 5)
    # the areas kept are exactly the ones whose local data did not change
    blocks = dss_blocks(ctrl.model, ctrl.network)
    for a in (1, 2):
        assert local_data(ctrl.network, blocks, a).same_as(mid[a].data)
    assert not local_data(ctrl.network, blocks, 3).same_as(mid[3].data)


def uncertifiable_pnp():
    """pnp (in 15 samples) with area 5's input bound too small for the coupling it receives."""
    net = short_pnp()
    return replace(net, areas=tuple(replace(a, u_max=0.02) if a.id == 5 else a for a in net.areas),
                   load_steps=tuple(s for s in net.load_steps if s.area != 5))


def test_plug_in_that_cannot_be_certified_is_refused_and_the_run_goes_on():
    net = uncertifiable_pnp()
    with pytest.raises(DesignError, match="area 5"):
        controller(restrict(net, (1, 2, 3, 4, 5)))  # area 5 alone cannot pass the local test
    res = simulate_closed_loop(net, controller(network_at(net, 0)))
    first, second = res.events
    assert (first["action"], first["area"], first["accepted"]) == ("plug_in", 5, False)
    assert "plug-in test failed" in first["reason"] and "area 5" in first["reason"]
    assert first["redesigned"] == []
    assert not res.present[:, 4].any() and np.isnan(res.u[:, 4]).all()
    assert (second["action"], second["area"], second["accepted"]) == ("unplug", 4, True)
    assert res.present[10:, :3].all() and not res.present[10:, 3].any()
    assert len(res.status) == net.Tsim and np.isfinite(res.eta)
