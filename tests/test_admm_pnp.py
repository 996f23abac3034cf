"""admm on the ``pnp`` scenario: local redesign on plug-in / unplug, cross-checked against the
centralized MPC; the pnp scenario through the sweep (admm and pnp-dempc)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import scipy.io
import scipy.linalg
from conftest import short_pnp

import pnsmpc
from experiments import sweep
from pnsmpc import factory, make_controller
from pnsmpc.control.centralized import CentralizedMpc
from pnsmpc.model.continuous import continuous_model
from pnsmpc.model.discretize import discretize
from pnsmpc.mpc.problem import mpc_problem
from pnsmpc.network.events import Event, network_at
from pnsmpc.network.netfile import write_network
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
        assert a.neighbours == tuple(j for j, _ in after.neighbours(a.index))
    ref = discretize(continuous_model(after), "Dss", after.Ts)
    for got, want in ((ctrl.spec.model.A, ref.A), (ctrl.spec.model.B, ref.B), (ctrl.spec.model.L, ref.L)):
        np.testing.assert_array_equal(got, want)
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
        for _ in range(2):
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
    net = short_pnp(pnsmpc.load_scenario("pnp"))
    strong = dataclasses.replace(net, ties=tuple(TieLine(t.between, 40.0) if 5 in t.between else t
                                                 for t in net.ties))
    ctrl = admm(strong, "diag")
    calls, handle = [], ctrl.handle_event

    def spy(event, after):  # what the controller holds before and after each event
        state = lambda: (list(ctrl.areas), ctrl.network, ctrl.mailbox, ctrl.spec.terminal)  # noqa: E731
        before = state()
        out = handle(event, after)
        calls.append((out, before, state()))
        return out

    ctrl.handle_event = spy
    res = pnsmpc.simulate_closed_loop(strong, ctrl)
    (out, before, after), _ = calls
    assert not out["accepted"] and out["redesigned"] == []
    assert out["reason"].startswith("refused") and "infeasible" in out["reason"]
    assert all(a is b for a, b in zip(before[0], after[0])) and len(before[0]) == len(after[0])  # nothing changed
    assert all(a is b for a, b in zip(before[1:], after[1:]))
    first, second = res.events
    assert (first["action"], first["area"], first["accepted"], first["redesigned"]) == ("plug_in", 5, False, [])
    assert not res.present[:, 4].any() and np.isnan(res.u[:, 4]).all()
    assert (second["action"], second["area"], second["accepted"]) == ("unplug", 4, True)
    assert set(second["redesigned"]) <= {3}  # area 5 never joined: 3 is 4's only neighbour
    assert res.status == ["optimal"] * strong.Tsim and np.isfinite(res.eta)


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


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """The sweep on the pnp scenario (in 15 samples, :func:`conftest.short_pnp`): centralized and
    admm with MPCzero, admm and pnp-dempc with MPCdiag (the sweep builds admm for local redesign)."""
    root = tmp_path_factory.mktemp("pnp")
    write_network(short_pnp(), root / "pnp.toml")
    records, outs = {}, []
    for controllers, mpc in ((["centralized", "admm"], "zero"), (["admm", "pnp-dempc"], "diag")):
        out = root / mpc
        assert sweep.main(["--network", str(root / "pnp.toml"), "--controller", *controllers, "--mpc", mpc,
                           "--discretization", "Dss", "--out", str(out), "--no-plots", "--quiet"]) == 0
        records.update({(r["controller"], r["mpc"]): r for r in json.loads((out / "results.json").read_text())["experiments"]})
        outs.append(out)
    return records, outs


def test_the_sweep_records_the_local_redesigns_of_admm_and_pnp_dempc(swept):
    records, _ = swept
    assert sorted(records) == [("admm", "diag"), ("admm", "zero"), ("centralized", "zero"), ("pnp-dempc", "diag")]
    for key in (("admm", "zero"), ("admm", "diag"), ("pnp-dempc", "diag")):
        rec = records[key]
        assert rec["status"] == "ok", key
        join, leave = rec["events"]
        assert (join["time"], join["action"], join["area"], join["accepted"]) == (5, "plug_in", 5, True)
        assert join["redesigned"] == [2, 4, 5], key
        assert (leave["time"], leave["action"], leave["area"], leave["accepted"]) == (10, "unplug", 4, True)
        assert set(leave["redesigned"]) <= {3, 5}, key


def test_areas_talk_only_while_in(swept):
    """admm: every area in sends, an area out sends nothing; pnp-dempc: no online communication,
    each area computes only while it is in."""
    _, (zero, diag) = swept
    path = zero / "pnp" / "Dss_admm_MPCzero" / "dataSim.mat"
    res, mat = pnsmpc.load_mat(path), scipy.io.loadmat(path)  # load_mat keeps no communication counts
    assert res.status == ["optimal"] * 15
    assert [(e["time"], e["redesigned"]) for e in res.events] == [(5, [2, 4, 5]), (10, [3, 5])]
    assert np.array_equal(mat["messages"] > 0, res.present[:15])
    path = diag / "pnp" / "Dss_pnp-dempc_MPCdiag" / "dataSim.mat"
    res, mat = pnsmpc.load_mat(path), scipy.io.loadmat(path)
    assert mat["messages"].shape == (15, 5) and not mat["messages"].any() and not mat["floats"].any()
    assert np.array_equal(mat["areaTimes"] > 0, res.present[:15])
    assert np.isfinite(res.eta) and np.isfinite(res.phi)


def test_ranking_table_counts_the_redesigned_areas_of_each_event(swept):
    """The ranking's design columns on pnp: centralized redesigns every area present, admm 3 then 2."""
    _, (zero, _) = swept
    table = (zero / "tables.md").read_text().split("### pnp\n", 1)[1].lstrip("\n").split("\n\n", 1)[0]
    header, _, *lines = table.splitlines()
    names = [c.strip() for c in header.strip("|").split(" | ")]
    rows = {r[2]: dict(zip(names, r)) for r in ([c.strip() for c in line.strip("|").split(" | ")] for line in lines)}
    assert rows["centralized"]["areas redesigned per event"] == "5 (t=5), 4 (t=10)"
    assert rows["admm"]["areas redesigned per event"] == "3 (t=5), 2 (t=10)"
    assert rows["centralized"]["design uses"] == "whole network" and rows["admm"]["design uses"] == "neighbours"
    initial, events = rows["admm"]["design time [s] (initial + events)"].split(" + ")
    assert float(initial) >= 0 and float(events) > 0
    assert len(names) == len(rows["admm"])  # no "|" inside a cell splits the row
