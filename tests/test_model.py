"""Continuous-time model assembled from CasADi area models vs. the benchmark's Ac, Bc, Lc."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from conftest import SCENARIOS

from pnsmpc.model.area import area_function
from pnsmpc.model.continuous import continuous_model, network_rhs
from pnsmpc.network.network import Area, Network, TieLine
from pnsmpc.network.scenarios import load_scenario
from pnsmpc.network.synthetic import synthetic_network


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_continuous_model_matches_reference(reference, scenario):
    # Ac, Lc of the benchmark's dataSim.mat (any of the six files of the scenario)
    ref = reference[f"{scenario}/D_MPCzero"]
    model = continuous_model(load_scenario(scenario))
    np.testing.assert_allclose(model.A, ref["Ac"], rtol=0, atol=1e-13)
    np.testing.assert_allclose(model.L, ref["Lc"], rtol=0, atol=1e-15)
    net = load_scenario(scenario)
    # Bc has 1/Tg_i at the dP_v row of each area (paper eq. 2)
    expected_B = np.zeros_like(model.B)
    for i, a in enumerate(net.areas):
        expected_B[4 * i + 3, i] = 1.0 / a.Tg
    np.testing.assert_allclose(model.B, expected_B, rtol=0, atol=1e-15)


def test_area_function_matches_paper_matrices():
    # paper eq. (2), one area with two neighbours, written out by hand
    H, R, D, Tt, Tg, P = 10.0, 0.0625, 0.9, 0.4, 0.1, np.array([4.0, 2.0])
    f = area_function(2)
    x, u, pl, th = ca.SX.sym("x", 4), ca.SX.sym("u"), ca.SX.sym("pl"), ca.SX.sym("th", 2)
    xdot = f(x, u, pl, th, H, R, D, Tt, Tg, P)
    J = ca.Function("J", [], [ca.jacobian(xdot, ca.vertcat(x, u, pl, th))])()["o0"]
    Aii = np.array([[0, 1, 0, 0], [-P.sum() / (2 * H), -D / (2 * H), 1 / (2 * H), 0],
                    [0, 0, -1 / Tt, 1 / Tt], [0, -1 / (R * Tg), 0, -1 / Tg]])
    expected = np.hstack([Aii, [[0], [0], [0], [1 / Tg]], [[0], [-1 / (2 * H)], [0], [0]],
                          np.array([[0, 0], P / (2 * H), [0, 0], [0, 0]])])
    np.testing.assert_allclose(np.array(J), expected, rtol=1e-15, atol=0)


def test_isolated_area_and_arbitrary_topology():
    areas = tuple(Area(id=i, H=5.0 + i, R=0.05, D=0.8, Tt=0.5, Tg=0.2, u_max=0.5) for i in (7, 3, 9))
    net = Network(name="triangle", areas=areas, ties=(TieLine((7, 3), 1.5), TieLine((9, 7), 2.5)))
    A = continuous_model(net).A
    # area 3 (position 1) is tied to area 7 (position 0) only; the Laplacian rows sum to zero
    assert A[5, 8] == 0.0
    np.testing.assert_allclose(A[1, [0, 4, 8]], np.array([-4.0, 1.5, 2.5]) / (2 * 12.0))
    np.testing.assert_allclose(A[1::4, 0::4].sum(axis=1), 0.0, atol=1e-15)
    single = Network(name="alone", areas=areas[:1])
    assert continuous_model(single).A[1, 0] == 0.0


def _per_area_rhs(net):
    # the previous network function: one area function call per area, in state order
    x, u, load = ca.SX.sym("x", net.n_states), ca.SX.sym("u", net.n_areas), ca.SX.sym("dP_L", net.n_areas)
    blocks = []
    for i, a in enumerate(net.areas):
        nb = net.neighbours(i)
        theta_nb = ca.vertcat(*[x[4 * j] for j, _ in nb]) if nb else ca.SX(0, 1)
        P = ca.DM([P for _, P in nb]) if nb else ca.DM(0, 1)
        blocks.append(area_function(len(nb))(x[4 * i : 4 * i + 4], u[i], load[i], theta_nb,
                                             a.H, a.R, a.D, a.Tt, a.Tg, P))
    return ca.Function("network", [x, u, load], [ca.vertcat(*blocks)])


def _dense_mx_jacobians(net):
    # the previous implementation: dense Jacobians of the network function called on MX symbols
    rhs = _per_area_rhs(net)
    x, u, load = (ca.MX.sym(name, rhs.size1_in(k)) for k, name in enumerate(("x", "u", "dP_L")))
    xdot = rhs(x, u, load)
    jac = ca.Function("network_jacobians", [x, u, load], [ca.jacobian(xdot, v) for v in (x, u, load)])
    return [np.array(ca.densify(J)) for J in jac(*[np.zeros(rhs.size1_in(k)) for k in range(3)])]


@pytest.mark.parametrize("net", [load_scenario(s) for s in SCENARIOS] + [synthetic_network(20, seed=3),
                                                                          synthetic_network(30, "grid", seed=1)],
                         ids=lambda n: n.name)
def test_sparse_model_is_bit_identical_to_dense_jacobians(net):
    model = continuous_model(net)
    for name, J in zip("ABL", _dense_mx_jacobians(net)):
        np.testing.assert_array_equal(getattr(model, name), J, err_msg=name)
        np.testing.assert_array_equal(getattr(model, f"{name}_sparse").toarray(), J, err_msg=name)
    # the symbolic rhs (built on demand) is the same linear map
    rng = np.random.default_rng(1)
    x, u, w = rng.normal(size=net.n_states), rng.normal(size=net.n_areas), rng.normal(size=net.n_areas)
    np.testing.assert_allclose(np.array(model.rhs(x, u, w)).ravel(), model.A @ x + model.B @ u + model.L @ w,
                               rtol=0, atol=1e-13)
    np.testing.assert_array_equal(np.array(model.rhs(x, u, w)), np.array(_per_area_rhs(net)(x, u, w)))
    assert model.rhs.name() == network_rhs(net).name() == "network"


def test_partition_blocks_follow_the_paper():
    net = load_scenario("scenario3")
    pm = continuous_model(net).partition
    for i, a in enumerate(net.areas):
        P = dict(net.neighbours(i))
        Aii = np.array([[0, 1, 0, 0], [-sum(P.values()) / (2 * a.H), -a.D / (2 * a.H), 1 / (2 * a.H), 0],
                        [0, 0, -1 / a.Tt, 1 / a.Tt], [0, -1 / (a.R * a.Tg), 0, -1 / a.Tg]])
        np.testing.assert_allclose(pm.A_ii(i), Aii, rtol=1e-15, atol=0)
        np.testing.assert_allclose(pm.B_i(i)[:, 0], [0, 0, 0, 1 / a.Tg], rtol=1e-15, atol=0)
        np.testing.assert_allclose(pm.L_i(i)[:, 0], [0, -1 / (2 * a.H), 0, 0], rtol=1e-15, atol=0)
        assert list(pm.A_ij(i)) == list(P)
        for j, Aij in pm.A_ij(i).items():
            expected = np.zeros((4, 4))
            expected[1, 0] = P[j] / (2 * a.H)
            np.testing.assert_allclose(Aij, expected, rtol=1e-15, atol=0)
