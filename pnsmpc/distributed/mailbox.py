"""The one channel between local controllers: neighbour-only messages, counted.

A :class:`Mailbox` is built from the coupling graph (an area's neighbours are the areas it
shares a tie-line with). Local controllers exchange data only through it:
``send(src, dst, payload)`` refuses a destination that is not a neighbour of ``src`` with
:class:`ModelError`, and ``receive(dst, src)`` takes the payload ``src`` sent to ``dst``
out of the box. A channel holds one message: sending onto an unread one is refused too,
so a message can never be silently overwritten before it is read. Per step (between two :meth:`Mailbox.reset_step` calls) it counts the
communication rounds, and the messages and floats each area sent.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from pnsmpc.errors import ModelError

__all__ = ["Mailbox"]




class Mailbox:
    """Neighbour-only message passing with per-step counters.

    Parameters
    ----------
    neighbours : sequence of iterables of int
        ``neighbours[i]``: the areas area ``i`` may send to (and receive from). The graph
        must be symmetric.

    Attributes
    ----------
    rounds : int
        Communication rounds this step (:meth:`new_round` calls).
    messages, floats : ndarray of int, shape (M,)
        Messages and floats each area sent this step.
    """

    def __init__(self, neighbours: Sequence[Iterable[int]]) -> None:
        self.neighbours = tuple(frozenset(int(j) for j in nb) for nb in neighbours)
        M = len(self.neighbours)
        for i, nb in enumerate(self.neighbours):
            for j in nb:
                if not 0 <= j < M or j == i:
                    raise ModelError(f"neighbours[{i}] contains {j}, expected areas 0..{M - 1} other than {i}")
                if i not in self.neighbours[j]:
                    raise ModelError(f"neighbours is not symmetric: {j} in neighbours[{i}] "
                                       f"but {i} not in neighbours[{j}]")
        self._box: dict[tuple[int, int], np.ndarray] = {}
        self._messages = [0] * M  # plain ints: cheaper to count than numpy scalars
        self._floats = [0] * M
        self.rounds = 0

    @property
    def messages(self) -> np.ndarray:
        return np.array(self._messages, dtype=int)

    @property
    def floats(self) -> np.ndarray:
        return np.array(self._floats, dtype=int)

    @property
    def n_areas(self) -> int:
        return len(self.neighbours)

    def _check_area(self, name: str, value: int) -> None:
        if not 0 <= value < self.n_areas:
            raise ModelError(f"{name} is {value}, expected an area 0..{self.n_areas - 1}")

    def send(self, src: int, dst: int, payload: np.ndarray) -> None:
        """Deliver ``payload`` (an array of floats) from area ``src`` to its neighbour ``dst``.

        Raises
        ------
        ModelError
            When ``dst`` is not a neighbour of ``src``, or the last message from ``src`` to
            ``dst`` is still unread (nothing is delivered or counted).
        """
        if not (0 <= src < len(self.neighbours) and 0 <= dst < len(self.neighbours)):
            self._check_area("src", src)
            self._check_area("dst", dst)
        if dst not in self.neighbours[src]:
            raise ModelError(f"area {src} may not send to area {dst}: not a neighbour "
                               f"(neighbours of {src}: {sorted(self.neighbours[src])})")
        if (src, dst) in self._box:
            raise ModelError(f"area {src} sends to area {dst} before {dst} read the previous message")
        data = np.array(payload, dtype=float).ravel()  # a copy: the sender may reuse its array
        self._box[(src, dst)] = data
        self._messages[src] += 1
        self._floats[src] += data.size

    def receive(self, dst: int, src: int) -> np.ndarray:
        """Take the payload area ``src`` sent to area ``dst`` out of the box."""
        try:
            return self._box.pop((src, dst))
        except KeyError:
            raise ModelError(f"area {dst} has no unread message from area {src}") from None

    def new_round(self) -> None:
        """Count one communication round (every area may send once per neighbour)."""
        self.rounds += 1

    def reset_step(self) -> None:
        """Zero the counters (start of a sampling step); unread messages are kept."""
        M = len(self.neighbours)
        self._messages = [0] * M
        self._floats = [0] * M
        self.rounds = 0

    def clear(self) -> None:
        """Zero the counters and drop every unread message."""
        self.reset_step()
        self._box.clear()
