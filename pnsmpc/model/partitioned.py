"""A network model stored area by area: ``A_ii``, ``B_i``, ``L_i`` and ``A_ij`` for neighbours j.

Area i's rows of the model are::

    x_i' (or x_i(k+1)) = A_ii x_i + B_i u_i + L_i dP_L_i + sum_{j in N_i} A_ij x_j

For the continuous model and for the ``Dss`` discretization only the angle column
(``THETA``) of each ``A_ij`` is nonzero; ``D`` couples every area to every other and has no
partitioned form. Storage and assembly are O(M + E). For example:

>>> import pnsmpc
>>> from pnsmpc.model.partitioned import PartitionedModel
>>> net = pnsmpc.load_scenario("scenario1")
>>> pm = PartitionedModel.from_network(net, "Dss")      # or "continuous"
>>> i = net.area_index(2)                               # position of area id 2
>>> pm.A_ii(i).shape, pm.B_i(i).shape, pm.L_i(i).shape
((4, 4), (4, 1), (4, 1))
>>> sorted(pm.A_ij(i))                                  # neighbour positions j -> A_ij (4, 4)
[0, 2]
>>> pm.theta_columns(i)                                 # global state index of each neighbour's angle
array([0, 8])
>>> A, B, L = pm.assemble()                              # scipy.sparse CSR; assemble(sparse=False): dense

The same object is ``pnsmpc.continuous_model(net).partition`` (continuous blocks) and
``pnsmpc.discretize(model, "Dss").partition`` (discrete blocks).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from pnsmpc.errors import ModelError, NetworkError
from pnsmpc.network.graph import unique_positions
from pnsmpc.network.layout import STATES_PER_AREA, THETA

__all__ = ["AreaBlocks", "KINDS", "PartitionedModel"]

#: what a partitioned model describes
KINDS = ("continuous", "Dss")


@dataclass(frozen=True, eq=False)
class AreaBlocks:
    """Area i's rows of the model.

    Attributes
    ----------
    area_id : int
    A_ii : ndarray, shape (4, 4)
    B_i : ndarray, shape (4, 1)
    L_i : ndarray, shape (4, 1)
    A_ij : mapping of int to ndarray (4, 4)
        Coupling to each neighbour, keyed by the neighbour's position, in tie order.
    """

    area_id: int
    A_ii: np.ndarray
    B_i: np.ndarray
    L_i: np.ndarray
    A_ij: Mapping[int, np.ndarray]

    def __post_init__(self) -> None:
        nx = STATES_PER_AREA
        for name, shape in (("A_ii", (nx, nx)), ("B_i", (nx, 1)), ("L_i", (nx, 1))):
            got = np.shape(getattr(self, name))
            if got != shape:
                raise ModelError(f"area {self.area_id}: {name} has shape {got} but should be {shape}")
        for j, Aij in self.A_ij.items():
            if np.shape(Aij) != (nx, nx):
                raise ModelError(f"area {self.area_id}: A_ij[{j}] has shape {np.shape(Aij)} but should be {(nx, nx)}")

    @property
    def neighbours(self) -> tuple[int, ...]:
        """Positions of the neighbours, in tie order (the keys of ``A_ij``)."""
        return tuple(self.A_ij)

    def theta_coupling(self) -> np.ndarray:
        """The angle columns of the ``A_ij`` side by side, shape (4, n_neighbours), in tie order."""
        cols = [Aij[:, THETA] for Aij in self.A_ij.values()]
        return np.column_stack(cols) if cols else np.zeros((STATES_PER_AREA, 0))


@dataclass(frozen=True, eq=False)
class PartitionedModel:
    """A network model as per-area blocks (see the module docstring).

    Parameters
    ----------
    blocks : tuple of AreaBlocks
        One per area, in state order (position ``i`` owns states ``4i .. 4i+3``).
    kind : {"continuous", "Dss"}
    Ts : float or None
        Sampling time of a ``"Dss"`` model; None for ``"continuous"``.
    dropped : tuple of (int, int)
        Couplings ``(id_inside, id_outside)`` removed by :meth:`restrict` (empty otherwise).
    """

    blocks: tuple[AreaBlocks, ...]
    kind: str
    Ts: float | None = None
    dropped: tuple[tuple[int, int], ...] = ()
    _index: dict[int, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ModelError(f"partitioned model kind: expected one of {', '.join(KINDS)}, found {self.kind!r}")
        index = {b.area_id: k for k, b in enumerate(self.blocks)}
        if len(index) != len(self.blocks):
            raise NetworkError("area_ids", "expected unique area ids in the blocks, found a repeated id")
        for k, b in enumerate(self.blocks):
            for j in b.A_ij:
                if not 0 <= j < len(self.blocks) or j == k:
                    raise ModelError(f"area {b.area_id}: A_ij key {j} is not another area's position in [0, {len(self.blocks)})")
        object.__setattr__(self, "_index", index)

    # -- sizes and lookup ------------------------------------------------------------------
    @property
    def n_areas(self) -> int:
        return len(self.blocks)

    @property
    def n_states(self) -> int:
        return STATES_PER_AREA * len(self.blocks)

    @property
    def area_ids(self) -> tuple[int, ...]:
        return tuple(b.area_id for b in self.blocks)

    def index(self, area_id: int) -> int:
        """Position of the area with this id; :class:`NetworkError` if unknown."""
        try:
            return self._index[area_id]
        except KeyError:
            raise NetworkError("area", f"expected the id of an existing area, found unknown id {area_id!r}") from None

    def area_slice(self, index: int) -> slice:
        """States of the area at position ``index``."""
        return slice(STATES_PER_AREA * index, STATES_PER_AREA * (index + 1))

    # -- per-area data -----------------------------------------------------------------------
    def A_ii(self, index: int) -> np.ndarray:
        return self.blocks[index].A_ii

    def B_i(self, index: int) -> np.ndarray:
        return self.blocks[index].B_i

    def L_i(self, index: int) -> np.ndarray:
        return self.blocks[index].L_i

    def A_ij(self, index: int) -> Mapping[int, np.ndarray]:
        """``{j: A_ij}`` for the neighbours j (positions) of area ``index``, in tie order."""
        return self.blocks[index].A_ij

    def neighbours(self, index: int) -> tuple[int, ...]:
        """Positions of the neighbours of area ``index``, in tie order."""
        return self.blocks[index].neighbours

    def theta_columns(self, index: int) -> np.ndarray:
        """Global state index ``4 j + THETA`` of each neighbour's angle, in tie order."""
        return np.array([STATES_PER_AREA * j + THETA for j in self.blocks[index].A_ij], dtype=int)

    def theta_coupling(self, index: int) -> np.ndarray:
        """The angle columns of the ``A_ij`` side by side, shape (4, n_neighbours).

        Area i's rows read ``A_ii x_i + B_i u_i + L_i dP_L_i + theta_coupling(i) @ x[theta_columns(i)]``
        (exact when only the angle columns of the ``A_ij`` are nonzero: see :meth:`angle_only`).
        """
        return self.blocks[index].theta_coupling()

    def angle_only(self) -> bool:
        """Whether every ``A_ij`` is zero outside its angle column."""
        mask = np.ones(STATES_PER_AREA, dtype=bool)
        mask[THETA] = False
        return all(not np.any(Aij[:, mask]) for b in self.blocks for Aij in b.A_ij.values())

    # -- global matrices -----------------------------------------------------------------------
    def assemble(self, sparse: bool = True) -> tuple:
        """Global ``A`` (n, n), ``B`` (n, M), ``L`` (n, M).

        Parameters
        ----------
        sparse : bool
            CSR matrices (default, O(M + E) memory) or dense ndarrays.

        Returns
        -------
        (A, B, L)
        """
        A, B, L = self.A_sparse(), self._input_sparse("B_i"), self._input_sparse("L_i")
        if sparse:
            return A, B, L
        return A.toarray(), B.toarray(), L.toarray()

    def A_sparse(self) -> sp.csr_matrix:
        """Global ``A`` as CSR, assembled from the blocks (explicit zeros dropped)."""
        rows, cols, vals, nx = [], [], [], STATES_PER_AREA
        r = np.repeat(np.arange(nx), nx)
        c = np.tile(np.arange(nx), nx)
        for i, b in enumerate(self.blocks):
            for j, blk in ((i, b.A_ii), *b.A_ij.items()):
                rows.append(nx * i + r)
                cols.append(nx * j + c)
                vals.append(np.asarray(blk, dtype=float).ravel())
        n = self.n_states
        if not rows:
            return sp.csr_matrix((n, n))
        A = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
        A.eliminate_zeros()
        return A

    def _input_sparse(self, name: str) -> sp.csr_matrix:
        M = self.n_areas
        vals = np.concatenate([np.asarray(getattr(b, name), dtype=float).ravel() for b in self.blocks]) if M else np.zeros(0)
        rows = np.arange(STATES_PER_AREA * M)
        out = sp.csr_matrix((vals, (rows, rows // STATES_PER_AREA)), shape=(STATES_PER_AREA * M, M))
        out.eliminate_zeros()
        return out

    # -- sub-networks -------------------------------------------------------------------------------
    def restrict(self, area_ids: Iterable[int]) -> PartitionedModel:
        """The rows and columns of these areas (kept in this model's order).

        The blocks are kept as they are: ``A_ii`` still holds the tie terms of ties to areas
        outside (the sub-model sees those areas' states as zero), so
        ``restrict(ids).assemble()`` equals the original matrices restricted to the rows and
        columns of ``ids``. The couplings ``A_ij`` to areas outside are dropped and listed in
        ``dropped`` as ``(id_inside, id_outside)``. For the model of a network whose ties to
        the outside are physically gone, build the model of that sub-network instead.

        Raises
        ------
        NetworkError
            If an id is unknown or repeated.
        """
        order = sorted(unique_positions(area_ids, self.index))
        new_pos = {old: new for new, old in enumerate(order)}
        blocks, dropped = [], []
        for k in order:
            b = self.blocks[k]
            A_ij = {}
            for j, Aij in b.A_ij.items():
                if j in new_pos:
                    A_ij[new_pos[j]] = Aij
                else:
                    dropped.append((b.area_id, self.blocks[j].area_id))
            blocks.append(AreaBlocks(b.area_id, b.A_ii, b.B_i, b.L_i, A_ij))
        return PartitionedModel(tuple(blocks), self.kind, self.Ts, tuple(dropped))

    # -- constructors -----------------------------------------------------------------------------
    @classmethod
    def from_dense(cls, A: np.ndarray, B: np.ndarray, L: np.ndarray, graph, kind: str,
                   Ts: float | None = None, tol: float = 0.0) -> PartitionedModel:
        """Blocks cut from dense ``A``, ``B``, ``L`` along a coupling graph.

        Parameters
        ----------
        A, B, L : ndarray, shapes (4M, 4M), (4M, M), (4M, M)
        graph : CouplingGraph
            Gives the area ids and, for each area, its neighbours (tie order).
        kind : {"continuous", "Dss"}
        Ts : float, optional
        tol : float
            Largest magnitude allowed outside the blocks (``A`` between non-neighbours,
            ``B`` and ``L`` outside each area's own column).

        Raises
        ------
        ModelError
            If a shape is wrong or an entry outside the blocks exceeds ``tol`` (e.g. the
            ``D`` discretization, which couples every area to every other).
        """
        M, nx = graph.n_areas, STATES_PER_AREA
        n = nx * M
        for name, X, shape in (("A", A, (n, n)), ("B", B, (n, M)), ("L", L, (n, M))):
            if np.shape(X) != shape:
                raise ModelError(f"{name} has shape {np.shape(X)} but should be {shape} for {M} areas")
        pattern_A = np.zeros((M, M), dtype=bool)
        blocks = []
        for i in range(M):
            r = slice(nx * i, nx * (i + 1))
            nbrs = [j for j, _ in graph.neighbours(i)]
            pattern_A[i, [i, *nbrs]] = True
            blocks.append(AreaBlocks(graph.area_ids[i], A[r, r].copy(), B[r, i : i + 1].copy(), L[r, i : i + 1].copy(),
                                     {j: A[r, nx * j : nx * (j + 1)].copy() for j in nbrs}))
        outside = [("A", np.abs(A) * ~np.kron(pattern_A, np.ones((nx, nx), dtype=bool))),
                   ("B", np.abs(B) * ~np.kron(np.eye(M, dtype=bool), np.ones((nx, 1), dtype=bool))),
                   ("L", np.abs(L) * ~np.kron(np.eye(M, dtype=bool), np.ones((nx, 1), dtype=bool)))]
        for name, X in outside:
            worst = X.max(initial=0.0)
            if worst > tol:
                raise ModelError(f"{name} has an entry of magnitude {worst:.3g} outside the area blocks (tol {tol:g}): "
                                  "the model does not have the network's partitioned structure")
        return cls(tuple(blocks), kind, Ts)

    @classmethod
    def from_network(cls, network, kind: str = "Dss", Ts: float | None = None) -> PartitionedModel:
        """The partitioned continuous model, or its ``Dss`` discretization, of a network.

        Parameters
        ----------
        network : Network
        kind : {"continuous", "Dss"}
        Ts : float, optional
            Sampling time of ``"Dss"`` (default ``network.Ts``).
        """
        # imported here: the model modules build PartitionedModel objects themselves
        from pnsmpc.model.continuous import continuous_model
        from pnsmpc.model.discretize import discretize

        if kind not in KINDS:
            raise ModelError(f"partitioned model kind: expected one of {', '.join(KINDS)}, found {kind!r}")
        cont = continuous_model(network)
        if kind == "continuous":
            return cont.partition
        return discretize(cont, "Dss", network.Ts if Ts is None else Ts).partition
