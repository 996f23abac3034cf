"""An area without ties is a local problem without neighbours: every distributed controller
runs it, on a fixed network and after an unplug that isolates an area, and where the scheme is
exact its inputs are the centralized optimum's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import pnsmpc
from pnsmpc import factory, make_controller
from pnsmpc.control.centralized import CentralizedMpc
from pnsmpc.mpc.problem import mpc_problem
from pnsmpc.network.events import Event, network_at
from pnsmpc.network.network import LoadStep, Network, TieLine

TIGHT = {"eps_primal": 1e-11, "eps_dual": 1e-11, "max_iterations": 5000}
UNPLUG = Event(10, "unplug", 2)  # scenario 1 is the chain 1-2-3-4: area 1 is left alone


def three_areas() -> Network:
    """Scenario 1's areas 1, 2, 3 with the tie 1-2 only: area 3 has no tie-line."""
    s1 = pnsmpc.load_scenario("scenario1")
    return Network(name="three_areas", areas=s1.areas[:3], ties=(TieLine((1, 2), 4.0),), Tsim=30,
                   load_steps=(LoadStep(3, 1, 0.15), LoadStep(6, 3, -0.12), LoadStep(12, 2, 0.1)))


def isolating_unplug() -> Network:
    """Scenario 1, 30 samples, area 2 unplugged at t = 10."""
    s1 = pnsmpc.load_scenario("scenario1")
    return dataclasses.replace(s1, name="isolating_unplug", Tsim=30, events=(UNPLUG,),
                               load_steps=tuple(s for s in s1.load_steps if s.time < 30))


def _states(net, seed, count=2):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield rng.normal(size=net.n_states) * 0.01, rng.uniform(-0.15, 0.15, net.n_areas)


RUNS = [("decentralized", "zero"), ("jacobi", "zero"), ("admm", "zero"), ("admm", "diag"), ("pnp-dempc", "diag")]


@pytest.mark.parametrize("kind,mpc", RUNS)
def test_closed_loop_on_a_network_with_an_area_without_ties(kind, mpc):
    net = three_areas()
    res = pnsmpc.simulate_closed_loop(net, make_controller(net, "Dss", mpc, controller=kind))
    assert res.failure is None and res.status == ["optimal"] * net.Tsim
    assert not res.communication.floats[:, 2].any()  # nobody to talk to
    assert np.all(np.abs(res.u) <= net.u_max)


def test_the_area_without_ties_gets_its_part_of_the_centralized_optimum():
    """P^N is separable there: decentralized and Jacobi give area 3 exactly the centralized input,
    tight ADMM every area's; pnp-dempc sees no disturbance (no tightening)."""
    net = three_areas()
    cent = make_controller(net, "Dss", "zero")
    local = {k: make_controller(net, "Dss", "zero", controller=k) for k in ("decentralized", "jacobi")}
    admm = make_controller(net, "Dss", "zero", controller="admm", options=TIGHT)
    for x, load in _states(net, 5):
        want = cent.step(x, load)
        assert want.status == "optimal"
        for ctrl in local.values():
            got = ctrl.step(x, load)
            assert got.status == "optimal" and abs(got.u[2] - want.u[2]) <= 1e-9
        admm.reset()
        got = admm.step(x, load)
        assert got.status == "optimal" and got.extras["stop"] == "converged"
        np.testing.assert_allclose(got.u, want.u, rtol=0, atol=1e-6)
    lone = make_controller(net, "Dss", "diag", controller="pnp-dempc").local[3].design
    assert not lone.sigma_x.any() and not lone.sigma_v.any()


def _centralized_after(ctrl, after):
    """The centralized MPC of the new topology: MPCzero, or the admm's own S and network level."""
    if ctrl.spec.mpc == "zero":
        return make_controller(after, "Dss", "zero")
    return CentralizedMpc(mpc_problem(after, ctrl.spec.model, ctrl.spec.S, ctrl.spec.terminal.network_level))


@pytest.mark.parametrize("mpc", ["zero", "diag"])
def test_admm_after_an_unplug_that_isolates_an_area_equals_the_centralized_optimum(mpc):
    net = isolating_unplug()
    opts = dict(factory.event_options("admm", mpc) or {}, **TIGHT)
    ctrl = make_controller(network_at(net, 0), "Dss", mpc, controller="admm", options=opts)
    ctrl.step(np.full(net.n_states, 0.002), net.load_profile()[1])
    after = network_at(net, UNPLUG.time)
    out = ctrl.handle_event(UNPLUG, after)
    assert out["accepted"] and out["redesigned"] == [1, 3]  # the former neighbours of area 2
    assert ctrl.areas[0].neighbours == () and ctrl.areas[0].d == 0
    ref = _centralized_after(ctrl, after)
    for x, load in _states(after, 8):
        got, want = ctrl.step(x, load), ref.step(x, load)
        assert got.status == "optimal" and want.status == "optimal" and got.extras["stop"] == "converged"
        np.testing.assert_allclose(got.u, want.u, rtol=0, atol=1e-6)


@pytest.mark.parametrize("kind,mpc", RUNS)
def test_closed_loop_through_an_unplug_that_isolates_an_area(kind, mpc):
    net = isolating_unplug()
    ctrl = make_controller(network_at(net, 0), "Dss", mpc, controller=kind, options=factory.event_options(kind, mpc))
    res = pnsmpc.simulate_closed_loop(net, ctrl)
    assert res.failure is None and res.status == ["optimal"] * net.Tsim
    (event,) = res.events
    assert event["accepted"] and "2 parts: [1], [3, 4]" in event["note"]
    # local redesign (the former neighbours of area 2), or a new controller for every area
    assert event["redesigned"] == ([1, 3] if kind in ("admm", "pnp-dempc") else [1, 3, 4])
    assert not res.communication.floats[UNPLUG.time:, 0].any()  # area 1 is alone from then on
