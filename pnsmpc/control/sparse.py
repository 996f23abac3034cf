"""Sparse (multiple-shooting) formulation of the centralized MPC problem P^N.

The condensed controller (:mod:`pnsmpc.control.centralized`) eliminates the states, which
gives a dense QP in the N*m inputs. Here the predicted states stay decision variables;
x(0) = x0 is data and, for the terminal "zero", x(N) = xO too, so both are eliminated::

    z = (u(0), x(1), u(1), ..., x(N-1), u(N-1) [, x(N)])

    min  1/2 z'H z + g(load)'z
    s.t. B u(0) - x(1)              = -A x0 - L load
         A x(k) + B u(k) - x(k+1)   = -L load                  k = 1..N-2
         A x(N-1) + B u(N-1)        = (Ex - L) load            (terminal "zero")
         u_lower <= u(k) <= u_upper,  x_lower <= x(k) <= x_upper  (k >= 1)

with ``H = 2 blkdiag(R, Q, R, ..., Q, R [, S])`` and ``g = -2 (R uO, Q xO, ..., R uO [, S xO])``:
the same problem as the condensed one (same optimum). ``H`` and the constraint matrix are
block-banded with the sparsity of ``(A, B)`` (with ``Dss``, A has the sparsity of the
tie-line graph), and the KKT matrix ``[[H, C'], [C, 0]]`` does not depend on
``(x0, load)``.

The QP is solved by :class:`pnsmpc.qp.sparse_box.SparseBoxQp` (``solver="schur"``, the one
solver of this formulation): a dual active-set method on one factorization of that KKT
matrix (made when the controller is built), working-set changes by Schur complement,
warm-started from the previous step's active set. Per step: one KKT solve plus one per
new active bound. The factorization is by areas (:class:`pnsmpc.qp.area_kkt.AreaKkt` on the
split of :mod:`pnsmpc.control.area_split`) when the problem has the structure of a
power network's ``Dss`` model (one input and four states per area, diagonal weights,
neighbours coupled through rank-one angle columns, terminal "zero", horizon at most
:data:`pnsmpc.control.area_split.AREA_SPLIT_MAX_HORIZON`); the step's first
solve then takes the interiors' part from a precomputed map of ``(x0, load)``. Otherwise
it is QDLDL's sparse LDL' (AMD ordering). Every answer is verified on the QP data (stationarity,
equalities, bounds, multiplier signs and complementarity;
:func:`pnsmpc.qp.sparse_box.box_qp_kkt_residual`) and is ``"optimal"`` only when the worst
residual is at most the verification tolerance (:data:`pnsmpc.settings.VERIFY_TOL`).

Statuses (u is always within the input bounds): ``"optimal"``; ``"infeasible_load"``
(uO or xO outside the bounds) and ``"infeasible"`` (the dual active-set method stopped
without an optimum and the least total bound violation of the phase-1 LP is certified
positive: by weak duality from the method's dual ray, :meth:`SparseBoxQp.farkas_bound
<pnsmpc.qp.sparse_box.SparseBoxQp.farkas_bound>`, else by the LP itself (HiGHS):
P^N has no feasible point; ``extras["min_violation"]`` is that certified lower bound);
``"solver_failed"`` (no verified answer, incl. a QP optimum outside the terminal ellipsoid,
see below). When not optimal, u comes, as in the condensed controller, from the soft
re-solve (path ``soft_qp``: state bounds and x(N) = xO relaxed by the exact penalty of
:mod:`pnsmpc.qp.soft`, the dynamics and input bounds hard; Clarabel,
:class:`pnsmpc.qp.soft.SparseSoftQp`, not verified; ``extras["max_slack"]``), up to
:data:`pnsmpc.settings.SPARSE_SOFT_MAX_VARIABLES` soft variables; above, when it fails or
when the ellipsoid is the trouble, the previous plan shifted (path
``shifted_plan``) or else uO clipped to the bounds (path ``clipped_equilibrium``);
``extras["reason"]`` says why.

Limitation: for the terminal "ellipsoid" the quadratic constraint
``(x(N)-xO)'S(x(N)-xO) <= level`` is not a QP constraint. When the QP optimum lies inside
the ellipsoid it is the optimum of P^N; otherwise the step is ``"solver_failed"`` with
reason ``"terminal_set_active"``: use the condensed
:class:`pnsmpc.control.centralized.CentralizedMpc` (exact SOCP path) when it can be active.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from pnsmpc.control.area_split import area_split
from pnsmpc.control.protocol import ControllerSpec, ControlStep
from pnsmpc.errors import ControllerConfigError, ModelError
from pnsmpc.mpc.problem import MpcProblem
from pnsmpc.qp.area_kkt import AreaKkt
from pnsmpc.qp.soft import SparseSoftQp
from pnsmpc.qp.sparse_box import SparseBoxQp
from pnsmpc.settings import (
    CONDENSED_MAX_HORIZON,
    CONDENSED_MAX_STATES,
    SPARSE_SOFT_MAX_VARIABLES,
    TERMINAL_LEVEL_RTOL,
    VERIFY_TOL,
)

__all__ = ["SPARSE_SOLVERS", "SparseMpc", "choose_formulation"]

SPARSE_SOLVERS = ("schur",)
"""The solvers of the sparse formulation (``"auto"`` is ``"schur"``)."""


def choose_formulation(n_states: int, N: int, terminal: str = "zero") -> str:
    """The default formulation for a problem of this size: ``"condensed"`` or ``"sparse"``.

    Parameters
    ----------
    n_states : int
        Number of states n (4 per area).
    N : int
        Horizon.
    terminal : {"zero", "ellipsoid", "full", "diag"}
        The terminal constraint: only the condensed controller handles the ellipsoid
        exactly (SOCP path), so it is chosen for every size then.

    Returns
    -------
    str
        ``"sparse"`` for the terminal "zero" when ``n_states >``
        :data:`pnsmpc.settings.CONDENSED_MAX_STATES` or ``N >``
        :data:`pnsmpc.settings.CONDENSED_MAX_HORIZON`; ``"condensed"`` otherwise. Measured
        (docs/performance.md, "Sparse MPC", ring plus chords): the condensed QP solved by
        DAQP, what a condensed step costs whenever the active set changes, takes 0.8 / 6.8 /
        88 ms at M = 5 / 10 / 20 against 0.5 / 0.8 / 1.2 ms for the sparse QP; the condensed
        controller keeps the benchmark's results bit for bit (n = 16 and 20).
    """
    for name, value in (("n_states", n_states), ("N", N)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ModelError(f"{name} is {value!r} but should be an integer >= 1")
    if terminal not in ("zero", "ellipsoid", "full", "diag"):
        raise ModelError(f"terminal is {terminal!r} but should be one of zero, ellipsoid, full, diag")
    if terminal != "zero":
        return "condensed"
    return "condensed" if n_states <= CONDENSED_MAX_STATES and N <= CONDENSED_MAX_HORIZON else "sparse"


def _layout(pb: MpcProblem) -> tuple[list[int], list[int], int]:
    """Offsets of u(k) (k = 0..N-1) and x(k) (k = 1..N-1, and N for the ellipsoid), and nz."""
    n, m, N = pb.n, pb.m, pb.N
    iu, ix = [0], [None]
    off = m
    for _ in range(1, N):
        ix.append(off)
        iu.append(off + n)
        off += n + m
    if pb.terminal != "zero":
        ix.append(off)
        off += n
    return iu, ix, off


def _assemble(pb: MpcProblem, iu: list[int], ix: list[int], nz: int):
    """H, C, bounds and the maps theta -> g, theta -> d (theta = (x0, load))."""
    n, m, N, p = pb.n, pb.m, pb.N, pb.p
    A, B, L, Ex, Eu = (sp.csr_matrix(M) for M in (pb.A, pb.B, pb.L, pb.Ex, pb.Eu))  # each converted once
    Q2, R2 = 2.0 * sp.csr_matrix(pb.Q), 2.0 * sp.csr_matrix(pb.R)
    S2 = 2.0 * sp.csr_matrix(pb.S) if pb.terminal != "zero" else None
    eye = sp.identity(n, format="csr")
    blocks_C, blocks_H = [], []
    for k in range(N):
        if k > 0:
            blocks_C.append((k * n, ix[k], A))
        blocks_C.append((k * n, iu[k], B))
        if k + 1 < N or S2 is not None:
            blocks_C.append((k * n, ix[k + 1], -eye))
    C = _place(blocks_C, (N * n, nz))
    for k in range(N):
        blocks_H.append((iu[k], iu[k], R2))
        if k > 0:
            blocks_H.append((ix[k], ix[k], Q2))
    if S2 is not None:
        blocks_H.append((ix[N], ix[N], S2))
    H = _place(blocks_H, (nz, nz))
    lb, ub = np.full(nz, -np.inf), np.full(nz, np.inf)
    for k in range(N):
        lb[iu[k]:iu[k] + m], ub[iu[k]:iu[k] + m] = pb.u_lower, pb.u_upper
        if k > 0:
            lb[ix[k]:ix[k] + n], ub[ix[k]:ix[k] + n] = pb.x_lower, pb.x_upper
    # g = G_l load;  d = D_x x0 + D_l load
    RE, QE = -(R2 @ Eu), -(Q2 @ Ex)
    g_blocks = [(iu[k], 0, RE) for k in range(N)] + [(ix[k], 0, QE) for k in range(1, N)]
    if S2 is not None:
        g_blocks.append((ix[N], 0, -(S2 @ Ex)))
    G_l = _place(g_blocks, (nz, p))
    D_x = _place([(0, 0, -A)], (N * n, n))
    last = (Ex - L) if S2 is None else -L
    D_l = _place([(k * n, 0, -L) for k in range(N - 1)] + [((N - 1) * n, 0, last)], (N * n, p))
    return H, C, lb, ub, G_l, D_x, D_l


def _place(blocks, shape) -> sp.csr_matrix:
    """Sparse matrix of the given shape with each (row, col, block) added at its offset."""
    rows, cols, vals = [], [], []
    for r0, c0, blk in blocks:
        coo = sp.coo_matrix(blk)
        rows.append(coo.row + r0)
        cols.append(coo.col + c0)
        vals.append(coo.data)
    if not rows:
        return sp.csr_matrix(shape)
    out = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=shape)
    out.eliminate_zeros()
    return out


class SparseMpc:
    """Centralized MPC on the sparse multiple-shooting QP (see the module docstring).

    Parameters
    ----------
    problem : MpcProblem
    solver : {"schur", "auto"}
        The QP solver (:class:`pnsmpc.qp.sparse_box.SparseBoxQp`); any other name is refused
        with :class:`~pnsmpc.errors.ControllerConfigError`.
    tol : float
        Verification tolerance of an ``"optimal"`` step.
    spec : ControllerSpec, optional
        What the controller was built from (:func:`pnsmpc.make_controller` gives it).

    ``step(x, load)`` returns a :class:`pnsmpc.control.protocol.ControlStep`; ``extras`` has
    ``kkt`` (worst verified residual), ``iterations`` and, when not optimal, ``reason``.
    """

    def __init__(self, problem: MpcProblem, solver: str = "schur", *, tol: float = VERIFY_TOL,
                 spec: ControllerSpec | None = None) -> None:
        if not isinstance(problem, MpcProblem):
            raise ModelError(f"problem should be an MpcProblem, not {type(problem).__name__}")
        if str(solver).lower() not in ("auto", *SPARSE_SOLVERS):
            raise ControllerConfigError(
                f"solver: expected 'auto' or 'schur' (the sparse formulation's solver), found {solver!r}")
        if problem.q:
            raise ModelError(f"SparseMpc does not take an exogenous input; W has shape {problem.W.shape} "
                             f"but should be ({problem.n}, 0)")
        self.problem = pb = problem
        self.spec = spec
        self.solver_name = "schur"
        self.tol = float(tol)
        self._iu, self._ix, self.nz = _layout(pb)
        H, C, lb, ub, self._G_l, self._D_x, self._D_l = _assemble(pb, self._iu, self._ix, self.nz)
        self.H, self.C, self.lb, self.ub = H, C, lb, ub
        self.nnz_H, self.nnz_C = int(H.nnz), int(C.nnz)
        Eb = sp.vstack((pb.Eu, -pb.Eu, pb.Ex, -pb.Ex), format="csr")
        eb = np.concatenate((pb.u_upper, -pb.u_lower, pb.x_upper, -pb.x_lower))
        self._Eb, self._eb = Eb[np.isfinite(eb)], eb[np.isfinite(eb)]  # the equilibrium's bounds
        self._soft: SparseSoftQp | None = None
        self._soft_entries, self._terminal_rows = self._soft_layout()
        self._dynamics_rows = np.setdiff1d(np.arange(C.shape[0]), self._terminal_rows)
        self._soft_variables = self.nz + self._soft_entries.size + self._terminal_rows.size
        self.qp = SparseBoxQp(H, C, lb, ub, tol=self.tol, kkt=self._area_kkt(H, C))
        self.reset()

    def _area_kkt(self, H, C) -> AreaKkt | None:
        """The KKT solver by areas (:mod:`pnsmpc.control.area_split`) when the problem has that
        structure, with the map (x0, load) -> (-g, d); None: QDLDL's."""
        K0 = sp.bmat([[H, C.T], [C, None]], format="csr")
        split = area_split(self.problem, self._iu, self._ix, self.nz, K0)
        if split is None:
            return None
        rhs_map = sp.bmat([[None, -self._G_l], [self._D_x, self._D_l]], format="csr")
        kkt = AreaKkt(K0, *split, rhs_map=rhs_map)
        kkt.check_regular()
        return kkt

    def reset(self) -> None:
        """Forget the warm start, the previous plan and the counts (the soft re-solve keeps
        nothing between steps)."""
        self._warm: tuple = ()
        self._plan: np.ndarray | None = None
        self.status_counts: dict[str, int] = {}

    # ------------------------------------------------------------------ solves
    def _solve(self, g, d, theta=None):
        res = self.qp.solve(g, d, warm=self._warm, theta=theta)
        ok = res.status == "optimal"
        self._warm = res.active if ok else ()
        info = {"kkt": res.kkt, "iterations": res.iterations, "active_bounds": len(res.active)}
        if not ok:
            # "infeasible" only when a certified lower bound of the phase-1 LP (least total bound
            # violation) is positive: first weak duality from the method's dual ray or last
            # multipliers (one sparse solve), else the LP itself (seconds at 100 areas); the
            # dual method's own proof rests on a dependence tolerance. Otherwise solver_failed.
            bound = max((self.qp.farkas_bound(sign * nu, d) for nu in res.extras.get("certificate_nu", ())
                         for sign in (1.0, -1.0)), default=-np.inf)
            how = "certified by the dual ray" if bound > self.tol else "phase-1 LP"
            info["min_violation"] = bound if bound > self.tol else self.qp.min_violation(d)
            infeasible = self.tol < info["min_violation"] < np.inf
            info["reason"] = "infeasible" if infeasible else "solver_failed"
            info["detail"] = (f"dual active set: {res.status}; least total bound violation >= "
                              f"{info['min_violation']:.2e} ({how})")
        return ok, res.z, info

    def qp_data(self, x, load) -> tuple[np.ndarray, np.ndarray]:
        """``(g, d)``: the linear term and the right-hand side of the QP at (x0, load)."""
        return self._G_l @ load, self._D_x @ x + self._D_l @ load

    def soft_qp(self, quadratic: float | None = None) -> SparseSoftQp:
        """The soft re-solve of this controller's QP (:class:`pnsmpc.qp.soft.SparseSoftQp`):
        the state bounds and x(N) = xO soft, the input bounds and dynamics hard; ``quadratic``:
        its c, by default from H. The controller builds its own, with the default c, at the
        first step that needs it; solve it with :meth:`soft_solve`."""
        S, T, D = self._soft_entries, self._terminal_rows, self._dynamics_rows
        G = sp.vstack((sp.identity(self.nz, format="csr")[S], self.C[T]), format="csr")
        lower = np.concatenate((np.isfinite(self.lb[S]), np.ones(T.size, bool)))
        upper = np.concatenate((np.isfinite(self.ub[S]), np.ones(T.size, bool)))
        lb, ub = self.lb.copy(), self.ub.copy()
        lb[S], ub[S] = -np.inf, np.inf  # the state bounds are soft rows
        return SparseSoftQp(self.H, G, lower, upper, lb, ub, E=self.C[D], quadratic=quadratic)

    def soft_solve(self, soft: SparseSoftQp, g: np.ndarray, d: np.ndarray):
        """``soft.solve`` at the QP data (g, d) of :meth:`qp_data`."""
        S, T, D = self._soft_entries, self._terminal_rows, self._dynamics_rows
        return soft.solve(g, d[D], np.concatenate((self.lb[S], d[T])), np.concatenate((self.ub[S], d[T])))

    def _soft_layout(self) -> tuple[np.ndarray, np.ndarray]:
        """(the bounded state entries of z, the rows of x(N) = xO): what the soft problem relaxes."""
        pb = self.problem
        states = np.ones(self.nz, dtype=bool)
        for i in self._iu:
            states[i:i + pb.m] = False
        soft_entries = np.flatnonzero(states & (np.isfinite(self.lb) | np.isfinite(self.ub)))
        terminal_rows = np.arange((pb.N - 1) * pb.n, pb.N * pb.n) if pb.terminal == "zero" else np.arange(0)
        return soft_entries, terminal_rows

    def _soft_answer(self, g, d):
        """The soft answer, or None above :data:`pnsmpc.settings.SPARSE_SOFT_MAX_VARIABLES`."""
        if self._soft is None:
            if self._soft_variables > SPARSE_SOFT_MAX_VARIABLES:
                return None
            self._soft = self.soft_qp()
        return self.soft_solve(self._soft, g, d)

    # ------------------------------------------------------------------ public API
    def plan(self, x, load) -> tuple[np.ndarray, np.ndarray]:
        """Solve at ``(x, load)`` and return the verified predicted ``(X, U)``, shapes (N+1, n), (N, m)."""
        x, load = self._check_inputs(x, load)
        ok, z, info = self._solve(*self.qp_data(x, load), np.concatenate((x, load)))
        if not ok:
            raise ModelError(f"sparse QP has no verified solution: {info.get('detail')}")
        return self._unpack(z, x, load)

    def _unpack(self, z, x, load):
        pb = self.problem
        X = [x] + [z[i:i + pb.n] for i in self._ix[1:]]
        if pb.terminal == "zero":
            X.append(pb.Ex @ load)
        U = [z[i:i + pb.m] for i in self._iu]
        return np.array(X), np.array(U)

    def _check_inputs(self, x, load):
        pb = self.problem
        if np.shape(x) != (pb.n,):
            raise ModelError(f"x has shape {np.shape(x)} but should be ({pb.n},)")
        if np.shape(load) != (pb.p,):
            raise ModelError(f"load has shape {np.shape(load)} but should be ({pb.p},)")
        x, load = np.asarray(x, dtype=float), np.asarray(load, dtype=float)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(load))):
            raise ModelError("x and load should be finite")
        return x, load

    def step(self, x, load) -> ControlStep:
        """One sample: the verified optimal u(0), or a fallback with its status."""
        t0 = time.perf_counter()
        x, load = self._check_inputs(x, load)
        pb = self.problem
        g, d = self.qp_data(x, load)
        if not (self._Eb @ load <= self._eb).all():
            ok, z, info = False, None, {"reason": "infeasible_load",
                                        "detail": "equilibrium (xO, uO) outside the bounds"}
        else:
            ok, z, info = self._solve(g, d, np.concatenate((x, load)))
        terminal_active = False
        if ok and pb.terminal == "ellipsoid":
            dN = z[self._ix[-1]:] - pb.Ex @ load
            if dN @ (pb.S @ dN) > pb.level * (1.0 + TERMINAL_LEVEL_RTOL):
                ok, terminal_active = False, True
                info.update(reason="solver_failed", detail="terminal_set_active: the QP optimum leaves X_f")
        soft = None
        if not ok and not terminal_active:
            soft = self._soft_answer(g, d)  # the soft problem drops X_f: no help when X_f is the trouble
        if ok:
            status, path, u = "optimal", "sparse_schur", z[:pb.m].copy()
            self._plan = np.array([z[i:i + pb.m] for i in self._iu])
        elif soft is not None and soft.found:
            status = info["reason"] if info["reason"] in ("infeasible_load", "infeasible") else "solver_failed"
            path, u = "soft_qp", soft.z[:pb.m].copy()
            self._plan = np.array([soft.z[i:i + pb.m] for i in self._iu])
            info.update(max_slack=soft.max_slack, soft_verified=False, soft_path=soft.path)
        else:
            status, path, u = self._fallback(info["reason"], load)
        u = np.clip(u, pb.u_lower, pb.u_upper)
        self.status_counts[status] = self.status_counts.get(status, 0) + 1
        return ControlStep(u=u, status=status, solve_time=time.perf_counter() - t0, path=path, extras=info)

    def _fallback(self, reason: str, load):
        pb = self.problem
        uO = np.clip(pb.Eu @ load, pb.u_lower, pb.u_upper)
        if self._plan is not None and pb.N > 1:
            u, path = self._plan[1].copy(), "shifted_plan"
            self._plan = np.vstack((self._plan[1:], uO))
        else:
            u, path = uO, "clipped_equilibrium"
        status = reason if reason in ("infeasible_load", "infeasible") else "solver_failed"
        return status, path, u
