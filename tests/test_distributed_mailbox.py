"""The mailbox: neighbour-only messages, counted; the controllers only talk through it."""

from __future__ import annotations

import numpy as np
import pytest

import pnsmpc
from pnsmpc.distributed.common import make_mailbox
from pnsmpc.distributed.mailbox import Mailbox
from pnsmpc.errors import ModelError, PnsmpcError
from pnsmpc.factory import make_controller


def test_refuses_a_non_neighbour_and_counts_nothing():
    box = Mailbox([[1], [0, 2], [1]])
    with pytest.raises(ModelError, match="not a neighbour"):
        box.send(0, 2, [1.0, 2.0])
    assert box.floats.sum() == 0 and box.messages.sum() == 0
    assert issubclass(ModelError, PnsmpcError) and issubclass(ModelError, ValueError)


def test_counts_and_reset_step():
    box = Mailbox([[1], [0, 2], [1]])
    box.send(1, 0, np.arange(3.0))
    box.send(1, 2, np.arange(5.0))
    box.new_round()
    np.testing.assert_array_equal(box.floats, [0, 8, 0])
    np.testing.assert_array_equal(box.messages, [0, 2, 0])
    np.testing.assert_array_equal(box.receive(2, 1), np.arange(5.0))
    with pytest.raises(ModelError, match="no unread message"):
        box.receive(2, 1)
    box.reset_step()
    assert box.rounds == 0 and box.floats.sum() == 0
    np.testing.assert_array_equal(box.receive(0, 1), np.arange(3.0))  # unread messages survive


def test_refuses_to_overwrite_an_unread_message():
    box = Mailbox([[1], [0]])
    box.send(0, 1, [1.0])
    with pytest.raises(ModelError, match="before 1 read"):
        box.send(0, 1, [2.0])


def test_refuses_an_asymmetric_graph():
    with pytest.raises(ModelError, match="not symmetric"):
        Mailbox([[1], []])


def test_scenario1_non_neighbours_refused():
    net = pnsmpc.load_scenario("scenario1")
    box = make_mailbox(net)
    tied = {frozenset((i, j)) for i, j, _ in net.tie_indices()}
    pairs = [(i, j) for i in range(net.n_areas) for j in range(net.n_areas)
             if i != j and frozenset((i, j)) not in tied]
    assert pairs  # scenario 1 is a chain: some pairs are not tied
    for i, j in pairs:
        with pytest.raises(ModelError):
            box.send(i, j, [0.0])


class _SpyMailbox(Mailbox):
    """Records every (src, dst) of a send and of a receive."""

    def __init__(self, neighbours):
        super().__init__(neighbours)
        self.pairs = set()

    def send(self, src, dst, payload):
        self.pairs.add((src, dst))
        super().send(src, dst, payload)

    def receive(self, dst, src):
        self.pairs.add((src, dst))
        return super().receive(dst, src)


@pytest.mark.parametrize("kind", ["jacobi", "admm"])
def test_iterates_use_only_neighbours_data(kind):
    """Every message of a step goes between tie-line neighbours; an area's local parameter
    vector holds only its own measurements and what its neighbours sent it."""
    net = pnsmpc.load_scenario("scenario2")
    ctrl = make_controller(net, "Dss", "zero", controller=kind)
    spy = _SpyMailbox([[j for j, _ in net.neighbours(i)] for i in range(net.n_areas)])
    ctrl.mailbox = spy
    x = np.random.default_rng(0).normal(size=net.n_states) * 0.01
    ctrl.step(x, np.full(net.n_areas, 0.05))
    tied = {frozenset((i, j)) for i, j, _ in net.tie_indices()}
    assert spy.pairs and all(frozenset(p) in tied for p in spy.pairs)
    # area 0's first-round data: its neighbours' measured angles, nobody else's
    area = ctrl.areas[0]
    d = len(area.neighbours)
    np.testing.assert_array_equal(area.p[:4], x[:4])
    if kind == "admm":
        np.testing.assert_array_equal(area.p[5:5 + d], x[[4 * j for j in area.neighbours]])
