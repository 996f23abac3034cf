"""Exact zero-order-hold discretizations ``D`` and ``Dss`` (paper section 1).

* ``D``: the whole network, inputs ``u`` and ``dP_L`` held over each sample.
* ``Dss``: area by area; area i is discretized alone with ``u_i``, ``dP_L_i`` and the
  neighbours' states ``x_j`` as held inputs, which gives the ``A_ij`` blocks. It keeps the
  input-decoupled structure of the continuous model; ``D`` does not.

Both use the augmented-matrix exponential ``expm([[A, G], [0, 0]] Ts)`` (scipy):
``casadi.expm`` needs the slicot plugin, which the PyPI wheel lacks.
:func:`discretize_by_integration` computes the same matrices with CasADi's ``cvodes``
integrator, as an independent check.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.linalg
import scipy.sparse as sp
from threadpoolctl import threadpool_limits

from pnsmpc.errors import ModelError
from pnsmpc.model.continuous import ContinuousModel
from pnsmpc.model.partitioned import AreaBlocks, PartitionedModel

__all__ = ["SCHEMES", "DiscreteModel", "discretize", "discretize_by_integration", "dss_partition", "zoh"]

SCHEMES = ("D", "Dss")


class DiscreteModel:
    """``x(k+1) = A x(k) + B u(k) + L dP_L(k)``, sampled every ``Ts`` seconds.

    Parameters
    ----------
    A : ndarray, shape (n, n), optional
    B, L : ndarray, shape (n, m), optional
        Dense matrices; may be omitted when ``partition`` is given (then they are assembled
        from it on first access).
    Ts : float
    scheme : {"D", "Dss"}
    partition : PartitionedModel, optional
        Per-area blocks (``Dss`` only; ``D`` couples every area to every other).

    Attributes
    ----------
    A, B, L : ndarray
        Dense matrices (O(n^2) memory for ``A``: at large M use :attr:`A_sparse`).
    A_sparse, B_sparse, L_sparse : scipy.sparse.csr_matrix
    """

    def __init__(self, A: np.ndarray | None = None, B: np.ndarray | None = None, L: np.ndarray | None = None,
                 Ts: float = 1.0, scheme: str = "D", *, partition: PartitionedModel | None = None) -> None:
        dense = (A, B, L)
        if partition is None and any(X is None for X in dense):
            raise ModelError("DiscreteModel: expected A, B and L, or a partition, found neither complete")
        _check_scheme(scheme)
        self.Ts = Ts
        self.scheme = scheme
        self.partition = partition
        self._dense = None if any(X is None for X in dense) else dense
        self._given_dense = self._dense
        self._sparse_cache = None

    def __repr__(self) -> str:
        return f"DiscreteModel(scheme={self.scheme!r}, Ts={self.Ts}, n_states={self.n_states}, n_areas={self.n_areas})"

    @property
    def n_states(self) -> int:
        return self.partition.n_states if self._dense is None else self._dense[0].shape[0]

    @property
    def n_areas(self) -> int:
        return self.partition.n_areas if self._dense is None else self._dense[1].shape[1]

    def _matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._dense is None:
            self._dense = self.partition.assemble(sparse=False)
        return self._dense

    @property
    def A(self) -> np.ndarray:
        return self._matrices()[0]

    @property
    def B(self) -> np.ndarray:
        return self._matrices()[1]

    @property
    def L(self) -> np.ndarray:
        return self._matrices()[2]

    @property
    def A_sparse(self) -> sp.csr_matrix:
        return self._sparse()[0]

    @property
    def B_sparse(self) -> sp.csr_matrix:
        return self._sparse()[1]

    @property
    def L_sparse(self) -> sp.csr_matrix:
        return self._sparse()[2]

    def _sparse(self) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
        if self._sparse_cache is None:
            if self.partition is not None:
                self._sparse_cache = self.partition.assemble(sparse=True)
            else:
                self._sparse_cache = tuple(sp.csr_matrix(X) for X in self._dense)
        return self._sparse_cache

    def step(self, x: np.ndarray, u: np.ndarray, load: np.ndarray) -> np.ndarray:
        """One sample of the discrete model.

        With the dense matrices the model was built from, or, for a model built from a
        partition, with the sparse ones (no dense n x n matrix is built).
        """
        if self.partition is not None and self._given_dense is None:
            A, B, L = self._sparse()
        else:
            A, B, L = self._matrices()
        return A @ x + B @ u + L @ load


def zoh(A: np.ndarray, G: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order hold of ``x' = A x + G w``: returns ``(expm(A Ts), int_0^Ts expm(A s) ds G)``."""
    n, q = A.shape[0], G.shape[1]
    aug = np.zeros((n + q, n + q))
    aug[:n, :n] = A
    aug[:n, n:] = G
    E = scipy.linalg.expm(aug * Ts)
    return E[:n, :n], E[:n, n:]


def _check_scheme(scheme: str) -> None:
    if scheme not in SCHEMES:
        raise ModelError(f"discretization scheme: expected one of {', '.join(SCHEMES)}, found {scheme!r}")


def discretize(model: ContinuousModel, scheme: str, Ts: float = 1.0) -> DiscreteModel:
    """Exact discretization of a network model.

    Parameters
    ----------
    model : ContinuousModel
    scheme : {"D", "Dss"}
        Whole-system or area-by-area zero-order hold.
    Ts : float
        Sampling time [s].

    Returns
    -------
    DiscreteModel
        For ``"Dss"`` with :attr:`~DiscreteModel.partition` set (dense matrices assembled
        on first access).

    Notes
    -----
    ``"D"`` is the exact zero-order hold of the whole network, dense by nature: one
    ``scipy.linalg.expm`` of the ``(n + 2M) x (n + 2M)`` augmented matrix, O(n^3) time and
    O(n^2) memory (n = 4M states); at M = 1000 the augmented matrix alone is 6000 x 6000
    (288 MB). ``python -m benchmarks.model --D-max M`` measures it. The dense ``A``, ``B``,
    ``L`` are the result.
    ``"Dss"`` costs one small exponential per area over its own states, its two inputs and
    its neighbours' angle columns: O(M + E) time and memory (:func:`dss_partition`); its
    dense matrices are only assembled on access.
    """
    _check_scheme(scheme)
    if scheme == "D":
        m = model.n_areas
        Ad, G = zoh(model.A, np.hstack([model.B, model.L]), Ts)
        return DiscreteModel(Ad, G[:, :m], G[:, m:], Ts, scheme)
    return DiscreteModel(Ts=Ts, scheme=scheme, partition=dss_partition(model.partition, Ts))


def dss_partition(continuous: PartitionedModel, Ts: float) -> PartitionedModel:
    """The ``Dss`` discretization of a partitioned continuous model, area by area.

    Area i is discretized alone, with ``u_i``, ``dP_L_i`` and the nonzero columns of its
    ``A_ij`` (the neighbours' angles) as inputs held over the sample:
    ``zoh(A_ii, [B_i, L_i, A_ij[:, cols]...], Ts)``.

    Parameters
    ----------
    continuous : PartitionedModel
        Of kind ``"continuous"``.
    Ts : float
        Sampling time [s].

    Returns
    -------
    PartitionedModel
        Of kind ``"Dss"``.

    Notes
    -----
    The exponentials run with the BLAS thread pools limited to one thread
    (``threadpoolctl``, restored on return): they are at most a few dozen states each, and
    with OpenBLAS's threads on a loaded 2-core machine the M = 1000 network took 7.3 s
    instead of 0.2 s, with the same values. Other threads of the process calling BLAS at
    that moment are limited too.
    """
    if continuous.kind != "continuous":
        raise ModelError(f"dss_partition: expected a partitioned model of kind 'continuous', found {continuous.kind!r}")
    with threadpool_limits(limits=1, user_api="blas"):
        blocks = [_dss_block(b, Ts) for b in continuous.blocks]
    return PartitionedModel(tuple(blocks), "Dss", Ts)


def _dss_block(b: AreaBlocks, Ts: float) -> AreaBlocks:
    """Area ``b`` discretized alone (see :func:`dss_partition`)."""
    cols = {j: np.flatnonzero(np.any(Aij != 0, axis=0)) for j, Aij in b.A_ij.items()}
    G = np.hstack([b.B_i, b.L_i, *[b.A_ij[j][:, c] for j, c in cols.items()]])
    Aii, Gd = zoh(b.A_ii, G, Ts)
    A_ij, k = {}, 2
    for j, c in cols.items():
        Aij = np.zeros_like(b.A_ij[j])
        Aij[:, c] = Gd[:, k : k + len(c)]
        A_ij[j] = Aij
        k += len(c)
    return AreaBlocks(b.area_id, Aii, Gd[:, 0:1], Gd[:, 1:2], A_ij)


def discretize_by_integration(model: ContinuousModel, scheme: str, Ts: float = 1.0, tol: float = 1e-13) -> DiscreteModel:
    """The same discretization computed with CasADi's ``cvodes`` integrator (a cross-check).

    Each column of ``[A B L]`` is the state after ``Ts`` seconds from a unit initial state
    or a unit held input. For ``Dss`` the coupling of area i to the other states is cut
    during the sample and those states act as held inputs.
    """
    _check_scheme(scheme)
    n, m = model.B.shape
    if scheme == "D":
        blocks = [(np.arange(n), model.A, np.hstack([model.B, model.L]))]
    else:
        blocks = []
        for i in range(model.n_areas):
            rows = np.arange(n)[model.area_slice(i)]
            G = np.zeros((len(rows), 2 * m + n))
            G[:, i] = model.B[rows, i]
            G[:, m + i] = model.L[rows, i]
            coupling = model.A[rows].copy()
            coupling[:, rows] = 0.0
            G[:, 2 * m :] = coupling
            blocks.append((rows, model.A[np.ix_(rows, rows)], G))
    full = np.zeros((n, n + 2 * m))
    for rows, Ablk, G in blocks:
        Ad, Gd = _integrate_columns(Ablk, G, Ts, tol)
        if scheme == "D":
            full[:, :n] = Ad
            full[:, n:] = Gd
        else:
            full[np.ix_(rows, rows)] += Ad
            full[rows, n:] += Gd[:, : 2 * m]
            full[rows, :n] += Gd[:, 2 * m :]
    return DiscreteModel(full[:, :n], full[:, n : n + m], full[:, n + m :], Ts, scheme)


def _integrate_columns(A: np.ndarray, G: np.ndarray, Ts: float, tol: float) -> tuple[np.ndarray, np.ndarray]:
    n, q = A.shape[0], G.shape[1]
    x = ca.SX.sym("x", n)
    w = ca.SX.sym("w", q)
    ode = {"x": x, "p": w, "ode": ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(G), w)}
    F = ca.integrator("F", "cvodes", ode, 0.0, Ts, {"abstol": tol, "reltol": tol})
    X0 = np.hstack([np.eye(n), np.zeros((n, q))])
    W = np.hstack([np.zeros((q, n)), np.eye(q)])
    out = np.array(F.map(n + q)(x0=X0, p=W)["xf"])
    return out[:, :n], out[:, n:]
