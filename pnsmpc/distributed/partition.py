"""Each area's blocks of the ``Dss`` model, as its local controller sees them.

With ``Dss`` (:func:`pnsmpc.model.discretize.discretize`), area i evolves as::

    x_i(k+1) = A_ii x_i(k) + b_i u_i(k) + l_i dP_L_i(k) + sum_{j in N_i} a_ij theta_j(k)

where ``A_ij`` has one nonzero column, the one of theta_j, so ``a_ij`` is that column:
an area depends only on its neighbours' ANGLES. :func:`partition_dss` slices these blocks
from the model's :class:`~pnsmpc.model.partitioned.PartitionedModel` (or, for a model
without one, from the dense matrices) and checks that structure. :func:`decentralized_area_model` is the
area's own model with its tie-line flow held as an input (the decentralized controller).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pnsmpc.errors import ModelError
from pnsmpc.model.continuous import ContinuousModel
from pnsmpc.model.discretize import DiscreteModel, zoh
from pnsmpc.network.layout import STATES_PER_AREA as NX
from pnsmpc.network.network import Network

__all__ = ["AreaBlocks", "partition_dss", "decentralized_area_model"]

THETA = 0




@dataclass(frozen=True)
class AreaBlocks:
    """Area i's blocks of the Dss model.

    Attributes
    ----------
    index : int
    A : ndarray, shape (4, 4)
        ``A_ii``.
    b, l : ndarray, shape (4,)
        Input and load columns.
    neighbours : tuple of int
        Neighbour areas, ascending.
    a : ndarray, shape (4, len(neighbours))
        ``a[:, r]`` is the theta column of ``A_{i, neighbours[r]}``.
    """

    index: int
    A: np.ndarray
    b: np.ndarray
    l: np.ndarray
    neighbours: tuple[int, ...]
    a: np.ndarray


def _rows(i: int) -> slice:
    return slice(NX * i, NX * (i + 1))


def partition_dss(model: DiscreteModel, network: Network) -> list[AreaBlocks]:
    """Slice the per-area blocks of a Dss model (see the module docstring).

    Raises
    ------
    ModelError
        When the model is not Dss, its shapes do not match the network, an off-diagonal
        block has a nonzero entry outside the neighbour's angle column, or a non-neighbour
        block is nonzero.
    """
    M = network.n_areas
    n = NX * M
    if model.scheme != "Dss":
        raise ModelError(f"model.scheme is {model.scheme!r}, expected 'Dss' (with D every area "
                             "is coupled to every other)")
    pm = getattr(model, "partition", None)
    if pm is not None:
        return _from_partitioned(pm, network)
    for name, mat, shape in (("A", model.A, (n, n)), ("B", model.B, (n, M)), ("L", model.L, (n, M))):
        if np.shape(mat) != shape:
            raise ModelError(f"model.{name} has shape {np.shape(mat)} but should be {shape}")
    out = []
    for i in range(M):
        nbrs = tuple(sorted(j for j, _ in network.neighbours(i)))
        for j in range(M):
            if j == i:
                continue
            block = model.A[_rows(i), _rows(j)]
            off = np.delete(block, THETA, axis=1)
            scale = max(1.0, float(np.abs(block).max()))
            if np.abs(off).max() > 1e-12 * scale:
                raise ModelError(f"model.A block ({i}, {j}) depends on states of area {j} other "
                                     f"than its angle (max |entry| {np.abs(off).max():.3g})")
            if j not in nbrs and np.abs(block).max() > 0.0:
                raise ModelError(f"model.A block ({i}, {j}) is nonzero but areas {i} and {j} "
                                     "share no tie-line")
        b = model.B[_rows(i), i].copy()
        if np.abs(np.delete(model.B[_rows(i)], i, axis=1)).max(initial=0.0) > 0.0:
            raise ModelError(f"model.B rows of area {i} depend on other areas' inputs")
        a = np.column_stack([model.A[_rows(i), NX * j + THETA] for j in nbrs]) if nbrs \
            else np.zeros((NX, 0))
        out.append(AreaBlocks(index=i, A=model.A[_rows(i), _rows(i)].copy(), b=b,
                              l=model.L[_rows(i), i].copy(), neighbours=nbrs, a=a))
    return out


def _from_partitioned(pm, network: Network) -> list[AreaBlocks]:
    """The blocks from a :class:`pnsmpc.model.partitioned.PartitionedModel` (O(M + E))."""
    if pm.n_areas != network.n_areas:
        raise ModelError(f"model.partition has {pm.n_areas} areas but the network has {network.n_areas}")
    if not pm.angle_only():
        raise ModelError("model.partition: an A_ij block depends on a neighbour's states other "
                             "than its angle")
    out = []
    for i in range(pm.n_areas):
        coupling = pm.A_ij(i)
        expected = sorted(j for j, _ in network.neighbours(i))
        if sorted(coupling) != expected:
            raise ModelError(f"model.partition: area {i} is coupled to {sorted(coupling)} but its "
                                 f"tie-line neighbours are {expected}")
        nbrs = tuple(expected)
        a = np.column_stack([coupling[j][:, THETA] for j in nbrs]) if nbrs else np.zeros((NX, 0))
        out.append(AreaBlocks(index=i, A=np.array(pm.A_ii(i), dtype=float), b=np.ravel(pm.B_i(i)).astype(float),
                              l=np.ravel(pm.L_i(i)).astype(float), neighbours=nbrs, a=a))
    return out


def decentralized_area_model(cont: ContinuousModel, network: Network, i: int,
                             Ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Area i's own model with its tie-line flow held over each sample.

    In continuous time the neighbours enter area i only through the tie-line flow
    ``f_i = sum_j P_ij (theta_i - theta_j)``; with ``c = sum_j A^c[rows_i, theta_j]`` the
    area's right-hand side is ``(A^c_ii + c e_theta') x_i + b u_i + l dP_L_i - (c / P_i) f_i``
    (``P_i = sum_j P_ij``). Its exact zero-order hold with ``f_i`` held is returned.

    Returns
    -------
    A, b, l, g : ndarrays, shapes (4, 4), (4,), (4,), (4,)
        ``x_i(k+1) = A x_i(k) + b u_i(k) + l dP_L_i(k) + g f_i(k)``.
    """
    rows = _rows(i)
    nbrs = [j for j, _ in network.neighbours(i)]
    P_i = sum(P for _, P in network.neighbours(i))
    c = sum((cont.A[rows, NX * j + THETA] for j in nbrs), np.zeros(NX))
    Ac = cont.A[rows, rows].copy()
    Ac[:, THETA] += c
    g = -c / P_i if P_i > 0 else np.zeros(NX)
    G = np.column_stack((cont.B[rows, i], cont.L[rows, i], g))
    Ad, Gd = zoh(Ac, G, Ts)
    return Ad, Gd[:, 0].copy(), Gd[:, 1].copy(), Gd[:, 2].copy()
