"""The MPC problem P^N of the HYCON2 power-network benchmark, and of any linear system.

Riverso & Ferrari-Trecate (2012), section 2.  For the current state ``x0`` and the
current load ``l`` (held constant over the horizon) the controller solves::

    min  sum_{k=0}^{N-1} (x(k)-xO)'Q(x(k)-xO) + (u(k)-uO)'R(u(k)-uO) + (x(N)-xO)'S(x(N)-xO)
    s.t. x(0) = x0,  x(k+1) = A x(k) + B u(k) + L l + W w(k),
         x_lower + tx(k) <= x(k) <= x_upper - tx(k)    k = 1..N-1  (x(0) is data, not constrained)
         u_lower + tu(k) <= u(k) <= u_upper - tu(k)    k = 0..N-1
         terminal "zero":      x(N) = xO             (and S = 0)
         terminal "ellipsoid": (x(N)-xO)'S(x(N)-xO) <= level
         terminal "polytope":  Hf (x(N)-xO) <= hf
    with xO = Ex @ l and uO = Eu @ l.

Only ``u(0)`` is applied.  The problem is generic: any ``n``, ``m``, ``p``.  The
tightenings ``tx(k)``, ``tu(k)`` (default zero) are the constraint tightening of a tube MPC.

Exogenous input
---------------
``W`` (n x q, default none: q = 0) brings in a horizon-varying exogenous input
``w(0), ..., w(N-1)`` that the controller receives at each step together with x0 and l:
a local controller's neighbours' predicted angles or its held tie-line flow. The
parametric QP is then in ``theta = (x0, l, w(0), ..., w(N-1))`` (n + p + N q). The
equilibrium (xO, uO) stays Ex l, Eu l: w is a deviation the controller reacts to. A
trailing part of the trajectory may instead be decided by the QP (a consensus scheme's
copies of its neighbours' trajectories): :func:`pnsmpc.mpc.condensed.build_condensed`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from pnsmpc.errors import ModelError
from pnsmpc.network.layout import PM, PV, STATES_PER_AREA, THETA
from pnsmpc.settings import CONDENSED_MAX_STATES, PD_TOL, PSD_TOL, SYMMETRY_ATOL, SYMMETRY_RTOL

__all__ = ["MpcProblem", "mpc_problem", "TERMINALS", "as_csr", "dense"]

TERMINALS = ("zero", "ellipsoid", "polytope")
_CHECK_ROWS = 512  # rows per block of the symmetry check of a dense matrix


def as_csr(value) -> sp.csr_matrix:
    """``value`` (dense or sparse) as a canonical CSR matrix: sorted indices, no duplicates, no stored zeros."""
    out = sp.csr_matrix(value, dtype=float, copy=True)
    out.sum_duplicates()
    out.eliminate_zeros()
    out.sort_indices()
    return out


def dense(value) -> np.ndarray:
    """A problem matrix (dense or sparse) as a dense array."""
    return value.toarray() if sp.issparse(value) else np.asarray(value)


def _matrix(name: str, value, shape: tuple[int, int]):
    """``value`` checked: a dense array stays a (copied) ndarray, a sparse one a canonical CSR matrix."""
    arr = as_csr(value) if sp.issparse(value) else np.array(value, dtype=float)
    if arr.ndim != 2 or arr.shape != shape:
        raise ModelError(f"{name} has shape {arr.shape} but should be {shape}")
    if not np.all(np.isfinite(arr.data if sp.issparse(arr) else arr)):
        raise ModelError(f"{name} contains non-finite entries")
    return arr


def _vector(name: str, value, size: int) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    if arr.shape != (size,):
        raise ModelError(f"{name} has shape {arr.shape} but should be ({size},)")
    if np.any(np.isnan(arr)):
        raise ModelError(f"{name} contains NaN")
    return arr


def _abs_max(mat) -> float:
    return float(abs(mat).max()) if sp.issparse(mat) else float(np.abs(mat).max())


def _is_symmetric(mat, scale: float) -> bool:
    """``mat`` equals its transpose to SYMMETRY_RTOL/ATOL (a dense one by row blocks: no n x n temporary)."""
    atol = SYMMETRY_ATOL * scale
    if sp.issparse(mat):  # against the largest entry (the dense check is entrywise)
        return _abs_max(mat - mat.T) <= atol + SYMMETRY_RTOL * scale
    for lo in range(0, mat.shape[0], _CHECK_ROWS):
        rows = mat[lo:lo + _CHECK_ROWS]
        if not np.allclose(rows, mat[:, lo:lo + _CHECK_ROWS].T, rtol=SYMMETRY_RTOL, atol=atol):
            return False
    return True


def _min_eigenvalue(mat) -> float:
    """Least eigenvalue of a symmetric matrix; a diagonal one needs no eigendecomposition."""
    diag = mat.diagonal()
    nnz = mat.count_nonzero() if sp.issparse(mat) else np.count_nonzero(mat)
    if nnz == np.count_nonzero(diag):  # diagonal: its entries are the eigenvalues
        return float(diag.min())
    dense = mat.toarray() if sp.issparse(mat) else mat
    return float(np.linalg.eigvalsh(0.5 * (dense + dense.T)).min())


def _check_psd(name: str, mat, strict: bool) -> None:
    """Symmetry and (semi)definiteness of a dense or sparse matrix."""
    scale = max(1.0, _abs_max(mat)) if mat.shape[0] else 1.0
    if not _is_symmetric(mat, scale):
        raise ModelError(f"{name} should be symmetric")
    if not mat.shape[0]:
        return
    eig_min = _min_eigenvalue(mat)
    if strict and eig_min <= PD_TOL * scale:
        raise ModelError(f"{name} should be positive definite (min eigenvalue {eig_min:.3g})")
    if not strict and eig_min < -PSD_TOL * scale:
        raise ModelError(f"{name} should be positive semidefinite (min eigenvalue {eig_min:.3g})")


def _symmetrized(mat):
    """``(mat + mat')/2`` (a sparse matrix stays canonical CSR)."""
    return as_csr(0.5 * (mat + mat.T)) if sp.issparse(mat) else 0.5 * (mat + mat.T)


def _dims(A, B, L):
    if not sp.issparse(A):
        A = np.array(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise ModelError(f"A has shape {A.shape} but should be square (n, n) with n >= 1")
    n = A.shape[0]
    B = np.array(B, dtype=float)
    if B.ndim != 2 or B.shape[0] != n or B.shape[1] == 0:
        raise ModelError(f"B has shape {B.shape} but should be ({n}, m) with m >= 1")
    Lm = np.array(L, dtype=float)
    if Lm.ndim != 2 or Lm.shape[0] != n or Lm.shape[1] == 0:
        raise ModelError(f"L has shape {Lm.shape} but should be ({n}, p) with p >= 1")
    return _matrix("A", A, (n, n)), _matrix("B", B, B.shape), _matrix("L", Lm, Lm.shape)


@dataclass
class MpcProblem:
    """Data of P^N; validated and symmetrized in ``__post_init__``.

    Attributes
    ----------
    A : ndarray or scipy.sparse matrix, shape (n, n)
    B, L : ndarray, shapes (n, m), (n, p)
        Prediction model x(k+1) = A x(k) + B u(k) + L l + W w(k).
    Q, R : ndarray or scipy.sparse matrix, shapes (n, n), (m, m)
        Stage weights (Q positive semidefinite, R positive definite).

    ``A``, ``Q``, ``R`` and ``S`` keep their form: a dense array stays a dense array, a sparse
    matrix becomes a canonical CSR matrix (:func:`as_csr`).
    N : int
        Horizon.
    x_lower, x_upper, u_lower, u_upper : ndarray, shapes (n,), (m,)
        Bounds (infinite entries are no bound); state bounds hold at k = 1..N-1.
    Ex, Eu : ndarray, shapes (n, p), (m, p)
        Equilibrium maps xO = Ex l, uO = Eu l.
    terminal : {"zero", "ellipsoid", "polytope"}
    S : ndarray or scipy.sparse matrix, shape (n, n), optional
        Terminal weight (and ellipsoid shape); for "zero" an empty sparse matrix when omitted.
    level : float
        Terminal ellipsoid level.
    W : ndarray, shape (n, q), optional
        Exogenous-input matrix; None (the default) means q = 0.
    x_tightening : ndarray, shape (N-1, n), optional
        ``tx(k)`` of the state bounds at k = 1..N-1 (row k-1), >= 0; None: zero.
    u_tightening : ndarray, shape (N, m), optional
        ``tu(k)`` of the input bounds at k = 0..N-1, >= 0; None: zero.
    Hf : ndarray, shape (r, n), optional
        Rows of the terminal polytope (terminal "polytope" only).
    hf : ndarray, shape (r,), optional
        Its right-hand sides.
    """

    A: np.ndarray
    B: np.ndarray
    L: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    N: int
    x_lower: np.ndarray
    x_upper: np.ndarray
    u_lower: np.ndarray
    u_upper: np.ndarray
    Ex: np.ndarray
    Eu: np.ndarray
    terminal: str = "zero"
    S: np.ndarray | None = None
    level: float = 1.0
    W: np.ndarray | None = None
    x_tightening: np.ndarray | None = None
    u_tightening: np.ndarray | None = None
    Hf: np.ndarray | None = None
    hf: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.A, self.B, self.L = _dims(self.A, self.B, self.L)
        n, m, p = self.n, self.m, self.p
        self.Q = _matrix("Q", self.Q, (n, n))
        self.R = _matrix("R", self.R, (m, m))
        _check_psd("Q", self.Q, strict=False)
        _check_psd("R", self.R, strict=True)
        self.Q = _symmetrized(self.Q)
        self.R = _symmetrized(self.R)
        if isinstance(self.N, bool) or int(self.N) != self.N or int(self.N) < 1:
            raise ModelError(f"N is {self.N!r} but should be an integer >= 1")
        self.N = int(self.N)
        self._check_bounds(n, m)
        self._check_tightening()
        self.Ex = _matrix("Ex", self.Ex, (n, p))
        self.Eu = _matrix("Eu", self.Eu, (m, p))
        self._check_terminal(n)
        W = np.zeros((n, 0)) if self.W is None else np.array(self.W, dtype=float)
        if W.ndim != 2 or W.shape[0] != n:
            raise ModelError(f"W has shape {W.shape} but should be ({n}, q)")
        self.W = _matrix("W", W, W.shape)

    def _check_bounds(self, n: int, m: int) -> None:
        self.x_lower = _vector("x_lower", self.x_lower, n)
        self.x_upper = _vector("x_upper", self.x_upper, n)
        self.u_lower = _vector("u_lower", self.u_lower, m)
        self.u_upper = _vector("u_upper", self.u_upper, m)
        if np.any(self.x_lower > self.x_upper):
            raise ModelError("x_lower should be <= x_upper elementwise")
        if np.any(self.u_lower > self.u_upper):
            raise ModelError("u_lower should be <= u_upper elementwise")

    def _check_tightening(self) -> None:
        for name, lower, upper, steps in (("x_tightening", self.x_lower, self.x_upper, self.N - 1),
                                          ("u_tightening", self.u_lower, self.u_upper, self.N)):
            value = getattr(self, name)
            if value is None:
                continue
            t = _matrix(name, value, (steps, lower.size))
            if np.any(t < 0.0):
                raise ModelError(f"{name} should be >= 0 (found {t.min():.3g})")
            with np.errstate(invalid="ignore"):  # inf - t stays inf
                empty = np.flatnonzero((lower + t > upper - t).any(axis=1))
            if empty.size:
                raise ModelError(f"{name}[{empty[0]}] leaves no room between the bounds")
            setattr(self, name, t)

    def _check_terminal(self, n: int) -> None:
        if self.terminal not in TERMINALS:
            raise ModelError(f"terminal is {self.terminal!r} but should be one of {TERMINALS}")
        if self.S is None:
            if self.terminal == "ellipsoid":
                raise ModelError("terminal 'ellipsoid' needs S")
            self.S = sp.csr_matrix((n, n))
        self.S = _matrix("S", self.S, (n, n))
        _check_psd("S", self.S, strict=self.terminal == "ellipsoid")
        self.S = _symmetrized(self.S)
        if self.terminal == "zero" and (self.S.nnz if sp.issparse(self.S) else np.count_nonzero(self.S)):
            raise ModelError("terminal 'zero' needs S = 0 (x(N) = xO makes S irrelevant)")
        self.level = float(self.level)
        if not np.isfinite(self.level) or self.level <= 0.0:
            raise ModelError(f"level is {self.level!r} but should be finite and > 0")
        if self.terminal == "polytope":
            self._check_polytope(n)
        elif self.Hf is not None or self.hf is not None:
            raise ModelError(f"Hf and hf belong to terminal 'polytope', not {self.terminal!r}")

    def _check_polytope(self, n: int) -> None:
        if self.Hf is None or self.hf is None:
            raise ModelError("terminal 'polytope' needs Hf and hf")
        Hf = np.array(self.Hf, dtype=float)
        if Hf.ndim != 2 or Hf.shape[1] != n:
            raise ModelError(f"Hf has shape {Hf.shape} but should be (r, {n})")
        self.Hf = _matrix("Hf", Hf, Hf.shape)
        hf = np.array(self.hf, dtype=float)
        if hf.shape != (Hf.shape[0],):
            raise ModelError(f"hf has shape {hf.shape} but should be ({Hf.shape[0]},)")
        if not np.all(np.isfinite(hf)):
            raise ModelError("hf contains non-finite entries")
        self.hf = hf

    @property
    def n(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    @property
    def m(self) -> int:
        """Number of inputs."""
        return self.B.shape[1]

    @property
    def p(self) -> int:
        """Number of loads."""
        return self.L.shape[1]

    @property
    def q(self) -> int:
        """Number of exogenous inputs per step (0 without ``W``)."""
        return self.W.shape[1]

    @property
    def n_theta(self) -> int:
        """Size of the QP parameter theta = (x0, load, w(0..N-1))."""
        return self.n + self.p + self.N * self.q

    def theta(self, x, load, w=None) -> np.ndarray:
        """theta = (x0, load, w(0), ..., w(N-1)) of a controller step, checked.

        Parameters
        ----------
        x : array_like, shape (n,)
        load : array_like, shape (p,)
        w : array_like, shape (N, q), optional
            The exogenous trajectory; required when q > 0, must be omitted (or empty) when q = 0.

        Raises
        ------
        ModelError
            On a wrong shape or a non-finite entry (before any work).
        """
        n, p, N, q = self.n, self.p, self.N, self.q
        if np.shape(x) != (n,):
            raise ModelError(f"x has shape {np.shape(x)} but should be ({n},)")
        if np.shape(load) != (p,):
            raise ModelError(f"load has shape {np.shape(load)} but should be ({p},)")
        if w is None and q:
            raise ModelError(f"w is missing but should have shape ({N}, {q})")
        if w is not None and np.shape(w) != (N, q) and not (q == 0 and np.size(w) == 0):
            raise ModelError(f"w has shape {np.shape(w)} but should be ({N}, {q})")
        theta = np.empty(n + p + N * q)
        theta[:n] = x
        theta[n:n + p] = load
        if q:
            theta[n + p:] = np.ravel(w)
        if not math.isfinite(theta.sum()):
            raise ModelError("x, load and w should be finite")
        return theta

    def predict(self, x0: np.ndarray, load: np.ndarray, u_plan: np.ndarray,
                w: np.ndarray | None = None) -> np.ndarray:
        """Predicted states x(0..N) under ``u_plan`` (shape (N, m)), shape (N+1, n)."""
        xs = np.empty((self.N + 1, self.n))
        xs[0] = x0
        drift = self.L @ load
        for k in range(self.N):
            xs[k + 1] = self.A @ xs[k] + self.B @ u_plan[k] + drift
            if self.q:
                xs[k + 1] += self.W @ w[k]
        return xs

    def clipped_equilibrium_input(self, load) -> np.ndarray:
        """uO = Eu @ load clipped to the input bounds: the last-resort input of every controller."""
        return np.clip(self.Eu @ np.asarray(load, dtype=float), self.u_lower, self.u_upper)

    @classmethod
    def for_power_network(cls, A, B, L, *, theta_max, u_max, N: int = 15,
                          q_diag=(500.0, 0.01, 0.01, 10.0), r: float = 10.0,
                          terminal: str = "zero", S=None, level: float = 1.0,
                          W=None) -> MpcProblem:
        """Power-network problem for M = B.shape[1] areas with states (dtheta, domega, dPm, dPv).

        ``terminal`` accepts "zero", "ellipsoid", and the benchmark's names "full"/"diag"
        (both mean "ellipsoid": the difference is only in how S was designed). ``W`` is an
        optional exogenous-input matrix (see the module docstring). With a sparse ``A`` the
        weight Q is a sparse diagonal, else a dense one.
        """
        B = np.asarray(B, dtype=float)
        M = B.shape[1] if B.ndim == 2 else 0
        n = STATES_PER_AREA * M
        if B.ndim != 2 or B.shape[0] != n or M == 0:
            raise ModelError(f"B has shape {B.shape} but should be ({STATES_PER_AREA}*M, M) with M >= 1")
        q_diag = np.asarray(q_diag, dtype=float)
        if q_diag.shape != (STATES_PER_AREA,):
            raise ModelError(f"q_diag has shape {q_diag.shape} but should be ({STATES_PER_AREA},)")
        theta_max = _vector("theta_max", theta_max, M)
        u_max = _vector("u_max", u_max, M)
        if np.any(theta_max <= 0) or np.any(u_max <= 0):
            raise ModelError("theta_max and u_max should be > 0")
        q_all = np.tile(q_diag, M)
        Q = sp.diags(q_all, format="csr") if sp.issparse(A) else np.diag(q_all)
        Ex = np.zeros((n, M))
        for i in range(M):
            Ex[STATES_PER_AREA * i + PM, i] = 1.0
            Ex[STATES_PER_AREA * i + PV, i] = 1.0
        x_upper = np.full(n, np.inf)
        x_upper[THETA::STATES_PER_AREA] = theta_max
        if terminal in ("full", "diag"):
            terminal = "ellipsoid"
        return cls(A=A, B=B, L=L, Q=Q, R=float(r) * np.eye(M), N=N,
                   x_lower=-x_upper, x_upper=x_upper, u_lower=-u_max, u_upper=u_max,
                   Ex=Ex, Eu=np.eye(M), terminal=terminal, S=S, level=level, W=W)


def mpc_problem(network, model, S: np.ndarray | None = None, level: float = 1.0) -> MpcProblem:
    """The centralized problem P^N of ``network``: its [mpc] N, Q, R, theta_max and u_max.

    Parameters
    ----------
    network : pnsmpc.network.network.Network
    model : pnsmpc.model.discretize.DiscreteModel
        The prediction model.
    S : ndarray, optional
        Terminal weight (e.g. ``terminal_design(...).S``); None: zero terminal constraint.
    level : float
        Terminal set level, ``{(x-x^O)'S(x-x^O) <= level}`` (``terminal_design(...).level``).

    Returns
    -------
    MpcProblem
        With the model's sparse A (and a sparse Q) when the model is stored by areas and has
        more than :data:`pnsmpc.settings.CONDENSED_MAX_STATES` states (the sizes where the
        sparse formulation is the default): no dense n x n matrix is built; the dense
        matrices otherwise.
    """
    settings = network.mpc
    if model.partition is not None and model.n_states > CONDENSED_MAX_STATES:
        A, B, L = model.A_sparse, model.B_sparse.toarray(), model.L_sparse.toarray()
    else:
        A, B, L = model.A, model.B, model.L
    return MpcProblem.for_power_network(
        A, B, L, theta_max=network.theta_max, u_max=network.u_max, N=settings.N,
        q_diag=settings.Q, r=settings.R, terminal="zero" if S is None else "ellipsoid", S=S, level=level)
