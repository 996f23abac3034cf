"""Synthetic network generator (pnsmpc.network.synthetic); the sparse MPC is tested in test_sparse_mpc.py."""

from __future__ import annotations

import numpy as np
import pytest

from pnsmpc import PnsmpcError, read_network, write_network
from pnsmpc.network.synthetic import PARAMETER_RANGES, TIE_RANGE, grid_edges, synthetic_network


def _connected(net) -> bool:
    ids = net.area_ids
    adj = {i: set() for i in ids}
    for t in net.ties:
        a, b = t.between
        adj[a].add(b)
        adj[b].add(a)
    seen, todo = {ids[0]}, [ids[0]]
    while todo:
        for j in adj[todo.pop()] - seen:
            seen.add(j)
            todo.append(j)
    return len(seen) == len(ids)


@pytest.mark.parametrize("topology", ["ring_chords", "grid"])
@pytest.mark.parametrize("M", [2, 3, 5, 10, 20, 50, 100])
def test_generated_network_is_valid(M, topology):
    net = synthetic_network(M, topology, seed=3)
    assert net.n_areas == M and net.n_states == 4 * M
    assert _connected(net)
    for key, (lo, hi) in PARAMETER_RANGES.items():
        vals = np.array([getattr(a, key) for a in net.areas])
        assert np.all((vals >= lo) & (vals <= hi)), key
    P = np.array([t.P for t in net.ties])
    assert np.all((P >= TIE_RANGE[0]) & (P <= TIE_RANGE[1]))
    cells = [(s.time, s.area) for s in net.load_steps]
    assert len(set(cells)) == len(cells) <= M  # one step per sample and area: the file reads back
    u_max = {a.id: a.u_max for a in net.areas}
    for s in net.load_steps:
        assert 0.05 <= abs(s.level) <= 0.4 * u_max[s.area] + 1e-4
        assert 5 <= s.time < net.Tsim
    assert np.all(np.abs(net.load_profile()) <= 0.5 * net.u_max)


def test_ring_has_ring_plus_chords():
    net = synthetic_network(20, "ring_chords", seed=1, n_chords=7)
    pairs = {frozenset(t.between) for t in net.ties}
    assert len(pairs) == 27
    assert all(frozenset((k, k % 20 + 1)) in pairs for k in range(1, 21))


def test_grid_edges():
    assert grid_edges(4) == [(0, 1), (0, 2), (1, 3), (2, 3)]
    assert len(grid_edges(100)) == 180


def test_seeded_and_streams_independent():
    a = synthetic_network(10, seed=5)
    assert a == synthetic_network(10, seed=5)
    assert a != synthetic_network(10, seed=6)
    b = synthetic_network(10, seed=5, n_load_steps=3)
    assert a.areas == b.areas and a.ties == b.ties and len(b.load_steps) == 3
    c = synthetic_network(10, seed=5, n_chords=0)
    assert a.areas == c.areas


def test_writes_an_ordinary_network_file(tmp_path):
    net = synthetic_network(12, "grid", seed=2, Tsim=50)
    path = tmp_path / "grid12.toml"
    write_network(net, path)
    assert read_network(path) == net


@pytest.mark.parametrize("kwargs, field", [
    ({"M": 1}, "M"), ({"M": 2.5}, "M"), ({"M": True}, "M"), ({"M": 5, "topology": "star"}, "topology"),
    ({"M": 5, "seed": -1}, "seed"), ({"M": 5, "seed": None}, "seed"), ({"M": 5, "Tsim": 5}, "Tsim"),
    ({"M": 5, "n_chords": -1}, "n_chords"), ({"M": 5, "n_chords": 6}, "n_chords"),
    ({"M": 5, "topology": "grid", "n_chords": 2}, "n_chords"), ({"M": 5, "n_load_steps": -2}, "n_load_steps"),
])
def test_invalid_arguments(kwargs, field):
    with pytest.raises(ValueError) as info:
        synthetic_network(**kwargs)
    assert isinstance(info.value, PnsmpcError)
    assert info.value.field == field
    assert "expected" in str(info.value)


def test_cli_writes_file(tmp_path):
    from pnsmpc.network.synthetic import main

    out = tmp_path / "s.toml"
    assert main(["6", "--topology", "grid", "--seed", "4", "--out", str(out)]) == 0
    assert read_network(out) == synthetic_network(6, "grid", seed=4)


def _profile_of_every_draw(net, seed: int, draws: int) -> np.ndarray:
    """The load profile of the generator's draws applied one after the other (the last one at a
    sample and area wins), drawn again here from the documented stream."""
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[2])
    times = np.sort(rng.integers(5, net.Tsim // 2 + 1, size=draws))
    where = rng.integers(0, net.n_areas, size=draws)
    frac, sign = rng.uniform(0.0, 1.0, size=draws), rng.choice((-1.0, 1.0), size=draws)
    profile = np.zeros((net.Tsim, net.n_areas))
    for t, k, f, s in zip(times, where, frac, sign):
        hi = min(0.25, 0.4 * net.areas[k].u_max)
        profile[t:, k] = round(float(s * (0.05 + f * (hi - 0.05))), 4)
    return profile


def test_draws_at_one_sample_and_area_keep_the_later_level(tmp_path):
    net = synthetic_network(50, "ring_chords", seed=3)  # 4 of its 50 draws repeat a (time, area)
    assert len(net.load_steps) == 46
    np.testing.assert_array_equal(net.load_profile(), _profile_of_every_draw(net, 3, 50))
    write_network(net, tmp_path / "ring50.toml")
    assert read_network(tmp_path / "ring50.toml") == net
