"""Decentralized and Jacobi closed loops: deterministic, statuses and communication recorded."""

from __future__ import annotations

import numpy as np
import pytest

import pnsmpc
from pnsmpc import factory
from pnsmpc.control.protocol import STATUSES
from pnsmpc.distributed.common import dss_blocks
from pnsmpc.distributed.decentralized import decentralized_area_model
from pnsmpc.errors import ControllerConfigError, ModelError
from pnsmpc.factory import make_controller
from pnsmpc.model.continuous import continuous_model
from pnsmpc.model.discretize import DiscreteModel


@pytest.mark.parametrize("kind", ["decentralized", "jacobi"])
def test_closed_loop_deterministic_with_statuses(kind):
    net = pnsmpc.load_scenario("scenario1")
    runs = [pnsmpc.simulate_closed_loop(net, make_controller(net, "Dss", "zero", controller=kind))
            for _ in range(2)]
    a, b = runs
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.x, b.x)
    assert a.eta == b.eta and a.status == b.status
    assert len(a.status) == net.Tsim and all(s in STATUSES for s in a.status)
    assert np.all(np.abs(a.u) <= net.u_max)
    c = a.communication
    degree = np.array([len(net.neighbours(i)) for i in range(net.n_areas)])
    if kind == "decentralized":
        assert c.floats.sum() == 0 and c.rounds.sum() == 0
    else:  # default 2 rounds: the first message and one plan, N floats each per neighbour
        np.testing.assert_array_equal(c.floats, np.tile(degree * 2 * net.mpc.N, (net.Tsim, 1)))
    assert a.controller == f"{kind} MPCzero"


def test_decentralized_model_is_the_area_with_its_flow_as_input():
    """(A_ii + c e_theta') x_i - (c/P_i) f_i equals the coupled right-hand side, for any state."""
    net = pnsmpc.load_scenario("scenario2")
    cont = continuous_model(net)
    rng = np.random.default_rng(1)
    x = rng.normal(size=net.n_states)
    for i in range(net.n_areas):
        rows = slice(4 * i, 4 * i + 4)
        flow = sum(P * (x[4 * i] - x[4 * j]) for j, P in net.neighbours(i))
        coupled = cont.A[rows] @ x
        A, b, l, g = decentralized_area_model(cont, net, i, 1e-9)  # ~ identity + Ts * rhs
        own = ((A - np.eye(4)) @ x[rows] + g * flow) / 1e-9
        np.testing.assert_allclose(own, coupled, rtol=1e-5, atol=1e-6)


def test_registry_refuses_bad_requests():
    net = pnsmpc.load_scenario("scenario1")
    with pytest.raises(ControllerConfigError, match="supports zero, diag"):
        make_controller(net, "Dss", "full", controller="admm")
    with pytest.raises(ControllerConfigError, match="Dss partition"):
        make_controller(net, "D", "zero", controller="jacobi")
    with pytest.raises(ControllerConfigError, match="unknown key"):
        make_controller(net, "Dss", "zero", controller="admm", options={"rhoo": 1.0})
    with pytest.raises(ControllerConfigError, match="rounds"):
        make_controller(net, "Dss", "zero", controller="jacobi", options={"rounds": 0})
    assert factory.supported_mpc("admm") == ("zero", "diag")


def test_blocks_of_a_dense_model_equal_the_partition_and_bad_models_are_refused():
    """dss_blocks reads the model's partition, or cuts the same blocks from dense matrices; a
    model that couples non-neighbours, or is not Dss, is refused before any work."""
    net = pnsmpc.load_scenario("scenario2")
    model = pnsmpc.discretize(continuous_model(net), "Dss", net.Ts)
    dense = DiscreteModel(model.A, model.B, model.L, net.Ts, "Dss")
    assert model.partition is not None and dense.partition is None
    for a, b in zip(dss_blocks(model, net).blocks, dss_blocks(dense, net).blocks):
        assert a.area_id == b.area_id and a.neighbours == b.neighbours
        for x, y in ((a.A_ii, b.A_ii), (a.B_i, b.B_i), (a.L_i, b.L_i), (a.theta_coupling(), b.theta_coupling())):
            np.testing.assert_array_equal(x, y)
    A = model.A.copy()
    A[0, 4 * 2] = 1e-3  # area 1 coupled to area 3, which it has no tie with
    with pytest.raises(ModelError, match="outside the area blocks"):
        dss_blocks(DiscreteModel(A, model.B, model.L, net.Ts, "Dss"), net)
    A = model.A.copy()
    A[1, 4 * 1 + 1] = 1e-3  # area 1's rows read area 2's speed, not only its angle
    with pytest.raises(ModelError, match="other than its angle"):
        dss_blocks(DiscreteModel(A, model.B, model.L, net.Ts, "Dss"), net)
    with pytest.raises(ModelError, match="expected 'Dss'"):
        dss_blocks(pnsmpc.discretize(continuous_model(net), "D", net.Ts), net)


@pytest.mark.parametrize("kind,mpc", [("decentralized", "zero"), ("jacobi", "zero"), ("pnp-dempc", "diag")])
def test_a_load_beyond_an_input_bound_is_infeasible_load(kind, mpc):
    """As the centralized controller and admm: an area's u_i^O = dP_L_i beyond u_max_i is infeasible_load."""
    net = pnsmpc.load_scenario("scenario1")
    ctrl = pnsmpc.make_controller(net, "Dss", mpc, controller=kind)
    x = np.full(net.n_states, 0.001)
    load = np.full(net.n_areas, 0.05)
    load[2] = 0.5 * net.u_max[2]
    assert ctrl.step(x, load).status == "optimal"
    load[2] = -1.05 * net.u_max[2]  # area 3's equilibrium input is beyond its bound
    got = ctrl.step(x, load)
    assert got.status == "infeasible_load"
    assert got.extras["reason"].startswith("equilibrium input") and "area(s) 3 (" in got.extras["reason"]
    assert np.all(np.abs(got.u) <= net.u_max)
