"""Networks that change while running: event files, validation, the plant and metrics with events."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pnsmpc.errors import ControllerConfigError, ModelError, NetworkError, NetworkFileError
from pnsmpc.network.events import active_areas, event_notes, network_at, presence, segments
from pnsmpc.network.netfile import network_from_text, network_to_text, read_network, write_network
from pnsmpc.network.scenarios import load_scenario

AREA = """
[[area]]
id = {id}
H = 10.0
R = 0.06
D = 0.8
Tt = 0.4
Tg = 0.1
u_max = 0.6
"""
CHAIN = ('name = "chain"\nTsim = 20\n' + "".join(AREA.format(id=k) for k in (1, 2, 3))
         + "[[tie]]\nbetween = [1, 2]\nP = 2.0\n[[tie]]\nbetween = [2, 3]\nP = 2.0\n")


def event(time, action, area):
    return f'[[event]]\ntime = {time}\naction = "{action}"\narea = {area}\n'


def test_pnp_scenario_has_the_three_topologies():
    net = load_scenario("pnp")
    assert net.Tsim == 150
    assert segments(net) == [(0, 50, (1, 2, 3, 4)), (50, 100, (1, 2, 3, 4, 5)), (100, 150, (1, 2, 3, 5))]
    for t, number in ((0, 1), (50, 2), (100, 3)):
        sub, fixed = network_at(net, t), load_scenario(number)
        assert sub.area_ids == fixed.area_ids
        assert sub.areas == fixed.areas
        assert {(frozenset(x.between), x.P) for x in sub.ties} == {(frozenset(x.between), x.P) for x in fixed.ties}
    assert event_notes(net) == []


def test_pnp_load_steps_are_the_scenarios_shifted():
    net = load_scenario("pnp")
    for offset, number in ((0, 1), (50, 2), (100, 3)):
        steps = {(s.time - offset, s.area, s.level) for s in net.load_steps if offset <= s.time < offset + 50}
        assert steps == {(s.time, s.area, s.level) for s in load_scenario(number).load_steps}


def test_event_file_round_trip(tmp_path):
    net = network_from_text(CHAIN + event(5, "unplug", 3) + event(12, "plug_in", 3), "chain.toml")
    assert active_areas(net, 4) == (1, 2, 3) and active_areas(net, 5) == (1, 2) and active_areas(net, 12) == (1, 2, 3)
    path = tmp_path / "chain.toml"
    write_network(net, path)
    assert read_network(path) == net
    pnp = load_scenario("pnp")
    assert network_from_text(network_to_text(pnp)) == pnp


def test_presence_mask():
    net = network_from_text(CHAIN + event(5, "unplug", 3) + event(12, "plug_in", 3))
    mask = presence(net)
    assert mask.shape == (21, 3)
    assert mask[:, :2].all()
    assert mask[:5, 2].all() and not mask[5:12, 2].any() and mask[12:, 2].all()


@pytest.mark.parametrize("events, field, words", [
    (event(0, "unplug", 3), "event[1].time", "0 < time < Tsim=20, found 0"),
    (event(20, "unplug", 3), "event[1].time", "found 20"),
    (event(5, "remove", 3), "event[1].action", "plug_in, unplug, found 'remove'"),
    (event(5, "unplug", 9), "event[1].area", "unknown id 9"),
    (event(5, "unplug", 3) + event(6, "unplug", 3), "event[2].area", "area 3, which is out"),
    (event(5, "unplug", 3) + event(6, "plug_in", 3) + event(7, "plug_in", 3), "event[3].area",
     "area 3, which is already in"),
    (event(5, "unplug", 1) + event(6, "unplug", 2) + event(7, "unplug", 3), "event[3].area", "the last one"),
    (event(5, "unplug", 3) + event(5, "plug_in", 3), "event[2]",
     "expected at most one event per area and sample, found a plug_in of area 3 at t=5 after the unplug of event[1]"),
])
def test_event_validation_names_the_field(events, field, words):
    with pytest.raises(NetworkFileError) as info:
        network_from_text(CHAIN + events, "chain.toml")
    assert info.value.field == field
    assert words in str(info.value)
    assert str(info.value).startswith("chain.toml: " + field)


def test_event_table_keys_and_types_are_checked():
    with pytest.raises(NetworkFileError, match=r"event\[1\]\.when: unknown key"):
        network_from_text(CHAIN + '[[event]]\ntime = 5\naction = "unplug"\narea = 3\nwhen = 1\n')
    with pytest.raises(NetworkFileError, match=r"event\[1\]\.action: required field is missing"):
        network_from_text(CHAIN + "[[event]]\ntime = 5\narea = 3\n")
    with pytest.raises(NetworkFileError, match=r"event\[1\]\.time: expected an integer, found float 5.5"):
        network_from_text(CHAIN + '[[event]]\ntime = 5.5\naction = "unplug"\narea = 3\n')
    with pytest.raises(NetworkFileError, match=r"event\[1\]\.action: expected a string"):
        network_from_text(CHAIN + "[[event]]\ntime = 5\naction = 1\narea = 3\n")


def test_events_out_of_order_in_the_file_are_processed_by_time():
    net = network_from_text(CHAIN + event(12, "plug_in", 3) + event(5, "unplug", 3))
    assert active_areas(net, 8) == (1, 2)


def test_an_isolating_event_is_allowed_and_stated():
    net = network_from_text(CHAIN + event(5, "unplug", 2))
    assert active_areas(net, 5) == (1, 3)
    notes = event_notes(net)
    assert len(notes) == 1 and "unplug of area 2 at t=5" in notes[0] and "[1], [3]" in notes[0]


def test_network_error_without_a_file():
    net = load_scenario(1)
    from dataclasses import replace

    from pnsmpc.network.events import Event

    with pytest.raises(NetworkError) as info:
        replace(net, events=(Event(10, "unplug", 9),))
    assert info.value.field == "event[1].area"


# ---------------------------------------------------------------- plant, closed loop, metrics
from pnsmpc.control.protocol import ControlStep  # noqa: E402
from pnsmpc.model.continuous import continuous_model  # noqa: E402
from pnsmpc.model.plant import EventPlant, ExactPlant  # noqa: E402
from pnsmpc.sim.closed_loop import simulate_closed_loop  # noqa: E402
from pnsmpc.sim.metrics import eta_index, eta_index_present, phi_index, phi_index_present  # noqa: E402


class OpenLoop:
    """Applies a fixed full-size input sequence (columns by area id); accepts every event."""

    def __init__(self, net, U):
        self.net, self.U, self.k, self.ids = net, U, 0, None
        self.ids = network_at(net, 0).area_ids
        self.events = []

    def step(self, x, load):
        assert x.shape == (4 * len(self.ids),) and load.shape == (len(self.ids),)
        u = self.U[self.k, [self.net.area_index(a) for a in self.ids]]
        self.k += 1
        return ControlStep(u=u, status="optimal", solve_time=0.0, path="open_loop")

    def handle_event(self, event, after):
        self.events.append((event, after.area_ids))
        self.ids = after.area_ids
        return {"accepted": True, "reason": "open loop", "redesigned": [event.area], "design_time": 0.25}


def piecewise(U):
    """The pnp run as three fixed networks (the scenario files), the state carried over by area id."""
    pnp = load_scenario("pnp")
    loads = pnp.load_profile()
    x = {a: np.zeros(4) for a in (1, 2, 3, 4)}
    out = np.full((151, 20), np.nan)
    for start, stop, number in ((0, 50, 1), (50, 100, 2), (100, 150, 3)):
        fixed = load_scenario(number)
        plant = ExactPlant(continuous_model(fixed), fixed.Ts)
        x = {a: x.get(a, np.zeros(4)) for a in fixed.area_ids}
        cols = [pnp.area_index(a) for a in fixed.area_ids]
        for k in range(start, stop):
            for a in fixed.area_ids:
                out[k, 4 * pnp.area_index(a):4 * pnp.area_index(a) + 4] = x[a]
            xk = np.concatenate([x[a] for a in fixed.area_ids])
            xn = plant.step(xk, U[k, cols], loads[k, cols])
            x = {a: xn[4 * n:4 * n + 4] for n, a in enumerate(fixed.area_ids)}
    for a in x:
        out[150, 4 * pnp.area_index(a):4 * pnp.area_index(a) + 4] = x[a]
    return out


def test_plant_with_events_equals_the_three_fixed_networks():
    pnp = load_scenario("pnp")
    U = np.random.default_rng(7).uniform(-0.3, 0.3, size=(150, 5))
    expected = piecewise(U)
    plant = EventPlant(pnp)
    mask = presence(pnp)
    x = np.full((151, 20), np.nan)
    x[0, :16] = 0.0
    for k in range(150):
        ids = active_areas(pnp, k)
        x[k + 1] = plant.step(ids, x[k], U[k], pnp.load_profile()[k])
        joined = set(active_areas(pnp, k + 1)) - set(ids)
        for a in joined:
            x[k + 1, 4 * pnp.area_index(a):4 * pnp.area_index(a) + 4] = 0.0
        for a in set(ids) - set(active_areas(pnp, k + 1)):
            x[k + 1, 4 * pnp.area_index(a):4 * pnp.area_index(a) + 4] = np.nan
    assert np.array_equal(np.isnan(x), np.isnan(expected))
    assert np.array_equal(np.isnan(x[:, ::4]), ~mask)
    np.testing.assert_allclose(np.nan_to_num(x), np.nan_to_num(expected), rtol=0, atol=1e-12)


def test_closed_loop_with_events_equals_the_piecewise_run():
    pnp = load_scenario("pnp")
    U = np.random.default_rng(3).uniform(-0.3, 0.3, size=(150, 5))
    ctrl = OpenLoop(pnp, U)
    res = simulate_closed_loop(pnp, ctrl, label="open loop")
    expected = piecewise(U)
    np.testing.assert_allclose(np.nan_to_num(res.x), np.nan_to_num(expected), rtol=0, atol=1e-12)
    assert np.array_equal(np.isnan(res.x), np.isnan(expected))
    mask = presence(pnp)
    assert np.array_equal(res.present, mask)
    assert np.array_equal(np.isnan(res.u), ~mask[:150])
    np.testing.assert_array_equal(res.u[mask[:150]], U[mask[:150]])
    assert [(e.time, e.action, e.area, ids) for e, ids in ctrl.events] == [
        (50, "plug_in", 5, (1, 2, 3, 4, 5)), (100, "unplug", 4, (1, 2, 3, 5))]
    assert [(r["time"], r["action"], r["area"], r["accepted"]) for r in res.events] == [
        (50, "plug_in", 5, True), (100, "unplug", 4, True)]
    assert res.area_ids == (1, 2, 3, 4, 5) and len(res.status) == 150


def hand_eta_phi(net, x, u, load, present):
    """eta and Phi by explicit loops over steps, present areas and active ties."""
    Q, R = np.array(net.mpc.Q), net.mpc.R
    eta = phi = 0.0
    T = u.shape[0]
    for k in range(T):
        for i, area in enumerate(net.areas):
            if not present[k, i]:
                continue
            xo = np.array([0.0, 0.0, load[k, i], load[k, i]])
            dx = x[k, 4 * i:4 * i + 4] - xo
            eta += float(dx @ (Q * dx)) + R * (u[k, i] - load[k, i]) ** 2
        for t in net.ties:
            i, j = net.area_index(t.between[0]), net.area_index(t.between[1])
            if present[k, i] and present[k, j]:
                phi += abs(t.P * (x[k, 4 * i] - x[k, 4 * j])) * net.Ts
    return eta / T, phi / T


def test_metrics_over_present_areas_by_hand():
    net = network_from_text(CHAIN + event(5, "unplug", 3) + event(12, "plug_in", 3))
    rng = np.random.default_rng(11)
    mask = presence(net)
    x = np.where(np.repeat(mask, 4, axis=1), rng.normal(size=(21, 12)), np.nan)
    u = np.where(mask[:20], rng.normal(size=(20, 3)), np.nan)
    load = np.where(mask[:20], rng.normal(size=(20, 3)), np.nan)
    Ex, _ = net.equilibrium_maps()
    xO = np.where(np.repeat(mask[:20], 4, axis=1), np.nan_to_num(load) @ Ex.T, np.nan)
    eta = eta_index_present(x, u, xO, load, net.Q_matrix(), net.R_matrix(), mask)
    phi = phi_index_present(x[:, ::4], net.tie_indices(), net.Ts, 20, mask)
    eta_hand, phi_hand = hand_eta_phi(net, x, u, load, mask)
    assert eta == pytest.approx(eta_hand, rel=1e-13)
    assert phi == pytest.approx(phi_hand, rel=1e-13)
    full = np.ones_like(mask)  # all present: the plain indexes
    xf, uf, lf = np.nan_to_num(x) + 1.0, np.nan_to_num(u), np.nan_to_num(load)
    assert eta_index_present(xf, uf, lf @ Ex.T, lf, net.Q_matrix(), net.R_matrix(), full) == \
        pytest.approx(eta_index(xf, uf, lf @ Ex.T, lf, net.Q_matrix(), net.R_matrix()), rel=1e-14)
    assert phi_index_present(xf[:, ::4], net.tie_indices(), 1.0, 20, full) == \
        pytest.approx(phi_index(xf[:, ::4], net.tie_indices(), 1.0, 20), rel=1e-14)


def test_result_of_an_event_run_saves_and_loads(tmp_path):
    import scipy.io as sio

    from pnsmpc.sim.results import load_mat, save_mat

    pnp = load_scenario("pnp")
    res = simulate_closed_loop(pnp, OpenLoop(pnp, np.full((150, 5), 0.01)))
    path = tmp_path / "pnp.mat"
    save_mat(res, path)
    data = sio.loadmat(path)
    assert np.array_equal(data["present"].astype(bool), res.present)
    assert data["areaIds"].ravel().tolist() == [1, 2, 3, 4, 5]
    ev = data["events"]
    assert ev.shape == (1, 2)
    assert [int(ev[0, n]["time"].ravel()[0]) for n in range(2)] == [50, 100]
    assert [str(ev[0, n]["action"].ravel()[0]) for n in range(2)] == ["plug_in", "unplug"]
    back = load_mat(path)
    np.testing.assert_array_equal(back.x, res.x)  # NaN where absent, equal elsewhere
    assert back.eta == res.eta and back.phi == res.phi
    assert np.array_equal(back.present, res.present) and back.area_ids == res.area_ids
    assert back.events == res.events


def test_the_readme_one_liner_runs_a_network_with_events():
    from pnsmpc.factory import make_controller

    pnp = load_scenario("pnp")
    res = simulate_closed_loop(pnp, make_controller(pnp, "D", "zero"))  # built for the areas in at t = 0
    assert res.complete and res.all_optimal and len(res.events) == 2
    explicit = simulate_closed_loop(pnp, make_controller(network_at(pnp, 0), "D", "zero"))
    np.testing.assert_array_equal(res.x, explicit.x)
    assert (res.eta, res.phi, res.status) == (explicit.eta, explicit.phi, explicit.status)
    # a distributed kind gets its local redesign on events (the sweep's options)
    assert make_controller(pnp, "Dss", "diag", controller="admm").options.terminal_synthesis == "distributed"


def test_a_controller_built_for_every_area_is_refused_before_the_first_step():
    from pnsmpc.factory import make_controller

    pnp = load_scenario("pnp")
    whole = make_controller(replace(pnp, events=()), "D", "zero")  # 5 areas, but 4 are in at t = 0
    with pytest.raises(ControllerConfigError, match=r"model B has shape \(20, 5\) but the network has 16 states "
                                                    r"and 4 areas \(build the controller with pnsmpc.make_controller"):
        simulate_closed_loop(pnp, whole)


def test_centralized_controller_is_rebuilt_on_each_event():
    from pnsmpc.factory import make_controller

    pnp = load_scenario("pnp")
    res = simulate_closed_loop(pnp, make_controller(network_at(pnp, 0), "Dss", "zero"))
    assert [(e["time"], e["accepted"], e["redesigned"], e["rebuilt"]) for e in res.events] == [
        (50, True, [1, 2, 3, 4, 5], True), (100, True, [1, 2, 3, 5], True)]
    assert all(e["design_time"] > 0 for e in res.events)
    assert res.all_optimal and res.controller == "MPCzero" and res.scheme == "Dss"
    # the step at each event time is that of a controller built for the new topology from scratch
    for t in (50, 100):
        sub = network_at(pnp, t)
        rows = [4 * pnp.area_index(a) + s for a in sub.area_ids for s in range(4)]
        cols = [pnp.area_index(a) for a in sub.area_ids]
        fresh = make_controller(sub, "Dss", "zero").step(res.x[t, rows], res.load[t, cols])
        np.testing.assert_allclose(res.u[t, cols], fresh.u, rtol=0, atol=1e-9)


def test_event_runs_refuse_unsupported_arguments_before_any_step():
    pnp = load_scenario("pnp")
    ctrl = OpenLoop(pnp, np.zeros((150, 5)))
    with pytest.raises(NetworkError) as info:
        simulate_closed_loop(pnp, ctrl, x0=np.zeros(20))
    assert info.value.field == "x0" and "expected 16 finite values" in str(info.value)
    with pytest.raises(NetworkError) as info:
        simulate_closed_loop(pnp, ctrl, S=np.zeros((20, 20)))
    assert info.value.field == "events" and "found S" in str(info.value)
    with pytest.raises(NetworkError) as info:
        simulate_closed_loop(pnp, ctrl, plant_network=load_scenario(2))
    assert info.value.field == "plant_network" and "events" in str(info.value)
    assert ctrl.k == 0


def test_event_runs_take_a_mismatched_plant_and_measurement_noise():
    import dataclasses

    pnp = load_scenario("pnp")
    plant = dataclasses.replace(pnp, name="pnp-plant", areas=tuple(dataclasses.replace(a, H=1.2 * a.H)
                                                                    for a in pnp.areas))
    noise = 1e-3 * np.random.default_rng(0).standard_normal((pnp.Tsim, pnp.n_states))
    seen = []

    class Recorder(Equilibrium):
        def step(self, x, load):
            seen.append(np.array(x))
            return super().step(x, load)

    nominal = simulate_closed_loop(pnp, Recorder(network_at(pnp, 0)), rebuild=Recorder)
    seen.clear()
    res = simulate_closed_loop(pnp, Recorder(network_at(pnp, 0)), rebuild=Recorder, plant_network=plant,
                               measurement_noise=noise)
    for k in (0, 49, 50, 120):  # before, at and after the events: the controller saw x + noise of the areas in
        rows = np.flatnonzero(np.isfinite(res.x[k]))
        np.testing.assert_array_equal(seen[k], res.x[k, rows] + noise[k, rows])
    assert np.nanmax(np.abs(res.x - nominal.x)) > 1e-4  # the plant with 1.2 H ran
    np.testing.assert_array_equal(np.isnan(res.x), np.isnan(nominal.x))


class Equilibrium:
    """u = dP_L for the areas it was built for; no handle_event (rebuilt by the harness)."""

    def __init__(self, net):
        self.n = net.n_areas

    def step(self, x, load):
        assert load.shape == (self.n,)
        return ControlStep(u=np.array(load, dtype=float), status="optimal", solve_time=0.0, path="eq")


def test_a_failed_rebuild_refuses_a_plug_in_and_holds_after_an_unplug():
    pnp = load_scenario("pnp")
    calls = []

    def rebuild(after):
        calls.append(after.area_ids)
        raise NetworkError("design", f"no design for {after.name}")

    res = simulate_closed_loop(pnp, Equilibrium(network_at(pnp, 0)), rebuild=rebuild)
    assert calls == [(1, 2, 3, 4, 5), (1, 2, 3)]  # area 5 stayed out, so the unplug leaves 1, 2, 3
    first, second = res.events
    assert not first["accepted"] and "rebuild failed (NetworkError: design: no design" in first["reason"]
    assert not res.present[:, 4].any()
    assert not second["accepted"] and res.present[100:, :3].all() and not res.present[100:, 3:].any()
    assert res.status[:100] == ["optimal"] * 100 and res.status[100:] == ["fallback_clipped"] * 50
    np.testing.assert_array_equal(res.u[100:, :3], np.clip(res.load[100:, :3], -pnp.u_max[:3], pnp.u_max[:3]))


def test_typed_errors_for_an_unknown_event_plant_and_a_controller_that_cannot_be_rebuilt():
    """Deliberate errors are PnsmpcErrors (and ValueErrors for bad input), naming what was expected."""
    from pnsmpc.errors import PnsmpcError
    from pnsmpc.model.plant import EventPlant
    from pnsmpc.sim.events_loop import default_rebuild

    net = load_scenario("pnp")
    with pytest.raises(ModelError, match="expected one of exact, cvodes, exact_sparse, found 'euler'"):
        EventPlant(net, "euler")

    class Bare:
        def step(self, x, load):
            raise AssertionError("not called")

    with pytest.raises(ControllerConfigError, match="pass rebuild=") as info:
        default_rebuild(Bare())
    assert isinstance(info.value, PnsmpcError) and isinstance(info.value, ValueError)
