"""The conventional AGC baseline (pnsmpc.control.agc): ACE, its tuning rule and the closed loop."""

from __future__ import annotations

import numpy as np
import pytest

import pnsmpc
from pnsmpc.control.agc import AgcController, agc_time_constants, frequency_bias
from pnsmpc.network.layout import OMEGA, PM, STATES_PER_AREA, THETA


def test_area_control_error_is_the_tie_export_plus_the_biased_frequency():
    net = pnsmpc.load_scenario(2)
    ctrl = pnsmpc.make_controller(net, "Dss", controller="agc")
    x = np.random.default_rng(3).normal(size=net.n_states)
    theta, omega = x[THETA::STATES_PER_AREA], x[OMEGA::STATES_PER_AREA]
    want = np.array([sum(P * (theta[i] - theta[j]) for j, P in net.neighbours(i)) for i in range(net.n_areas)])
    want += np.array([1 / a.R + a.D for a in net.areas]) * omega  # Saadat (12.x): B = 1/R + D
    np.testing.assert_allclose(ctrl.area_control_error(x), want, rtol=1e-14, atol=1e-15)
    assert ctrl.spec.kind == "agc" and ctrl.spec.label == "agc" and ctrl.spec.design_scope == "own model"


def test_tuning_rule_by_hand_on_area_1():
    net = pnsmpc.load_scenario(1)
    beta = 1 / 0.05 + 0.7
    assert frequency_bias(net)[0] == pytest.approx(beta, rel=1e-15)
    assert 5 * (0.1 + 0.65 + 2 * 12 / beta) == pytest.approx(9.5471, abs=1e-4)  # below the floor 10 Ts
    assert agc_time_constants(net)[0] == 10.0
    slow = pnsmpc.Network(net.name, net.areas, net.ties, Ts=2.0)  # 10 Ts = 20 s now
    assert agc_time_constants(slow)[0] == 20.0
    heavy = pnsmpc.Network(net.name, (pnsmpc.Area(1, H=40.0, R=0.05, D=0.7, Tt=0.65, Tg=0.1, u_max=0.5),))
    assert agc_time_constants(heavy)[0] == pytest.approx(5 * (0.1 + 0.65 + 2 * 40 / beta), rel=1e-15)


@pytest.mark.parametrize("plant", ["exact", "cvodes"])
def test_agc_drives_ace_to_zero_and_takes_up_each_areas_own_load(plant):
    net = pnsmpc.load_scenario(1)
    net = pnsmpc.Network(net.name, net.areas, net.ties, load_steps=(pnsmpc.LoadStep(5, 1, 0.15),
                                                                    pnsmpc.LoadStep(5, 3, -0.1)), Tsim=200)
    res = pnsmpc.simulate_closed_loop(net, pnsmpc.make_controller(net, "D", controller="agc"), plant=plant)
    assert res.complete and set(res.status) == {"feedback"}
    end = res.x[-1]
    assert np.abs(end[OMEGA::STATES_PER_AREA]).max() < 1e-6  # frequency back to nominal
    ace = AgcController(net, None).area_control_error(end)
    assert np.abs(ace).max() < 1e-5 and np.abs(res.u[-1] - [0.15, 0.0, -0.1, 0.0]).max() < 1e-5
    np.testing.assert_allclose(end[PM::STATES_PER_AREA], [0.15, 0.0, -0.1, 0.0], atol=1e-5)


def test_anti_windup_holds_the_input_at_its_bound_and_recovers():
    net = pnsmpc.load_scenario(1)  # area 1 at 0.7 > u_max = 0.5 until t = 60, then 0.1
    net = pnsmpc.Network(net.name, net.areas, net.ties, Tsim=160,
                         load_steps=(pnsmpc.LoadStep(5, 1, 0.7), pnsmpc.LoadStep(60, 1, 0.1)))
    res = pnsmpc.simulate_closed_loop(net, pnsmpc.make_controller(net, "D", controller="agc"))
    assert res.complete and np.abs(res.u).max() <= 0.5 and res.u[50, 0] == 0.5
    assert abs(res.u[-1, 0] - 0.1) < 1e-4  # the clipped integrator did not wind up


def test_agc_options_are_checked():
    net = pnsmpc.load_scenario(1)
    for bad in ({"time_constant": 0.0}, {"time_constant": float("nan")}, {"proportional": -1.0}):
        with pytest.raises(pnsmpc.ControllerConfigError, match="options\\."):
            pnsmpc.make_controller(net, "D", controller="agc", options=bad)
    with pytest.raises(pnsmpc.ControllerConfigError, match="supports zero"):
        pnsmpc.make_controller(net, "D", "diag", controller="agc")
