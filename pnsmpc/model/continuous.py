"""Linear continuous-time model of a network, assembled from CasADi area models.

The network's right-hand side ``f(x, u, dP_L)`` is the stack of the area functions of
:mod:`pnsmpc.model.area`, each fed its neighbours' angles; ``A``, ``B``, ``L`` are the CasADi
Jacobians of ``f`` (the model is linear, so they are constant). The Jacobians are kept
sparse (O(M + E) nonzeros) and cut into per-area blocks (:attr:`ContinuousModel.partition`);
the dense ``A``, ``B``, ``L`` are built on first access only.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np
import scipy.sparse as sp

from pnsmpc.model.area import area_function
from pnsmpc.model.partitioned import AreaBlocks, PartitionedModel
from pnsmpc.network.layout import STATES_PER_AREA, THETA
from pnsmpc.network.network import Network

__all__ = ["ContinuousModel", "continuous_model", "network_rhs"]


@dataclass(frozen=True, eq=False)
class ContinuousModel:
    """``x' = A x + B u + L dP_L`` with areas of 4 states and 1 input each.

    Attributes
    ----------
    network : Network
        The network the model was built from.
    A_sparse : scipy.sparse.csr_matrix, shape (n, n)
    B_sparse, L_sparse : scipy.sparse.csr_matrix, shape (n, m)
        The CasADi Jacobians, sparse.
    partition : PartitionedModel
        The same matrices as per-area blocks (kind ``"continuous"``).
    A : ndarray, shape (n, n)
    B, L : ndarray, shape (n, m)
        Dense copies, built on first access (O(n^2) memory: avoid at large M).
    rhs : casadi.Function
        ``f(x, u, dP_L) -> xdot``, the symbolic model (used by integrators), built on first access.
    """

    network: Network
    A_sparse: sp.csr_matrix
    B_sparse: sp.csr_matrix
    L_sparse: sp.csr_matrix
    partition: PartitionedModel

    @cached_property
    def A(self) -> np.ndarray:
        return self.A_sparse.toarray()

    @cached_property
    def B(self) -> np.ndarray:
        return self.B_sparse.toarray()

    @cached_property
    def L(self) -> np.ndarray:
        return self.L_sparse.toarray()

    @cached_property
    def rhs(self) -> ca.Function:
        return network_rhs(self.network)

    @property
    def n_states(self) -> int:
        return self.A_sparse.shape[0]

    @property
    def n_areas(self) -> int:
        return self.B_sparse.shape[1]

    def area_slice(self, index: int) -> slice:
        """States of the area at position ``index``."""
        return slice(STATES_PER_AREA * index, STATES_PER_AREA * (index + 1))


def _network_xdot(network: Network) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """Symbols ``x, u, dP_L`` and the SX expression ``xdot`` of the whole network.

    Areas with the same number of ties share one mapped area function (one CasADi call per
    degree instead of one per area); the numeric parameters are folded into the expression.
    """
    M, n, graph = network.n_areas, network.n_states, network.graph
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u", M)
    load = ca.SX.sym("dP_L", M)
    by_degree: dict[int, list[int]] = {}
    for i in range(M):
        by_degree.setdefault(graph.degree(i), []).append(i)
    parts, rows = [], []
    for k, members in by_degree.items():
        parts.append(_degree_group_xdot(network, k, np.array(members), x, u, load))
        rows.append(_state_rows(np.array(members)))
    position = np.empty(n, dtype=int)
    position[np.concatenate(rows)] = np.arange(n)
    return x, u, load, ca.vertcat(*parts)[position.tolist()]


def _state_rows(areas: np.ndarray) -> np.ndarray:
    """State indices of these areas, area after area."""
    return (STATES_PER_AREA * areas[:, None] + np.arange(STATES_PER_AREA)).ravel()


def _degree_group_xdot(network: Network, k: int, members: np.ndarray, x: ca.SX, u: ca.SX, load: ca.SX) -> ca.SX:
    """``xdot`` of the areas ``members`` (each with ``k`` ties), stacked area after area."""
    graph, g = network.graph, len(members)
    nbr = np.array([[j for j, _ in graph.neighbours(i)] for i in members], dtype=int).reshape(g, k)
    P = np.array([[p for _, p in graph.neighbours(i)] for i in members], dtype=float).reshape(g, k)
    # CasADi reshapes column-major: column c is area members[c]
    X = ca.reshape(x[_state_rows(members).tolist()], STATES_PER_AREA, g)
    theta_nb = ca.reshape(x[(STATES_PER_AREA * nbr + THETA).ravel().tolist()], k, g) if k else ca.SX(0, g)
    params = [ca.DM(np.array([getattr(network.areas[i], name) for i in members], dtype=float)[None, :])
              for name in ("H", "R", "D", "Tt", "Tg")]
    out = area_function(k).map(g)(X, u[members.tolist()].T, load[members.tolist()].T, theta_nb, *params,
                                  ca.DM(P.T) if k else ca.DM(0, g))
    return ca.vec(out)


def network_rhs(network: Network) -> ca.Function:
    """CasADi function ``f(x, u, dP_L)`` of the whole network, built from area models."""
    x, u, load, xdot = _network_xdot(network)
    return ca.Function("network", [x, u, load], [xdot], ["x", "u", "dP_L"], ["xdot"])


def continuous_model(network: Network) -> ContinuousModel:
    """Assemble ``A``, ``B``, ``L`` of a network from CasADi Jacobians of its dynamics.

    One sparse SX Jacobian of the stacked area models; O(M + E) time and memory.

    Parameters
    ----------
    network : Network

    Returns
    -------
    ContinuousModel
    """
    x, u, load, xdot = _network_xdot(network)
    J = ca.evalf(ca.jacobian(xdot, ca.vertcat(x, u, load)))
    rows, cols = J.sparsity().get_triplet()
    jac = sp.csr_matrix((np.array(J.nonzeros(), dtype=float), (rows, cols)), shape=J.shape)
    n, M = network.n_states, network.n_areas
    A, B, L = jac[:, :n], jac[:, n : n + M], jac[:, n + M :]
    return ContinuousModel(network, A.tocsr(), B.tocsr(), L.tocsr(), _partition(network, A, B, L))


def _partition(network: Network, A: sp.csr_matrix, B: sp.csr_matrix, L: sp.csr_matrix) -> PartitionedModel:
    """Per-area blocks of sparse ``A``, ``B``, ``L`` along the network's coupling graph."""
    graph, nx = network.graph, STATES_PER_AREA
    M = graph.n_areas
    diag = np.zeros((M, nx, nx))
    slot = {}
    for i in range(M):
        for j, _ in graph.neighbours(i):
            slot[(i, j)] = len(slot)
    off = np.zeros((len(slot), nx, nx))
    coo = A.tocoo()
    bi, bj = coo.row // nx, coo.col // nx
    on_diag = bi == bj
    diag[bi[on_diag], coo.row[on_diag] % nx, coo.col[on_diag] % nx] = coo.data[on_diag]
    for r, c, v, i, j in zip(coo.row[~on_diag], coo.col[~on_diag], coo.data[~on_diag], bi[~on_diag], bj[~on_diag]):
        off[slot[(int(i), int(j))], r % nx, c % nx] = v
    Bd = _own_column(B, M)
    Ld = _own_column(L, M)
    blocks = tuple(
        AreaBlocks(graph.area_ids[i], diag[i], Bd[i], Ld[i], {j: off[slot[(i, j)]] for j, _ in graph.neighbours(i)})
        for i in range(M))
    return PartitionedModel(blocks, "continuous")


def _own_column(X: sp.csr_matrix, M: int) -> np.ndarray:
    """Area i's rows of its own column of ``X`` (n, M), shape (M, 4, 1)."""
    coo = X.tocoo()
    out = np.zeros((M, STATES_PER_AREA, 1))
    # area i's model reads only u_i and dP_L_i, so every nonzero is in the area's own column
    out[coo.row // STATES_PER_AREA, coo.row % STATES_PER_AREA, 0] = coo.data
    return out
