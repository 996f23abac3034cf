"""A convex QP whose data are affine in a parameter theta (not MPC-specific).

::

    min_z  1/2 z'H z + (F theta + f)'z
    s.t.   lbz <= z <= ubz                                   (simple bounds, constant)
           lba + Ath theta <= A z <= uba + Ath theta         (general rows)
           Aeq z = beq + Eeq theta                           (equalities)

Infinite entries of lbz, ubz, lba, uba are absent sides. H is symmetric positive
semidefinite (positive definite makes the optimum unique). Multipliers follow CasADi's
``conic`` convention: ``lam_x`` (bounds) and ``lam_a`` (general rows, then equalities)
are positive on an active upper side, negative on an active lower side, and the
stationarity condition reads ``H z + F theta + f + lam_x + [A; Aeq]' lam_a = 0``.

:attr:`ParametricQp.rows` is the same feasible set as one-sided rows
``Ain z <= b0 + bth theta`` (per bound: upper then lower side; then per general row:
upper then lower; finite sides only), the form of the active-set laws.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg as sla

from pnsmpc.errors import ModelError
from pnsmpc.settings import ROWS_DENSE_BYTES

__all__ = ["OneSidedRows", "ParametricQp"]




def _array(name: str, value, shape: tuple[int, ...], *, finite: bool = True) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ModelError(f"{name} has shape {arr.shape} but should be {shape}")
    bad = ~np.isfinite(arr) if finite else np.isnan(arr)
    if np.any(bad):
        raise ModelError(f"{name} contains {'non-finite entries' if finite else 'NaN'}")
    return arr


class OneSidedRows:
    """The inequalities of a :class:`ParametricQp` as rows ``Ain z <= b0 + bth theta``.

    A bound row is ``sign * e_j`` (zero in ``bth``), a general row is ``sign * A[i]``
    (``sign * Ath[i]`` in ``bth``), with ``A`` and ``Ath`` those of the QP. When the dense
    ``Ain`` and ``bth`` take at most ``dense_bytes`` (default
    :data:`pnsmpc.settings.ROWS_DENSE_BYTES`) they are formed once and used; above, the rows
    stay an index map into ``A`` / ``Ath`` (no copies; :meth:`take`, :meth:`product`,
    :meth:`slack`, :meth:`slack_map` work on the map, and :attr:`Ain` / :attr:`bth` are
    formed only if accessed). Both give the same values.

    Attributes
    ----------
    b0 : ndarray, shape (r,)
    n_bound : int
        The first ``n_bound`` rows are the simple bounds.
    source : ndarray of int, shape (r,)
        Index of the row's constraint in (bounds, general rows): j < nz is bound j,
        nz + i is general row i.
    sign : ndarray, shape (r,)
        +1 for an upper side, -1 for a lower side.
    dense : bool
        Whether the dense matrices are used.
    """

    def __init__(self, A: np.ndarray, Ath: np.ndarray, b0: np.ndarray, n_bound: int, source: np.ndarray,
                 sign: np.ndarray, dense_bytes: int = ROWS_DENSE_BYTES) -> None:
        self._A, self._Ath = A, Ath
        self.nz, self.nth = A.shape[1], Ath.shape[1]
        self.b0, self.n_bound, self.source, self.sign = b0, int(n_bound), source, sign
        self.dense = 8 * b0.shape[0] * (self.nz + self.nth) <= dense_bytes

    @property
    def count(self) -> int:
        """Number of one-sided rows r."""
        return self.b0.shape[0]

    def take(self, idx) -> tuple[np.ndarray, np.ndarray]:
        """Dense ``(Ain[idx], bth[idx])``, the values of the rows' one-sided form."""
        rows = np.asarray(idx, dtype=np.intp).reshape(-1)
        if self.dense:
            return self.Ain[rows], self.bth[rows]
        return self._from_map(rows)

    def _from_map(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        src, sgn, nz = self.source[rows], self.sign[rows], self.nz
        Ain = np.zeros((rows.size, nz))
        bth = np.zeros((rows.size, self.nth))
        bound = src < nz
        kb = np.flatnonzero(bound)
        if kb.size:
            Ain[kb[sgn[kb] < 0]] = -0.0  # as sign * e_j: a lower side has -0.0 off its entry
            Ain[kb, src[kb]] = sgn[kb]
        if kb.size < rows.size:
            kg = np.flatnonzero(~bound)
            gi, s = src[kg] - nz, sgn[kg, None]
            Ain[kg] = s * self._A[gi]
            bth[kg] = s * self._Ath[gi]
        return Ain, bth

    def product(self, z: np.ndarray, idx=None) -> np.ndarray:
        """``Ain[idx] @ z`` (all rows when idx is None); z of shape (nz,) or (nz, k).

        As an index map, all rows: the bound rows by indexing and the general ones from one
        product ``A @ z``; a subset: by its dense rows (:meth:`take`).
        """
        if idx is not None:
            return self.take(idx)[0] @ z
        if self.dense:
            return self.Ain @ z
        nb = self.n_bound
        out = np.empty((self.count,) + z.shape[1:])
        out[:nb] = _signed(self.sign[:nb], z[self.source[:nb]])
        out[nb:] = _signed(self.sign[nb:], (self._A @ z)[self.source[nb:] - self.nz])
        return out

    def shift(self, theta: np.ndarray, idx=None) -> np.ndarray:
        """``bth[idx] @ theta`` (all rows when idx is None); theta of shape (nth,) or (nth, k)."""
        if idx is not None:
            return self.take(idx)[1] @ theta
        if self.dense:
            return self.bth @ theta
        nb = self.n_bound
        out = np.zeros((self.count,) + theta.shape[1:])
        out[nb:] = _signed(self.sign[nb:], (self._Ath @ theta)[self.source[nb:] - self.nz])
        return out

    def slack(self, z: np.ndarray, theta: np.ndarray, idx=None) -> np.ndarray:
        """``b0[idx] + bth[idx] @ theta - Ain[idx] @ z`` (all rows when idx is None)."""
        if idx is None:
            return self.b0 + self.shift(theta) - self.product(z)
        rows = np.asarray(idx, dtype=np.intp).reshape(-1)
        Ain, bth = self.take(rows)
        return self.b0[rows] + bth @ theta - Ain @ z

    def slack_map(self, Mz: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The slacks of all rows as an affine map of theta1 = (theta, 1) when z = Mz theta1:
        ``[bth, b0] - Ain @ Mz``, shape (r, nth + 1) (written into ``out`` when given)."""
        nb, nz = self.n_bound, self.nz
        out = np.empty((self.count, self.nth + 1)) if out is None else out
        out[:, -1] = self.b0
        if self.dense:
            out[:, :-1] = self.bth
        else:
            out[:nb, :-1] = 0.0
            out[nb:, :-1] = self.sign[nb:, None] * self._Ath[self.source[nb:] - nz]
        out[:nb] -= self.sign[:nb, None] * Mz[self.source[:nb]]
        if self.dense:
            out[nb:] -= self.Ain[nb:] @ Mz
        else:
            out[nb:] -= self.sign[nb:, None] * (self._A @ Mz)[self.source[nb:] - nz]
        return out

    @cached_property
    def Ain(self) -> np.ndarray:
        """Dense ``Ain``, shape (r, nz) (formed on first access)."""
        return self._from_map(np.arange(self.count))[0]

    @cached_property
    def bth(self) -> np.ndarray:
        """Dense ``bth``, shape (r, nth) (formed on first access)."""
        return self._from_map(np.arange(self.count))[1]


def _signed(sign: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``sign * values`` row-wise (sign of shape (k,), values (k,) or (k, c))."""
    return sign * values if values.ndim == 1 else sign[:, None] * values


@dataclass
class ParametricQp:
    """Data of a parametric QP (see the module docstring); validated in ``__post_init__``.

    Parameters
    ----------
    H : ndarray, shape (nz, nz)
    F : ndarray, shape (nz, nth)
    f : ndarray, shape (nz,), optional (default 0)
    lbz, ubz : ndarray, shape (nz,), optional (default unbounded)
    A : ndarray, shape (ng, nz), optional (default no rows)
    lba, uba : ndarray, shape (ng,)
    Ath : ndarray, shape (ng, nth), optional (default 0)
    Aeq : ndarray, shape (ne, nz), optional (default no equalities)
    beq : ndarray, shape (ne,), optional (default 0)
    Eeq : ndarray, shape (ne, nth), optional (default 0)
    """

    H: np.ndarray
    F: np.ndarray
    f: np.ndarray | None = None
    lbz: np.ndarray | None = None
    ubz: np.ndarray | None = None
    A: np.ndarray | None = None
    lba: np.ndarray | None = None
    uba: np.ndarray | None = None
    Ath: np.ndarray | None = None
    Aeq: np.ndarray | None = None
    beq: np.ndarray | None = None
    Eeq: np.ndarray | None = None

    def __post_init__(self) -> None:
        H = np.asarray(self.H, dtype=float)
        if H.ndim != 2 or H.shape[0] != H.shape[1]:
            raise ModelError(f"H has shape {H.shape} but should be square (nz, nz)")
        nz = H.shape[0]
        F = np.asarray(self.F, dtype=float)
        if F.ndim != 2 or F.shape[0] != nz:
            raise ModelError(f"F has shape {F.shape} but should be ({nz}, nth)")
        nth = F.shape[1]
        self.H, self.F = _array("H", H, (nz, nz)), _array("F", F, (nz, nth))
        self.f = np.zeros(nz) if self.f is None else _array("f", self.f, (nz,))
        self.lbz = np.full(nz, -np.inf) if self.lbz is None else _array("lbz", self.lbz, (nz,), finite=False)
        self.ubz = np.full(nz, np.inf) if self.ubz is None else _array("ubz", self.ubz, (nz,), finite=False)
        A = np.zeros((0, nz)) if self.A is None else np.asarray(self.A, dtype=float)
        if A.ndim != 2 or A.shape[1] != nz:
            raise ModelError(f"A has shape {A.shape} but should be (ng, {nz})")
        ng = A.shape[0]
        self.A = _array("A", A, (ng, nz))
        self.lba = np.full(ng, -np.inf) if self.lba is None else _array("lba", self.lba, (ng,), finite=False)
        self.uba = np.full(ng, np.inf) if self.uba is None else _array("uba", self.uba, (ng,), finite=False)
        self.Ath = np.zeros((ng, nth)) if self.Ath is None else _array("Ath", self.Ath, (ng, nth))
        Aeq = np.zeros((0, nz)) if self.Aeq is None else np.asarray(self.Aeq, dtype=float)
        if Aeq.ndim != 2 or Aeq.shape[1] != nz:
            raise ModelError(f"Aeq has shape {Aeq.shape} but should be (ne, {nz})")
        ne = Aeq.shape[0]
        self.Aeq = _array("Aeq", Aeq, (ne, nz))
        self.beq = np.zeros(ne) if self.beq is None else _array("beq", self.beq, (ne,))
        self.Eeq = np.zeros((ne, nth)) if self.Eeq is None else _array("Eeq", self.Eeq, (ne, nth))
        for name, lo, up in (("lbz/ubz", self.lbz, self.ubz), ("lba/uba", self.lba, self.uba)):
            if np.any(lo > up):
                raise ModelError(f"{name}: a lower side is above its upper side")

    # ------------------------------------------------------------------ sizes
    @property
    def nz(self) -> int:
        """Number of decision variables."""
        return self.H.shape[0]

    @property
    def nth(self) -> int:
        """Size of the parameter theta."""
        return self.F.shape[1]

    @property
    def ng(self) -> int:
        """Number of general (two-sided) rows."""
        return self.A.shape[0]

    @property
    def ne(self) -> int:
        """Number of equalities."""
        return self.Aeq.shape[0]

    # ------------------------------------------------------------------ derived data
    @cached_property
    def rows(self) -> OneSidedRows:
        """The inequalities as one-sided rows (an index map, built on first use).

        Order: per bound j, its upper then its lower side; then per general row i, its upper
        then its lower side; finite sides only.
        """
        nz = self.nz
        b0, src, sign = [], [], []
        for offset, lo, up in ((0, self.lbz, self.ubz), (nz, self.lba, self.uba)):
            bound = np.stack((up, -lo), axis=1).reshape(-1)  # (upper, lower) per constraint
            keep = np.flatnonzero(np.isfinite(bound))
            b0.append(bound[keep])
            src.append(offset + keep // 2)
            sign.append(np.where(keep % 2 == 0, 1.0, -1.0))
        return OneSidedRows(self.A, self.Ath, b0=np.concatenate(b0), n_bound=b0[0].size,
                            source=np.concatenate(src).astype(int), sign=np.concatenate(sign))

    def check_theta(self, theta) -> np.ndarray:
        """theta as a float vector of size nth, finite (ModelError otherwise)."""
        return _array("theta", theta, (self.nth,))

    def cholesky(self) -> tuple[np.ndarray, bool]:
        """``scipy.linalg.cho_factor`` of H (lower); :class:`ModelError` when H is not
        positive definite."""
        try:
            return sla.cho_factor(self.H, lower=True, check_finite=False)
        except np.linalg.LinAlgError as exc:
            raise ModelError(f"H ({self.nz} x {self.nz}) should be positive definite: {exc}") from exc

    def gradient(self, theta: np.ndarray) -> np.ndarray:
        """Linear term F theta + f."""
        return self.F @ theta + self.f

    def row_bounds(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of the rows [A; Aeq] at theta (equalities: lower = upper)."""
        shift = self.Ath @ theta
        eq = self.beq + self.Eeq @ theta
        return (np.concatenate((self.lba + shift, eq)), np.concatenate((self.uba + shift, eq)))

    def multipliers(self, W, lam_W: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lam_x, lam_a) in CasADi's convention from one-sided multipliers lam_W >= 0 of rows W
        (indices into :attr:`rows`) and equality multipliers nu."""
        rows = self.rows
        idx = np.asarray(W, dtype=int)
        lam = np.zeros(self.nz + self.ng)
        np.add.at(lam, rows.source[idx], rows.sign[idx] * lam_W)
        return lam[:self.nz], np.concatenate((lam[self.nz:], nu))

    def kkt_residual(self, theta, z, lam_x, lam_a) -> float:
        """Worst KKT residual at (z, lam_x, lam_a) in CasADi's convention.

        Stationarity ``H z + g + lam_x + [A; Aeq]' lam_a`` relative to ``max(1, max|g|)``,
        ``g = F theta + f``; primal feasibility of bounds, rows and equalities (absolute); sign
        and complementarity: a positive multiplier only on an active upper side, a negative
        one only on an active lower side (``|multiplier * gap|`` relative to
        ``max(1, max|multiplier|)``, i.e. the gap of the sides that carry the largest
        multipliers, in constraint units).
        """
        g = self.gradient(theta)
        ng = self.ng
        stat = self.H @ z + g + lam_x + self.A.T @ lam_a[:ng] + self.Aeq.T @ lam_a[ng:]
        lo, up = self.row_bounds(theta)
        az = np.concatenate((self.A @ z, self.Aeq @ z))
        viol = max(float(np.max(self.lbz - z, initial=0.0)), float(np.max(z - self.ubz, initial=0.0)),
                   float(np.max(lo - az, initial=0.0)), float(np.max(az - up, initial=0.0)))
        comp = 0.0
        for lam, up_gap, lo_gap in ((lam_x, self.ubz - z, z - self.lbz), (lam_a, up - az, az - lo)):
            for mult, gap in ((np.maximum(lam, 0.0), up_gap), (np.maximum(-lam, 0.0), lo_gap)):
                with np.errstate(invalid="ignore"):
                    prod = np.where(mult > 0, mult * gap, 0.0)  # an infinite gap needs a zero multiplier
                comp = max(comp, float(np.abs(prod).max(initial=0.0)))
        lam_max = max(1.0, float(np.abs(lam_x).max(initial=0.0)), float(np.abs(lam_a).max(initial=0.0)))
        return max(np.abs(stat).max(initial=0.0) / max(1.0, np.abs(g).max(initial=0.0)), viol,
                   comp / lam_max)

    # ------------------------------------------------------------------ building blocks
    @classmethod
    def from_one_sided(cls, H, F, Ain, b0, bth, Aeq=None, Eeq=None, f=None) -> ParametricQp:
        """The QP ``min 1/2 z'Hz + (F theta + f)'z  s.t.  Ain z <= b0 + bth theta,  Aeq z = Eeq theta``.

        Each row becomes a general row with an upper side only, so :attr:`rows` keeps the
        order (and the indices) of ``Ain``.
        """
        Ain = np.asarray(Ain, dtype=float)
        return cls(H=H, F=F, f=f, A=Ain, lba=np.full(Ain.shape[0], -np.inf), uba=b0, Ath=bth,
                   Aeq=Aeq, Eeq=Eeq)

    def with_parameters(self, count: int) -> ParametricQp:
        """The same QP with ``count`` new trailing parameters (zero columns), e.g. z - y of ADMM."""
        pad = lambda M: np.hstack((M, np.zeros((M.shape[0], int(count)))))  # noqa: E731
        return ParametricQp(H=self.H, F=pad(self.F), f=self.f, lbz=self.lbz, ubz=self.ubz, A=self.A,
                            lba=self.lba, uba=self.uba, Ath=pad(self.Ath), Aeq=self.Aeq, beq=self.beq,
                            Eeq=pad(self.Eeq))

    def with_variables(self, count: int, lower=None, upper=None) -> ParametricQp:
        """The same QP with ``count`` new trailing decision variables (zero cost, not in any row)."""
        c = int(count)
        nz = self.nz
        H = np.zeros((nz + c, nz + c))
        H[:nz, :nz] = self.H
        padz = lambda M: np.hstack((M, np.zeros((M.shape[0], c))))  # noqa: E731
        lo = np.full(c, -np.inf) if lower is None else np.broadcast_to(np.asarray(lower, float), (c,))
        up = np.full(c, np.inf) if upper is None else np.broadcast_to(np.asarray(upper, float), (c,))
        return ParametricQp(H=H, F=np.vstack((self.F, np.zeros((c, self.nth)))),
                            f=np.concatenate((self.f, np.zeros(c))),
                            lbz=np.concatenate((self.lbz, lo)), ubz=np.concatenate((self.ubz, up)),
                            A=padz(self.A), lba=self.lba, uba=self.uba, Ath=self.Ath,
                            Aeq=padz(self.Aeq), beq=self.beq, Eeq=self.Eeq)

    def add_cost(self, Gz, Gth, g0=None, weight=1.0) -> ParametricQp:
        """The QP with the cost term ``1/2 r' diag(weight) r``, r = Gz z + Gth theta + g0, added.

        E.g. ADMM's rho/2 ||x_i(k) - c||^2 with x_i(k) = Gz z + Gth theta from
        :func:`pnsmpc.mpc.condensed.predicted_states` and c a trailing parameter
        (:meth:`with_parameters`): pass Gth with -1 in c's column and weight rho. The
        constant part of the term is dropped.
        """
        Gz = np.atleast_2d(np.asarray(Gz, dtype=float))
        nr = Gz.shape[0]
        Gz = _array("Gz", Gz, (nr, self.nz))
        Gth = _array("Gth", np.atleast_2d(np.asarray(Gth, dtype=float)), (nr, self.nth))
        g0 = np.zeros(nr) if g0 is None else _array("g0", g0, (nr,))
        w = _array("weight", np.broadcast_to(np.asarray(weight, float), (nr,)), (nr,))
        if np.any(w < 0):
            raise ModelError("weight should be >= 0 (a convex cost term)")
        WGz = w[:, None] * Gz
        H = self.H + Gz.T @ WGz
        return ParametricQp(H=0.5 * (H + H.T), F=self.F + WGz.T @ Gth, f=self.f + WGz.T @ g0,
                            lbz=self.lbz, ubz=self.ubz, A=self.A, lba=self.lba, uba=self.uba,
                            Ath=self.Ath, Aeq=self.Aeq, beq=self.beq, Eeq=self.Eeq)
