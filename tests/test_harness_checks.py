"""The closed loop trusts no controller and no plant: every step is checked, a failure ends the run."""

from __future__ import annotations

import numpy as np
import pytest

import pnsmpc
from pnsmpc.control.protocol import ControlStep
from pnsmpc.errors import PlantError
from pnsmpc.model.plant import ExactPlant, Plant, SampledPlant
from pnsmpc.sim.checks import StepFailure, checked_step
from pnsmpc.sim.results import load_mat, save_mat


class Scripted:
    """u = clipped load at every step, except ``bad(k, u)`` at step ``at``."""

    def __init__(self, network, at, bad):
        self.u_max, self.at, self.bad, self.k = network.u_max, at, bad, 0

    def step(self, x, load):
        k, self.k = self.k, self.k + 1
        u = np.clip(load, -self.u_max, self.u_max)
        if k == self.at:
            return self.bad(u)
        return ControlStep(u=u, status="optimal", solve_time=0.0, path="scripted")


def _raise(u):
    raise ZeroDivisionError("the controller divided by zero")


BAD = {
    "exception": (_raise, "ZeroDivisionError: the controller divided by zero"),
    "not_a_control_step": (lambda u: u, "returned a ndarray, expected a pnsmpc.ControlStep"),
    "none": (lambda u: None, "returned a NoneType"),
    "shape": (lambda u: ControlStep(u=u[:2], status="optimal", solve_time=0.0, path="x"), "shape (2,) but should be (4,)"),
    "non_finite": (lambda u: ControlStep(u=np.r_[u[:3], np.inf], status="optimal", solve_time=0.0, path="x"),
                   "u[3] = inf (area 4) is not finite"),
    "nan": (lambda u: ControlStep(u=np.r_[np.nan, u[1:]], status="optimal", solve_time=0.0, path="x"), "u[0] = nan"),
    "input_bound": (lambda u: ControlStep(u=np.r_[u[0], 0.65 + 1e-6, u[2:]], status="optimal", solve_time=0.0,
                                          path="x"), "u[1] = 0.650001 is beyond u_max = 0.65 of area 2"),
    "unknown_status": (lambda u: ControlStep(u=u, status="great", solve_time=0.0, path="x"), "status 'great'"),
}
KIND = {"none": "not_a_control_step", "nan": "non_finite"}


@pytest.mark.parametrize("name", list(BAD))
def test_a_bad_step_ends_the_run_with_its_step_kind_and_the_partial_trajectory(name):
    net = pnsmpc.load_scenario(1)
    bad, text = BAD[name]
    res = pnsmpc.simulate_closed_loop(net, Scripted(net, 10, bad), label="scripted")
    f = res.failure
    assert f is not None and f.step == 10 and f.kind == KIND.get(name, name) and text in f.detail
    assert ("ZeroDivisionError" in f.traceback) == (name == "exception")
    assert not res.complete and not res.all_optimal and np.isnan(res.eta) and np.isnan(res.phi)
    assert len(res.status) == 10 and len(res.path) == 10
    assert np.all(np.isfinite(res.x[:11])) and np.all(np.isnan(res.x[11:]))  # x(10) was measured
    assert np.all(np.isfinite(res.u[:10])) and np.all(np.isnan(res.u[10:]))
    full = pnsmpc.simulate_closed_loop(net, Scripted(net, -1, bad), label="scripted")  # the same loop, no bad step
    np.testing.assert_array_equal(res.x[:11], full.x[:11])


def test_a_step_at_the_bound_within_the_tolerance_is_accepted():
    net = pnsmpc.load_scenario(1)
    ok = Scripted(net, 3, lambda u: ControlStep(u=np.r_[0.5 * (1 + 1e-12), u[1:]], status="optimal",
                                                solve_time=0.0, path="x"))
    res = pnsmpc.simulate_closed_loop(net, ok)
    assert res.complete and res.failure is None and len(res.status) == net.Tsim


def test_checked_step_returns_the_failure_naming_the_step():
    net = pnsmpc.load_scenario(2)
    failure = checked_step(Scripted(net, 0, BAD["input_bound"][0]), np.zeros(20), np.zeros(5), 7, net.u_max,
                           net.area_ids)
    assert isinstance(failure, StepFailure) and str(failure).startswith("step 7: input_bound: u[1] = 0.650001")
    assert failure.as_record() == {"step": 7, "kind": "input_bound", "detail": failure.detail, "traceback": ""}
    good = checked_step(Scripted(net, -1, None), np.zeros(20), np.zeros(5), 7, net.u_max, net.area_ids)
    assert isinstance(good, ControlStep) and good.status == "optimal"


class Recording:
    """A plant object: the exact plant behind measure/advance, failing at ``fail_at`` if given."""

    name = "recording"

    def __init__(self, network, fail_at=None):
        self.inner = SampledPlant(ExactPlant(pnsmpc.continuous_model(network), network.Ts), np.zeros(network.n_states))
        self.fail_at, self.k = fail_at, 0

    def measure(self):
        return self.inner.measure()

    def advance(self, u, load):
        if self.k == self.fail_at:
            raise PlantError(float(self.k), "the simulation diverged")
        self.k += 1
        self.inner.advance(u, load)


def test_a_plant_object_gives_the_same_loop_as_the_named_plant():
    net = pnsmpc.load_scenario(2)
    plant = Recording(net)
    assert isinstance(plant, Plant)
    ctrl = pnsmpc.make_controller(net, "D")
    named = pnsmpc.simulate_closed_loop(net, ctrl)
    ctrl.reset()
    obj = pnsmpc.simulate_closed_loop(net, ctrl, plant=plant)
    np.testing.assert_array_equal(obj.x, named.x)
    np.testing.assert_array_equal(obj.u, named.u)
    assert (obj.eta, obj.phi, obj.plant, named.plant) == (named.eta, named.phi, "recording", "exact")


def test_a_plant_that_stops_is_a_recorded_failure_and_round_trips_through_the_mat_file(tmp_path):
    net = pnsmpc.load_scenario(1)
    res = pnsmpc.simulate_closed_loop(net, pnsmpc.make_controller(net, "D"), plant=Recording(net, fail_at=20))
    assert res.failure.kind == "plant" and res.failure.step == 20 and "t = 20 s: the simulation diverged" in res.failure.detail
    assert len(res.status) == 21 and np.all(np.isnan(res.x[21:]))
    save_mat(res, tmp_path / "dataSim.mat")
    back = load_mat(tmp_path / "dataSim.mat")
    assert back.failure == res.failure and back.plant == "recording" and back.status == res.status


def test_a_plant_object_refuses_x0_and_an_object_without_the_protocol():
    net = pnsmpc.load_scenario(1)
    ctrl = pnsmpc.make_controller(net, "D")
    with pytest.raises(pnsmpc.PnsmpcError, match="x0: expected none with a plant object"):
        pnsmpc.simulate_closed_loop(net, ctrl, plant=Recording(net), x0=np.zeros(16))
    with pytest.raises(pnsmpc.PnsmpcError, match="plant: expected one of exact.*found object"):
        pnsmpc.simulate_closed_loop(net, ctrl, plant=object())


def test_events_loop_checks_steps_too():
    net = pnsmpc.load_scenario("pnp")
    ctrl = pnsmpc.make_controller(pnsmpc.network.events.network_at(net, 0), "Dss", controller="admm")

    class Breaks:
        spec, k = ctrl.spec, 0

        def step(self, x, load):
            self.k += 1
            out = ctrl.step(x, load)
            return out if self.k < 60 else ControlStep(u=out.u * np.nan, status="optimal", solve_time=0.0, path="x")

        def handle_event(self, event, after):
            return ctrl.handle_event(event, after)

    res = pnsmpc.simulate_closed_loop(net, Breaks())
    assert res.failure.step == 59 and res.failure.kind == "non_finite" and np.isnan(res.eta)
    assert len(res.events) == 1 and res.events[0]["time"] == 50  # the event before the failure was recorded
