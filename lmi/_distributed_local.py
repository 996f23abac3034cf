"""Local pieces of :mod:`lmi.distributed`: validated subsystem data, area i's LMI (2) as
linear maps, and the compiled cvxpy problems of its consensus and check steps."""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from dataclasses import dataclass, field

import clarabel
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .errors import LmiInfeasibleError, LmiInputError
from .settings import CONSENSUS_CLARABEL as _CLARABEL_CONSENSUS
from .settings import CONSENSUS_DELTA, LOCAL_DELTA, S_FLOOR, SYMMETRY_TOL, TRACE_WEIGHT
from .settings import LOCAL_CLARABEL as _CLARABEL


@dataclass(frozen=True, eq=False)
class Subsystem:
    """Data of one subsystem (area), all of it its own.

    Attributes
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
    Q : ndarray, shape (n, n)
        Symmetric positive semidefinite; Q + K'RK > 0 is required by the certificate.
    R : ndarray, shape (m, m)
        Symmetric positive definite.
    H : ndarray, shape (p, n)
        Coupling output y = H x seen by the neighbours.
    coupling : mapping of label to ndarray, shape (n, p_j)
        ``C_ij`` of each neighbour j (its output y_j enters x_i+ through C_ij).
    state_bound : ndarray, shape (n,)
        |x_k| <= state_bound_k on the terminal set (inf: none).
    input_bound : ndarray, shape (m,)
        |(K x)_k| <= input_bound_k on the terminal set (inf: none); subtract margins first.
    """

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    H: np.ndarray
    coupling: Mapping[Hashable, np.ndarray]
    state_bound: np.ndarray
    input_bound: np.ndarray


# --------------------------------------------------------------------------- validation
def checked_array(label, name: str, value, shape: tuple) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise LmiInputError(f"subsystem {label!r}: {name} must be a real numeric array ({exc})") from exc
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        want = ", ".join("?" if s is None else str(s) for s in shape)
        raise LmiInputError(f"subsystem {label!r}: {name} has shape {arr.shape} but should be ({want})")
    if np.any(np.isnan(arr)) or (name not in ("state_bound", "input_bound") and not np.all(np.isfinite(arr))):
        raise LmiInputError(f"subsystem {label!r}: {name} contains NaN or infinite entries")
    return arr


def check_subsystem(label, sub: Subsystem) -> Subsystem:
    if not isinstance(sub, Subsystem):
        raise LmiInputError(f"subsystem {label!r}: expected an lmi.distributed.Subsystem, found {type(sub).__name__}")
    A = checked_array(label, "A", sub.A, (None, None))
    n = A.shape[0]
    if A.shape != (n, n) or n == 0:
        raise LmiInputError(f"subsystem {label!r}: A has shape {A.shape} but should be square and non-empty")
    B = checked_array(label, "B", sub.B, (n, None))
    m = B.shape[1]
    Q = checked_array(label, "Q", sub.Q, (n, n))
    R = checked_array(label, "R", sub.R, (m, m))
    H = checked_array(label, "H", sub.H, (None, n))
    for name, M, definite in (("Q", Q, False), ("R", R, True)):
        scale = max(1.0, float(np.abs(M).max(initial=0.0)))
        if np.abs(M - M.T).max(initial=0.0) > SYMMETRY_TOL * scale:
            raise LmiInputError(f"subsystem {label!r}: {name} must be symmetric")
        low = float(np.linalg.eigvalsh(0.5 * (M + M.T))[0]) if M.size else 1.0
        if (definite and low <= 1e-12 * scale) or (not definite and low < -1e-10 * scale):
            kind = "definite" if definite else "semidefinite"
            raise LmiInputError(f"subsystem {label!r}: {name} must be positive {kind} (min eigenvalue {low:.3g})")
    xb = checked_array(label, "state_bound", sub.state_bound, (n,))
    ub = checked_array(label, "input_bound", sub.input_bound, (m,))
    for name, b in (("state_bound", xb), ("input_bound", ub)):
        if np.any(b <= 0):
            k = int(np.flatnonzero(b <= 0)[0])
            raise LmiInfeasibleError(f"subsystem {label!r}: {name}[{k}] = {b[k]:.3g}: a terminal set with "
                                     "positive volume needs bounds > 0")
    if not isinstance(sub.coupling, Mapping):
        raise LmiInputError(f"subsystem {label!r}: coupling must be a mapping label -> C_ij")
    return Subsystem(A, B, 0.5 * (Q + Q.T), 0.5 * (R + R.T), H, dict(sub.coupling), xb, ub)


def validated(subsystems: Mapping) -> tuple[dict, dict]:
    """Checked copies of the subsystems and each one's neighbour list (tie order)."""
    if not isinstance(subsystems, Mapping) or not subsystems:
        raise LmiInputError("subsystems must be a non-empty mapping label -> Subsystem")
    subs = {lab: check_subsystem(lab, s) for lab, s in subsystems.items()}
    nbrs = {lab: [] for lab in subs}
    for lab, s in subs.items():
        for j, C in s.coupling.items():
            if j not in subs:
                raise LmiInputError(f"subsystem {lab!r}: coupling names {j!r}, which is not a subsystem")
            if j == lab:
                raise LmiInputError(f"subsystem {lab!r}: coupling to itself (put it in A)")
            checked_array(lab, f"coupling[{j!r}]", C, (s.A.shape[0], subs[j].H.shape[0]))
            nbrs[lab].append(j)
    for lab in subs:
        for j in nbrs[lab]:
            if lab not in nbrs[j]:
                nbrs[j].append(lab)  # j does not feel lab: C_j,lab = 0, but the tie is shared
    return subs, nbrs


def coupling_of(sub: Subsystem, j, p_j: int) -> np.ndarray:
    C = sub.coupling.get(j)
    return np.zeros((sub.A.shape[0], p_j)) if C is None else np.asarray(C, dtype=float)


# --------------------------------------------------------------------------- local pieces
def sym(coeffs: np.ndarray, n: int) -> np.ndarray:
    M = np.zeros((n, n))
    M[np.triu_indices(n)] = coeffs
    return M + np.triu(M, 1).T


def coeffs(M: np.ndarray) -> np.ndarray:
    return M[np.triu_indices(M.shape[0])]


def sym_basis(n: int) -> list[np.ndarray]:
    out = []
    for a, b in zip(*np.triu_indices(n)):
        E = np.zeros((n, n))
        E[a, b] = E[b, a] = 1.0
        out.append(E)
    return out


def view(Z: np.ndarray, key: tuple, i, p_first: int) -> np.ndarray:
    """Z_e of tie ``key`` = (a, b) as seen by end ``i``: +Z for a, -swap(Z) for b."""
    if i == key[0]:
        return Z
    q = Z.shape[0] - p_first
    perm = np.r_[np.arange(p_first, p_first + q), np.arange(p_first)]
    return -Z[np.ix_(perm, perm)]


def unview(W: np.ndarray, key: tuple, i, p_first: int) -> np.ndarray:
    """Inverse of :func:`view` (i's local matrix back to the tie's orientation): for the second
    end the same swap with the other end's output first."""
    return view(W, key, i, W.shape[0] - p_first)


def gain_weights(sub: Subsystem, weight: float) -> np.ndarray:
    """State weight of the local gain design: Q_i itself for ``weight`` 1, else the coupling output kept.

    With Pi the orthogonal projector onto the row space of H_i (the coupling output y_i = H_i x_i
    that the neighbours feel): Pi Q_i Pi + weight (I - Pi) Q_i (I - Pi). ``weight`` < 1 lowers
    the weight of the other states, so the gain regulates what the ties carry more and leans
    less on the tie springs in A_ii (which assume the neighbours' outputs at rest).
    """
    if weight == 1.0:
        return sub.Q
    H = sub.H
    Pi = H.T @ np.linalg.pinv(H @ H.T) @ H
    rest = np.eye(Pi.shape[0]) - Pi
    Qg = Pi @ sub.Q @ Pi + weight * (rest @ sub.Q @ rest)
    return 0.5 * (Qg + Qg.T)


def local_lqr(label, sub: Subsystem, scale: float, weight: float = 1.0, input_weight: float = 1.0) -> np.ndarray:
    """The local LQR gain of (A_i, B_i, Q_g, input_weight R_i) (u = K x), Q_g = :func:`gain_weights`;
    own data only.

    The certificate always uses the true cost Q_i + K_i'R_iK_i; ``weight`` and ``input_weight``
    only shape the gain (``input_weight`` < 1: cheaper inputs, a firmer gain).
    """
    try:
        R = input_weight * sub.R
        P = sla.solve_discrete_are(sub.A, sub.B, gain_weights(sub, weight) / scale, R / scale)
        K = -np.linalg.solve(R / scale + sub.B.T @ P @ sub.B, sub.B.T @ P @ sub.A)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise LmiInfeasibleError(
            f"subsystem {label!r}: no local LQR gain for (A_i, B_i, Q_i, R_i) ({exc}); the decentralized "
            "design needs each subsystem stabilizable by its own input") from exc
    if not np.all(np.isfinite(K)) or np.max(np.abs(np.linalg.eigvals(sub.A + sub.B @ K))) >= 1.0:
        raise LmiInfeasibleError(f"subsystem {label!r}: the local LQR gain does not stabilize A_i + B_i K_i")
    return K


@dataclass
class LocalLmi:
    """Area i's LMI (2) as linear maps: X = Gamma(w) - Fmap s - c0 (vec, column-major)."""

    label: Hashable
    nbrs: list
    keys: list  # tie key of each neighbour
    p_first: list  # output size of the key's first end
    sizes: list  # p_i + p_j of each tie
    n: int
    N: int
    Fmap: np.ndarray
    Gmap: np.ndarray
    c0: np.ndarray
    K: np.ndarray
    sig: tuple
    fixed_S: np.ndarray | None = None  # a kept area: S_i fixed (normalized), only Z moves
    cache: dict = field(default_factory=dict)


def local_lmi(label, subs: dict, nbrs: dict, keys: dict, K: np.ndarray, eps: float, scale: float,
              fixed_S: np.ndarray | None = None, fixed_Z: Mapping | None = None) -> LocalLmi:
    """Area ``label``'s LMI (2); the ties in ``fixed_Z`` (normalized) are folded into its constant."""
    sub = subs[label]
    n, p = sub.A.shape[0], sub.H.shape[0]
    ps = [subs[j].H.shape[0] for j in nbrs[label]]
    N = n + sum(ps)
    F = np.hstack([sub.A + sub.B @ K] + [coupling_of(sub, j, pj) for j, pj in zip(nbrs[label], ps)])
    cols = []
    for Bk in sym_basis(n):
        X = F.T @ Bk @ F
        X[:n, :n] -= (1.0 - eps) * Bk
        cols.append(X.ravel(order="F"))
    c0 = np.zeros((N, N))
    c0[:n, :n] = (sub.Q + K.T @ sub.R @ K) / scale
    fixed_Z = fixed_Z or {}
    gcols, off, nb, ks, pfs, sizes = [], n, [], [], [], []
    for j, pj in zip(nbrs[label], ps):
        E = np.zeros((p + pj, N))
        E[:p, :n] = sub.H
        E[p:, off:off + pj] = np.eye(pj)
        off += pj
        k = keys[frozenset((label, j))]
        pf = subs[k[0]].H.shape[0]
        if k in fixed_Z:  # a constant Gamma term: X = Gamma - F s - c0
            c0 -= E.T @ view(fixed_Z[k], k, label, pf) @ E
            continue
        gcols += [(E.T @ Bk @ E).ravel(order="F") for Bk in sym_basis(p + pj)]
        nb.append(j)
        ks.append(k)
        pfs.append(pf)
        sizes.append(p + pj)
    Gmap = np.column_stack(gcols) if gcols else np.zeros((N * N, 0))
    return LocalLmi(label, nb, ks, pfs, sizes, n, N, np.column_stack(cols), Gmap, c0.ravel(order="F"), K,
                    (n, p, tuple(ps)), fixed_S)


def _svec(n: int) -> sp.csr_matrix:
    """vec (column-major, n*n) -> Clarabel's svec (upper triangle by columns, off-diagonals * sqrt 2)."""
    rows, cols, vals = [], [], []
    k = 0
    for j in range(n):
        for i in range(j + 1):
            if i == j:
                rows.append(k)
                cols.append(j * n + i)
                vals.append(1.0)
            else:  # 0.5 (X_ij + X_ji) * sqrt 2: symmetrizes as it goes
                rows += [k, k]
                cols += [j * n + i, i * n + j]
                vals += [np.sqrt(0.5)] * 2
            k += 1
    return sp.csr_matrix((vals, (rows, cols)), shape=(n * (n + 1) // 2, n * n))


class LocalProblems:
    """Area i's two conic problems, written straight for Clarabel (no modelling layer).

    consensus step: min tr(S_i) + rho/2 |w - v|^2  s.t.  (2) with margin CONSENSUS_DELTA
    check step:     min tr(S_i)  s.t.  (2) with the tie matrices fixed, margin LOCAL_DELTA
    both with S_i >= S_FLOOR I. Variables: the upper-triangle entries s of S_i and w of
    the local tie matrices.
    """

    def __init__(self, rho: float) -> None:
        self.rho = rho
        self._svec: dict = {}
        self.settings = clarabel.DefaultSettings()
        self.settings.verbose = False
        self.loose = clarabel.DefaultSettings()
        self.loose.verbose = False
        for name, value in _CLARABEL.items():
            setattr(self.settings, name, value)
        for name, value in _CLARABEL_CONSENSUS.items():
            setattr(self.loose, name, value)

    def _T(self, n: int) -> sp.csr_matrix:
        if n not in self._svec:
            self._svec[n] = _svec(n)
        return self._svec[n]

    def _matrices(self, loc: LocalLmi) -> dict:
        """The constant data of area i's two problems, built once per area."""
        if loc.cache:
            return loc.cache
        n, N = loc.n, loc.N
        ks, kw = n * (n + 1) // 2, loc.Gmap.shape[1]
        Bs = np.column_stack([Bk.ravel(order="F") for Bk in sym_basis(n)])
        Tn, TN = self._T(n), self._T(N)
        floor = -(Tn @ Bs)
        b_floor = Tn @ (-S_FLOOR * np.eye(n)).ravel(order="F")
        eye = np.eye(N).ravel(order="F")
        A_cons = np.vstack([TN @ np.hstack([loc.Fmap, -loc.Gmap]), np.hstack([floor, np.zeros((floor.shape[0], kw))])])
        delta = CONSENSUS_DELTA if loc.fixed_S is None else LOCAL_DELTA  # a kept S_i has no slack to give
        b_cons = np.concatenate([TN @ (-loc.c0 - delta * eye), b_floor])
        cones = [clarabel.PSDTriangleConeT(N), clarabel.PSDTriangleConeT(n)]
        if loc.fixed_S is not None:
            A_cons = np.vstack([np.hstack([np.eye(ks), np.zeros((ks, kw))]), A_cons])
            b_cons = np.concatenate([coeffs(loc.fixed_S), b_cons])
            cones = [clarabel.ZeroConeT(ks), *cones]
        loc.cache.update(
            A_cons=sp.csc_matrix(A_cons), P_cons=sp.csc_matrix(sp.block_diag([sp.csr_matrix((ks, ks)), self.rho * sp.identity(kw)])),
            b_cons=b_cons, cones_cons=cones,
            A_check=sp.csc_matrix(np.vstack([TN @ loc.Fmap, floor])), P_check=sp.csc_matrix((ks, ks)),
            b_check0=np.concatenate([TN @ (-loc.c0 - LOCAL_DELTA * eye), b_floor]),
            TN=TN, tr=_trace_coeffs(n), ks=ks,
            cones=[clarabel.PSDTriangleConeT(N), clarabel.PSDTriangleConeT(n)])
        return loc.cache

    def _solve(self, P, q, A, b, cones, settings):
        try:
            sol = clarabel.DefaultSolver(P, q, A, b, cones, settings).solve()
        except (ValueError, RuntimeError):
            return None
        if str(sol.status) not in ("Solved", "AlmostSolved") or not np.all(np.isfinite(sol.x)):
            return None
        return np.asarray(sol.x)

    def consensus_step(self, loc: LocalLmi, v: np.ndarray):
        """(s, w) of the consensus step, or None if Clarabel gave no finite answer."""
        c = self._matrices(loc)
        q = np.concatenate([TRACE_WEIGHT * c["tr"], -self.rho * v])
        x = self._solve(c["P_cons"], q, c["A_cons"], c["b_cons"], c["cones_cons"], self.loose)
        return None if x is None else (x[:c["ks"]], x[c["ks"]:])

    def check_step(self, loc: LocalLmi, gam: np.ndarray):
        """s of the check step (tie matrices fixed: gam = Gamma_i as a vec), or None."""
        c = self._matrices(loc)
        b = c["b_check0"].copy()
        b[:c["TN"].shape[0]] += c["TN"] @ gam
        return self._solve(c["P_check"], c["tr"], c["A_check"], b, c["cones"], self.settings)


def _trace_coeffs(n: int) -> np.ndarray:
    return np.array([1.0 if a == b else 0.0 for a, b in zip(*np.triu_indices(n))])


def gamma_vector(loc: LocalLmi, W: list[np.ndarray]) -> np.ndarray:
    w = np.concatenate([coeffs(Wr) for Wr in W]) if W else np.zeros(0)
    return loc.Gmap @ w


def local_matrix(loc: LocalLmi, s: np.ndarray, W: list[np.ndarray]) -> np.ndarray:
    X = (gamma_vector(loc, W) - loc.Fmap @ s - loc.c0).reshape((loc.N, loc.N), order="F")
    return 0.5 * (X + X.T)


def local_min_eig(loc: LocalLmi, S_norm: np.ndarray, W: list[np.ndarray]) -> float:
    """min eig of (2) minus nothing: > 0 is the local certificate (dense eigenvalues)."""
    X = local_matrix(loc, coeffs(S_norm), W)
    return min(float(np.linalg.eigvalsh(X)[0]), float(np.linalg.eigvalsh(S_norm)[0]))


def area_level(sub: Subsystem, S: np.ndarray, K: np.ndarray) -> float:
    """Largest c with {x' S x <= c} inside |x_k| <= state_bound_k and |(Kx)_k| <= input_bound_k."""
    E = np.linalg.inv(S)
    ratios = [np.diag(E)[np.isfinite(sub.state_bound)] / sub.state_bound[np.isfinite(sub.state_bound)] ** 2,
              np.diag(K @ E @ K.T)[np.isfinite(sub.input_bound)] / sub.input_bound[np.isfinite(sub.input_bound)] ** 2]
    worst = max(float(np.max(r, initial=0.0)) for r in ratios)
    return 1.0 / worst if worst > 0 else float("inf")


def tie_keys(labels: tuple, nbrs: dict, old=None) -> dict:
    """Orientation (a, b) of every tie: the previous design's if it had the tie, else state order."""
    pos = {lab: k for k, lab in enumerate(labels)}
    keys = {}
    for a in labels:
        for b in nbrs[a]:
            e = frozenset((a, b))
            if e in keys:
                continue
            if old is not None and (b, a) in old.Z:
                keys[e] = (b, a)
            else:
                keys[e] = (a, b) if pos[a] < pos[b] else (b, a)
    return keys
