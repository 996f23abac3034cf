"""The coupling graph of a network: areas (by id and position) and tie-lines (with P).

A :class:`CouplingGraph` is built once, in O(M + E) time, and answers neighbour queries
in O(degree). Positions are the state order of the network: the area at position ``i``
owns states ``4i .. 4i+3`` and input ``i``. A graph is immutable: :meth:`add_area`,
:meth:`remove_area` and :meth:`subgraph` return new graphs (the areas keep their relative
order, so positions after a removed area shift down by one). For example:

>>> g = CouplingGraph([1, 2, 3], [(1, 2, 4.0), (2, 3, 2.0)])
>>> g.neighbours(g.index(2))
((0, 4.0), (2, 2.0))
>>> g.remove_area(2).components()
((1,), (3,))
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence

from pnsmpc.errors import NetworkError

__all__ = ["CouplingGraph"]


class CouplingGraph:
    """Undirected graph of areas joined by tie-lines.

    Parameters
    ----------
    area_ids : sequence of int
        Area ids in state order (unique).
    ties : sequence of (int, int, float)
        Tie-lines ``(id_a, id_b, P)`` between two distinct known areas, at most one per
        pair, ``P > 0``. Their order is the tie order of :meth:`neighbours`.

    Raises
    ------
    NetworkError
        If an id repeats, a tie names an unknown id or one area twice, a pair is tied
        twice, or ``P`` is not a finite number > 0.
    """

    __slots__ = ("_ids", "_index", "_ties", "_adjacency", "_tie_indices")

    def __init__(self, area_ids: Sequence[int], ties: Sequence[tuple[int, int, float]] = ()) -> None:
        ids = tuple(int(a) for a in area_ids)
        index: dict[int, int] = {}
        for k, a in enumerate(ids):
            if a in index:
                raise NetworkError("area_ids", f"expected unique ids, found {a} again")
            index[a] = k
        checked = tuple(_checked_tie(t, index, k) for k, t in enumerate(ties, start=1))
        pairs = {frozenset(t[:2]) for t in checked}
        if len(pairs) != len(checked):
            raise NetworkError("ties", "expected at most one tie per pair of areas, found a pair tied twice")
        self._build(ids, index, checked)

    def _build(self, ids: tuple[int, ...], index: dict[int, int], ties: tuple[tuple[int, int, float], ...]) -> None:
        adjacency: list[list[tuple[int, float]]] = [[] for _ in ids]
        tie_indices = []
        for a, b, P in ties:
            i, j = index[a], index[b]
            adjacency[i].append((j, P))
            adjacency[j].append((i, P))
            tie_indices.append((i, j, P))
        self._ids = ids
        self._index = index
        self._ties = ties
        self._adjacency = tuple(tuple(nb) for nb in adjacency)
        self._tie_indices = tuple(tie_indices)

    @classmethod
    def _trusted(cls, ids: tuple[int, ...], ties: tuple[tuple[int, int, float], ...]) -> CouplingGraph:
        """A graph from already validated data (no checks)."""
        graph = cls.__new__(cls)
        graph._build(ids, {a: k for k, a in enumerate(ids)}, ties)
        return graph

    @classmethod
    def from_network(cls, network) -> CouplingGraph:
        """The graph of a validated :class:`~pnsmpc.network.network.Network` (no re-validation)."""
        ids = tuple(a.id for a in network.areas)
        return cls._trusted(ids, tuple((t.between[0], t.between[1], float(t.P)) for t in network.ties))

    # -- queries -------------------------------------------------------------------------
    @property
    def area_ids(self) -> tuple[int, ...]:
        """Area ids in state order."""
        return self._ids

    @property
    def n_areas(self) -> int:
        return len(self._ids)

    @property
    def ties(self) -> tuple[tuple[int, int, float], ...]:
        """Tie-lines ``(id_a, id_b, P)`` in tie order."""
        return self._ties

    def __contains__(self, area_id: object) -> bool:
        return area_id in self._index

    def __repr__(self) -> str:
        return f"CouplingGraph({self.n_areas} areas, {len(self._ties)} ties)"

    def index(self, area_id: int) -> int:
        """Position of the area with this id, O(1).

        Raises
        ------
        NetworkError
            If no area has this id.
        """
        try:
            return self._index[area_id]
        except KeyError:
            raise NetworkError("area", f"expected the id of an existing area, found unknown id {area_id!r}") from None

    def neighbours(self, index: int) -> tuple[tuple[int, float], ...]:
        """Neighbours ``(j, P_ij)`` (positions) of the area at position ``index``, in tie order, O(1)."""
        if not 0 <= index < len(self._ids):
            raise NetworkError("area index", f"expected a position in [0, {len(self._ids)}), found {index}")
        return self._adjacency[index]

    def neighbour_ids(self, area_id: int) -> tuple[tuple[int, float], ...]:
        """Neighbours ``(id_j, P_ij)`` of the area with this id, in tie order."""
        return tuple((self._ids[j], P) for j, P in self._adjacency[self.index(area_id)])

    def degree(self, index: int) -> int:
        """Number of tie-lines of the area at position ``index``."""
        return len(self.neighbours(index))

    def tie_indices(self) -> tuple[tuple[int, int, float], ...]:
        """Tie-lines as ``(i, j, P)`` with ``i, j`` positions, each once, in tie order."""
        return self._tie_indices

    def components(self) -> tuple[tuple[int, ...], ...]:
        """Connected components as tuples of area ids (each in state order).

        Components are ordered by their first area. An area with no path to the others is
        a component of its own.
        """
        seen = [False] * len(self._ids)
        out = []
        for start in range(len(self._ids)):
            if seen[start]:
                continue
            seen[start] = True
            members, queue = [start], deque([start])
            while queue:
                for j, _ in self._adjacency[queue.popleft()]:
                    if not seen[j]:
                        seen[j] = True
                        members.append(j)
                        queue.append(j)
            out.append(tuple(self._ids[k] for k in sorted(members)))
        return tuple(out)

    def is_connected(self) -> bool:
        """Whether every area has a path to every other (a graph of one area is connected)."""
        return len(self.components()) <= 1

    # -- new graphs ------------------------------------------------------------------------
    def subgraph(self, area_ids: Iterable[int]) -> CouplingGraph:
        """The graph of these areas (in this graph's order) and the ties among them.

        Raises
        ------
        NetworkError
            If an id is unknown or repeated.
        """
        keep = self._positions(area_ids)
        ids = tuple(self._ids[k] for k in sorted(keep))
        inside = set(ids)
        return self._trusted(ids, tuple(t for t in self._ties if t[0] in inside and t[1] in inside))

    def boundary_ties(self, area_ids: Iterable[int]) -> tuple[tuple[int, int, float], ...]:
        """Ties ``(id_inside, id_outside, P)`` with exactly one end among these areas, in tie order."""
        inside = {self._ids[k] for k in self._positions(area_ids)}
        out = []
        for a, b, P in self._ties:
            if (a in inside) != (b in inside):
                out.append((a, b, P) if a in inside else (b, a, P))
        return tuple(out)

    def remove_area(self, area_id: int) -> CouplingGraph:
        """A new graph without this area and its ties; later positions shift down by one."""
        self.index(area_id)
        return self._trusted(tuple(a for a in self._ids if a != area_id),
                             tuple(t for t in self._ties if area_id not in t[:2]))

    def add_area(self, area_id: int, ties: Mapping[int, float] | None = None) -> CouplingGraph:
        """A new graph with this area appended (last position) and tied to existing areas.

        Parameters
        ----------
        area_id : int
            A new id.
        ties : mapping of int to float, optional
            ``{neighbour_id: P}``; the new ties come after the existing ones, in mapping order.

        Raises
        ------
        NetworkError
            If the id exists, a neighbour is unknown or a ``P`` is not finite and > 0.
        """
        area_id = int(area_id)
        if area_id in self._index:
            raise NetworkError("area", f"expected a new area id, found existing id {area_id}")
        ids = self._ids + (area_id,)
        index = dict(self._index)
        index[area_id] = len(self._ids)
        new = tuple(_checked_tie((area_id, j, P), index, k)
                    for k, (j, P) in enumerate((ties or {}).items(), start=len(self._ties) + 1))
        return self._trusted(ids, self._ties + new)

    def _positions(self, area_ids: Iterable[int]) -> set[int]:
        return unique_positions(area_ids, self.index)


def _checked_tie(tie: tuple[int, int, float], index: Mapping[int, int], k: int) -> tuple[int, int, float]:
    field = f"tie[{k}]"
    if len(tie) != 3:
        raise NetworkError(field, f"expected (id_a, id_b, P), found {tie!r}")
    a, b, P = int(tie[0]), int(tie[1]), float(tie[2])
    for end in (a, b):
        if end not in index:
            raise NetworkError(field, f"expected ids of existing areas, found unknown id {end}")
    if a == b:
        raise NetworkError(field, f"expected two distinct areas, found a tie from area {a} to itself")
    if not (math.isfinite(P) and P > 0):
        raise NetworkError(f"{field}.P", f"expected a finite number > 0, found {P!r}")
    return a, b, P


def unique_positions(area_ids: Iterable[int], index: Callable[[int], int]) -> set[int]:
    """Positions ``index(id)`` of the given area ids; a repeated id is a :class:`NetworkError`."""
    positions: set[int] = set()
    for a in area_ids:
        k = index(a)
        if k in positions:
            raise NetworkError("area_ids", f"expected unique ids, found {a} again")
        positions.add(k)
    return positions
