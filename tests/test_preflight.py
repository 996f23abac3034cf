"""pnsmpc.control.preflight and the terminal design's refusals, in network terms."""

from __future__ import annotations

import dataclasses
import re
import warnings

import numpy as np
import pytest

import pnsmpc
from pnsmpc.control.preflight import (
    LIBRARIES,
    check_memory,
    check_network,
    check_trajectories,
    controller_memory,
    network_notes,
    overload_notes,
    trace_nonfinite,
    trajectory_bytes,
)
from pnsmpc.errors import DesignError, NetworkError
from pnsmpc.mpc.terminal import _in_network_terms


def scenario1_with(area: int = 2, **fields):
    net = pnsmpc.load_scenario("scenario1")
    areas = list(net.areas)
    areas[area - 1] = dataclasses.replace(areas[area - 1], **fields)
    return dataclasses.replace(net, areas=tuple(areas))


@pytest.mark.parametrize("fields, field", [
    ({"R": 1e-12}, "area[3].R"), ({"H": 1e-300}, "area[3].H"), ({"Tg": 1e-300}, "area[3].Tg"),
    ({"Tt": 1e-300}, "area[3].Tt"), ({"D": 1e305}, "area[3].D"),
])
def test_overflowing_discretization_is_traced_to_the_field(fields, field):
    net = scenario1_with(3, **fields)
    # what the issue saw: the plain discretization is silently non-finite
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # scipy's expm overflows
        model = pnsmpc.discretize(pnsmpc.continuous_model(net), "D", net.Ts)
    assert not np.all(np.isfinite(model.A))
    for check in (check_network, trace_nonfinite):
        with pytest.raises(NetworkError, match=rf"^{re.escape(field)}: .*area 3 is not finite"):
            check(net)
    with pytest.raises(NetworkError, match=rf"^{re.escape(field)}: "):
        pnsmpc.make_controller(net, "Dss")


def test_benchmark_scenarios_pass_and_estimates_scale():
    for name in pnsmpc.SCENARIO_NAMES:
        check_network(pnsmpc.load_scenario(name))
    net = pnsmpc.load_scenario("scenario1")
    longer = dataclasses.replace(net, Tsim=1000)
    assert trajectory_bytes(longer) > 9 * trajectory_bytes(net)
    full = [controller_memory(dataclasses.replace(net, mpc=pnsmpc.MpcSettings(N=N)), mpc="full").build
            - LIBRARIES for N in (15, 30)]
    assert full[1] > 3.5 * full[0]  # the condensed QP grows as N^2


def test_memory_limits_name_tsim_and_horizon():
    net = pnsmpc.load_scenario("scenario1")
    limit = trajectory_bytes(net) - 1
    with pytest.raises(NetworkError, match=r"^Tsim: expected at most 99 samples for 4 areas .* found 100$"):
        check_trajectories(net, limit=limit)
    need = trajectory_bytes(net) + controller_memory(net, mpc="diag").total
    with pytest.raises(NetworkError, match=r"^mpc.N: expected a horizon of at most 14 for the centralized controller "
                                           r"\(condensed formulation, D, MPCdiag\) of 4 areas .* found 15$"):
        check_memory(net, mpc="diag", limit=need - 1)
    assert check_memory(net, mpc="diag", limit=need).path == "condensed"


def test_load_level_limit():
    net = pnsmpc.load_scenario("scenario2")
    steps = list(net.load_steps)
    steps[2] = dataclasses.replace(steps[2], level=-1e308)
    with pytest.raises(NetworkError, match=r"^load_step\[3\]\.level: expected \|level\| <= 1e\+06 p\.u\. "):
        check_network(dataclasses.replace(net, load_steps=tuple(steps)))


def test_overload_notes_and_terminal_refusal_in_network_terms():
    net = pnsmpc.load_scenario("scenario1")
    assert overload_notes(net) == []
    steps = list(net.load_steps)
    k = next(k for k, s in enumerate(steps) if s.area == 2)
    steps[k] = dataclasses.replace(steps[k], level=0.9)
    over = dataclasses.replace(net, load_steps=tuple(steps))
    assert overload_notes(over) == [
        f"load_step[{k + 1}].level = 0.9 in area 2 exceeds area[2].u_max = 0.65: from sample "
        f"{steps[k].time} on the load cannot be balanced (steps 'infeasible_load', soft re-solve)"]
    with pytest.raises(DesignError, match=rf"^area\[2\]\.u_max: terminal design 'diag': .* "
                                                  rf"\|dP_L\| = 0.9 \(load_step\[{k + 1}\]\.level\), "
                                                  r"found u_max = 0.65"):
        pnsmpc.make_controller(over, "D", "diag")
    pnsmpc.make_controller(over, "D", "zero")  # the overload experiment itself still builds
    assert _in_network_terms(net, "input_bound[1] = -0.25; state_bound[8] > 0") == (
        "area[2].u_max (area 2) = -0.25; area[3].theta_max (area 3) > 0")


def test_closed_loop_refuses_tsim_before_the_first_step():
    class Counting:
        calls = 0

        def step(self, x, load):
            Counting.calls += 1
            return pnsmpc.ControlStep(np.zeros(4), "optimal", 0.0, "zero")

    net = dataclasses.replace(pnsmpc.load_scenario("scenario1"), Tsim=10**10, load_steps=())
    with pytest.raises(NetworkError, match=r"^Tsim: expected at most \d+ samples for 4 areas"):
        pnsmpc.simulate_closed_loop(net, Counting())
    assert Counting.calls == 0


def test_ordinary_networks_need_no_expm_in_the_check(monkeypatch):
    # the check stays O(M): only an area with an extreme rate is discretized alone
    import pnsmpc.model.discretize as disc
    from pnsmpc.network.synthetic import synthetic_network

    calls = []
    real = disc.zoh
    monkeypatch.setattr(disc, "zoh", lambda *a: calls.append(a) or real(*a))
    for net in (pnsmpc.load_scenario("scenario2"), synthetic_network(300, seed=2)):
        check_network(net, controller="decentralized", discretization="Dss")
    assert calls == []
    with pytest.raises(NetworkError, match=r"^area\[3\]\.R: "):
        check_network(scenario1_with(3, R=1e-12))
    assert len(calls) == 1 and calls[0][0].shape == (4, 4)  # that area alone, with its neighbours' states


def test_notes_name_the_load_steps_of_absent_areas_and_an_implausible_theta_max():
    pnp = pnsmpc.load_scenario("pnp")
    assert network_notes(pnp) == []
    early = pnsmpc.LoadStep(time=10, area=5, level=0.05)  # area 5 plugs in at t = 50
    late = pnsmpc.LoadStep(time=120, area=4, level=0.05)  # area 4 leaves at t = 100
    net = dataclasses.replace(pnp, load_steps=pnp.load_steps + (early, late))
    k = len(pnp.load_steps)
    assert network_notes(net) == [
        f"load_step[{k + 1}] of area 5 at time 10: the area is out of the network then (it is in from t=50, "
        "when the level applies)",
        f"load_step[{k + 2}] of area 4 at time 120: the area is out of the network then (it is never in again: "
        "the level never applies)"]
    degrees = scenario1_with(2, theta_max=5.7)
    assert network_notes(degrees) == [
        "area[2].theta_max = 5.7 rad is above the plausible range (0, 0.785] rad of the linear model (the "
        "benchmark's is 0.1 rad; 5.7 degrees would be 0.0995 rad)"]
    assert network_notes(scenario1_with(2, theta_max=0.78)) == []
