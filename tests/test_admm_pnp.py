"""admm on the ``pnp`` scenario: local redesign on plug-in / unplug, cross-checked against the centralized MPC."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg

import pnsmpc
from pnsmpc import factory, make_controller
from pnsmpc.control.centralized import CentralizedMpc
from pnsmpc.model.continuous import continuous_model
from pnsmpc.model.discretize import discretize
from pnsmpc.mpc.problem import mpc_problem
from pnsmpc.network.events import Event, network_at
from pnsmpc.network.network import TieLine

PLUG, UNPLUG = Event(50, "plug_in", 5), Event(100, "unplug", 4)
TIGHT = {"eps_primal": 1e-10, "eps_dual": 1e-10, "max_iterations": 5000}


def admm(net, mpc: str, tight: bool = False):
    """admm for ``net`` at t = 0, with the options the sweep uses on a network with events."""
    opts = dict(factory.event_options("admm", mpc) or {}, **(TIGHT if tight else {}))
    return make_controller(network_at(net, 0), "Dss", mpc, controller="admm", options=opts)


def by_id(ctrl) -> dict:
    return {ctrl.network.area_ids[a.index]: a for a in ctrl.areas}


def warm(ctrl, steps: int = 2) -> None:
    net = ctrl.network
    for _ in range(steps):
        ctrl.step(np.full(net.n_states, 0.002), net.load_profile()[1])


def check_consistent(ctrl, after) -> None:
    """Positions, mailbox and spec follow ``after``; the model built area by area equals the whole Dss."""
    assert ctrl.network is after
    assert [a.index for a in ctrl.areas] == list(range(after.n_areas))
    assert ctrl.mailbox.neighbours == tuple(frozenset(j for j, _ in after.neighbours(i))
                                            for i in range(after.n_areas))
    for a in ctrl.areas:
        assert a.neighbours == tuple(sorted(j for j, _ in after.neighbours(a.index)))
    ref = discretize(continuous_model(after), "Dss", after.Ts)
    for got, want in ((ctrl.spec.model.A, ref.A), (ctrl.spec.model.B, ref.B), (ctrl.spec.model.L, ref.L)):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    if ctrl.spec.mpc == "zero":
        assert ctrl.spec.S is None and all(a.S is None for a in ctrl.areas)
    else:
        np.testing.assert_array_equal(ctrl.spec.S, scipy.linalg.block_diag(*(a.S for a in ctrl.areas)))
        dt = ctrl.spec.terminal
        assert dt.certificate.passed and tuple(dt.S) == after.area_ids
        for a_id, area in by_id(ctrl).items():
            np.testing.assert_array_equal(area.S, dt.S[a_id])
        assert sum(a.level for a in ctrl.areas) == pytest.approx(dt.network_level, rel=1e-12)


@pytest.mark.parametrize("mpc", ["zero", "diag"])
def test_events_redesign_only_the_neighbourhood_and_keep_the_other_areas(mpc):
    net = pnsmpc.load_scenario("pnp")
    ctrl = admm(net, mpc)
    warm(ctrl)
    before = by_id(ctrl)
    tbar = {a: area.tbar.copy() for a, area in before.items()}
    S_before = {a: (None if area.S is None else area.S.copy()) for a, area in before.items()}
    at50 = network_at(net, 50)
    out = ctrl.handle_event(PLUG, at50)
    assert out["accepted"] and out["redesigned"] == [2, 4, 5]
    mid = by_id(ctrl)
    assert mid[1] is before[1] and mid[3] is before[3]  # untouched: the same objects
    assert all(mid[a] is not before[a] for a in (2, 4))
    np.testing.assert_array_equal(mid[1].tbar, tbar[1])  # kept warm starts
    np.testing.assert_array_equal(mid[2].tbar, tbar[2])  # a rebuilt area keeps its own
    assert mid[5].tbar is None  # the joining area starts cold
    if mpc == "diag":
        for a in (1, 3):
            np.testing.assert_array_equal(mid[a].S, S_before[a])
        assert "terminal S_i, K_i redesigned: [2, 4, 5]" in out["reason"]
    else:
        assert out["reason"].startswith("mpc zero") and "no terminal design" in out["reason"]
    check_consistent(ctrl, at50)
    warm(ctrl)
    at100 = network_at(net, 100)
    out = ctrl.handle_event(UNPLUG, at100)
    assert out["accepted"] and set(out["redesigned"]) <= {3, 5}
    after = by_id(ctrl)
    assert after[1] is mid[1] and after[2] is mid[2] and 4 not in after
    assert ctrl.network.area_ids == (1, 2, 3, 5)
    check_consistent(ctrl, at100)


def centralized_reference(ctrl, after):
    """Centralized MPC of the new topology: MPCzero, or the admm's own S with its network level."""
    if ctrl.spec.mpc == "zero":
        return make_controller(after, "Dss", "zero")
    model = discretize(continuous_model(after), "Dss", after.Ts)  # independent of the admm's local blocks
    return CentralizedMpc(mpc_problem(after, model, ctrl.spec.S, ctrl.spec.terminal.network_level))


@pytest.mark.parametrize("mpc", ["zero", "diag"])
def test_after_each_event_admm_equals_the_centralized_optimum_of_the_new_topology(mpc):
    net = pnsmpc.load_scenario("pnp")
    ctrl = admm(net, mpc, tight=True)
    warm(ctrl)
    rng = np.random.default_rng(12)
    for event in (PLUG, UNPLUG):
        after = network_at(net, event.time)
        assert ctrl.handle_event(event, after)["accepted"]
        ref = centralized_reference(ctrl, after)
        load = after.load_profile()[event.time]
        xO = np.concatenate([[0.0, 0.0, p, p] for p in load])
        for _ in range(3):
            x = rng.normal(size=after.n_states) * 0.01
            got, want = ctrl.step(x, load), ref.step(x, load)
            assert got.status == "optimal" and want.status == "optimal" and got.extras["stop"] == "converged"
            if mpc == "diag":  # the product of the local sets equals X_f here: no terminal set is active
                d = want.x_plan[-1] - xO
                assert want.path != "socp"
                assert max(d[4 * i:4 * i + 4] @ a.S @ d[4 * i:4 * i + 4] for i, a in enumerate(ctrl.areas)) \
                    < 0.5 * min(a.level for a in ctrl.areas)
            np.testing.assert_allclose(got.u, want.u, rtol=0, atol=1e-6)


def test_a_plug_in_that_cannot_be_certified_is_refused_and_the_area_stays_out():
    net = pnsmpc.load_scenario("pnp")
    strong = dataclasses.replace(net, ties=tuple(TieLine(t.between, 40.0) if 5 in t.between else t
                                                 for t in net.ties))
    ctrl = admm(strong, "diag")
    areas, network, mailbox, design = list(ctrl.areas), ctrl.network, ctrl.mailbox, ctrl.spec.terminal
    out = ctrl.handle_event(PLUG, network_at(strong, 50))
    assert not out["accepted"] and out["redesigned"] == []
    assert out["reason"].startswith("refused") and "infeasible" in out["reason"]
    assert ctrl.areas == areas and all(a is b for a, b in zip(ctrl.areas, areas))  # nothing changed
    assert ctrl.network is network and ctrl.mailbox is mailbox and ctrl.spec.terminal is design
    res = pnsmpc.simulate_closed_loop(strong, admm(strong, "diag"))
    first, second = res.events
    assert (first["action"], first["area"], first["accepted"], first["redesigned"]) == ("plug_in", 5, False, [])
    assert not res.present[:, 4].any() and np.isnan(res.u[:, 4]).all()
    assert (second["action"], second["area"], second["accepted"]) == ("unplug", 4, True)
    assert set(second["redesigned"]) <= {3}  # area 5 never joined: 3 is 4's only neighbour
    assert len(res.status) == strong.Tsim and np.isfinite(res.eta)


def test_diag_with_the_whole_network_lmi_redesigns_every_area_and_says_so():
    """The default (centralized) synthesis has no local redesign: every area's S_i is new, spec follows."""
    net = pnsmpc.load_scenario("pnp")
    ctrl = make_controller(network_at(net, 0), "Dss", "diag", controller="admm")
    assert ctrl.spec.design_scope == "whole network" and ctrl.spec.terminal is not None
    at50 = network_at(net, 50)
    out = ctrl.handle_event(PLUG, at50)
    assert out["accepted"] and out["redesigned"] == [1, 2, 3, 4, 5] and "every area" in out["reason"]
    design = ctrl.spec.terminal
    assert design.certificate.passed and design.S.shape == (4 * at50.n_areas,) * 2
    np.testing.assert_array_equal(ctrl.spec.S, design.S)
    for i, area in enumerate(ctrl.areas):
        np.testing.assert_array_equal(area.S, design.S[4 * i:4 * i + 4, 4 * i:4 * i + 4])
    assert sum(a.level for a in ctrl.areas) == pytest.approx(design.level, rel=1e-12)


@pytest.mark.parametrize("mpc", ["zero", "diag"])
def test_a_load_beyond_an_input_bound_is_infeasible_load_as_in_the_centralized_controller(mpc):
    net = pnsmpc.load_scenario("scenario1")
    ctrl = make_controller(net, "Dss", mpc, controller="admm", options=factory.event_options("admm", mpc))
    ref = make_controller(net, "Dss", "zero")
    x = np.full(net.n_states, 0.001)
    load = np.full(net.n_areas, 0.05)
    load[1] = 0.5 * net.u_max[1]
    assert ctrl.step(x, load).status == "optimal" and ref.step(x, load).status == "optimal"
    load[1] = 1.05 * net.u_max[1]  # area 2's equilibrium input is beyond its bound
    got, want = ctrl.step(x, load), ref.step(x, load)
    assert want.status == "infeasible_load" and got.status == "infeasible_load"
    assert got.extras["reason"].startswith("equilibrium input") and "area(s) 2 (" in got.extras["reason"]
    assert np.all(np.abs(got.u) <= net.u_max)


def test_pnp_closed_loop_records_the_local_redesigns_and_areas_talk_only_while_in():
    net = pnsmpc.load_scenario("pnp")
    res = pnsmpc.simulate_closed_loop(net, admm(net, "zero"))
    assert [(e["time"], e["action"], e["area"], e["accepted"], e["redesigned"]) for e in res.events] == [
        (50, "plug_in", 5, True, [2, 4, 5]), (100, "unplug", 4, True, [3, 5])]
    assert res.status == ["optimal"] * net.Tsim
    sent = res.communication.messages > 0
    assert np.array_equal(sent, res.present[:net.Tsim])  # every area in sends, an area out sends nothing


def test_sweep_on_pnp_redesigns_only_the_neighbourhood_for_admm(tmp_path):
    """Issue 12's acceptance run: the sweep builds admm for local redesign on a network with events."""
    import json

    from experiments import sweep

    out = tmp_path / "out"
    rc = sweep.main(["--scenario", "pnp", "--controller", "admm", "--discretization", "Dss",
                     "--out", str(out), "--no-plots", "--quiet"])
    assert rc == 0
    recs = {r["mpc"]: r for r in json.loads((out / "results.json").read_text())["experiments"]}
    assert sorted(recs) == ["diag", "zero"]
    for mpc, rec in recs.items():
        assert (rec["controller"], rec["status"]) == ("admm", "ok"), mpc
        join, leave = rec["events"]
        assert (join["time"], join["action"], join["area"], join["accepted"]) == (50, "plug_in", 5, True)
        assert join["redesigned"] == [2, 4, 5], mpc
        assert (leave["time"], leave["action"], leave["area"], leave["accepted"]) == (100, "unplug", 4, True)
        assert set(leave["redesigned"]) <= {3, 5}, mpc


def test_ranking_table_counts_the_redesigned_areas_of_each_event(tmp_path):
    """The ranking's design columns on pnp: centralized redesigns every area present, admm 3 then 2."""
    from experiments import sweep

    out = tmp_path / "out"
    rc = sweep.main(["--scenario", "pnp", "--controller", "centralized", "admm", "--discretization", "Dss",
                     "--mpc", "zero", "--out", str(out), "--no-plots", "--quiet"])
    assert rc == 0
    table = (out / "tables.md").read_text().split("### pnp\n", 1)[1].lstrip("\n").split("\n\n", 1)[0]
    header, _, *lines = table.splitlines()
    names = [c.strip() for c in header.strip("|").split(" | ")]
    rows = {r[2]: dict(zip(names, r)) for r in ([c.strip() for c in line.strip("|").split(" | ")] for line in lines)}
    assert rows["centralized"]["areas redesigned per event"] == "5 (t=50), 4 (t=100)"
    assert rows["admm"]["areas redesigned per event"] == "3 (t=50), 2 (t=100)"
    assert rows["centralized"]["design uses"] == "whole network" and rows["admm"]["design uses"] == "neighbours"
    initial, events = rows["admm"]["design time [s] (initial + events)"].split(" + ")
    assert float(initial) >= 0 and float(events) > 0
    assert len(names) == len(rows["admm"])  # no "|" inside a cell splits the row
