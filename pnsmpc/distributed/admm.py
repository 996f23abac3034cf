"""Cooperative distributed MPC: the centralized P^N solved by consensus ADMM.

Partition (Dss, :mod:`pnsmpc.distributed.partition`): area i's predictions depend on its
own ``x_i, u_i, dP_L_i`` and on its neighbours' angle trajectories ``theta_j(0..N-1)``.
The cost and the constraints of P^N are sums of per-area terms, so P^N is::

    min sum_i f_i(u_i, v_i)   s.t.  v_ij = theta_j(1..N-1)   for every tie (i, j)

where ``v_ij`` is area i's copy of neighbour j's predicted angles (theta_j(0) is measured
and sent once per step) and f_i is area i's local MPC (:mod:`pnsmpc.distributed.local_qp`)
with v_i as exogenous input. Consensus ADMM (Boyd et al. 2011, section 7.2; the scheme of
``SamuelMallick/distributed-mpc-reinforcement-learning`` and ``OptCon/dmpc_scalability``)
with one global angle trajectory ``tbar_j`` per area, owned by area j, and scaled duals:

1. every area solves its local QP with the penalty ``rho/2 |own angles - tbar_i + w_ii|^2
   + rho/2 sum_j |v_ij - tbar_j + w_ij|^2`` (one affine law, factorized once: the
   penalty Hessian is constant);
2. area i sends ``v_ij + w_ij`` to neighbour j (N-1 floats); area j averages its own
   angles and the received copies into the new ``tbar_j`` and sends it back (N-1 floats);
3. duals ``w += copy - tbar``.

It stops when the primal residual ``max |copy - tbar|`` and the dual residual
``max |tbar - tbar_previous|`` (the ADMM dual residual divided by rho; both in radians)
are both below their tolerances, or after ``max_iterations``; ``extras["stop"]`` says which.
The stopping test is a max over the areas' two local residuals (an all-reduce of two
floats per area and iteration, counted in ``extras["reduction_floats"]``; the data of the
iterates only ever travel between neighbours, through the mailbox). Warm start: the
previous step's ``tbar`` and duals shifted by one sample.

Status: ``"optimal"`` only when both tolerances were met AND every local QP solve of the
step was verified (affine law checked, or the active set of a DAQP solve polished and
checked); otherwise ``"solver_failed"`` with ``extras["reason"]`` (``"max_iterations"``
or ``"local_qp_failed"``), and an area without a verified plan applies its equilibrium
input clipped to its bounds. As in the centralized controller, a load whose equilibrium
input ``u_i^O = dP_L_i`` lies outside an area's bound makes P^N infeasible: status
``"infeasible_load"`` (checked locally by each area; the iteration still runs and gives
the inputs), ``extras["reason"]`` naming the areas. ``u`` is always within bounds.

Events (plug-and-play): :meth:`AdmmMpc.handle_event`, see :mod:`pnsmpc.distributed.admm_events`.

Terminal ingredients
--------------------
``zero``: x_i(N) = x_i^O in each local QP (separable, exactly the centralized MPCzero).

``diag``: the block-diagonal ``S = diag(S_i)`` and ``K = diag(K_i)`` of the certified
MPCdiag design (:func:`pnsmpc.mpc.terminal.terminal_design`), terminal cost
``|x_i(N)-x_i^O|^2_{S_i}`` in each local QP and LOCAL terminal sets
``X_i(c_i) = {d_i : d_i'S_i d_i <= c_i}`` whose levels satisfy ``sum_i c_i <= 1`` (initially
``c_i = level/M``; level 1 for the MPCdiag design; with the area-by-area synthesis of
:mod:`pnsmpc.mpc.distributed_terminal`, its ``network_level``, and "1" below reads
"network_level"). Argument: (a) the product of the local sets lies in the network's
certified terminal set ``X_f = {d : d'Sd <= 1}`` because ``d'Sd = sum_i d_i'S_i d_i <=
sum_i c_i <= 1``; on X_f the design certifies the constraints and the decrease
``V(d+) <= V(d) - l(d, Kd)``, ``V(d) = d'Sd``, ``d+ = (A+BK) d``. (b) After a step with
terminal states ``d_i`` (``d_i'S_i d_i <= c_i``), area i updates its level locally::

    c_i <- c_i + |d_i+|^2_{S_i} - |d_i|^2_{S_i},  d_i+ = (A_ii + b_i K_i) d_i + sum_j a_ij d_theta_j

(it needs only its neighbours' terminal angles: one float per neighbour and step). Then
``sum_i c_i`` does not increase, since ``sum_i |d_i+|^2_{S_i} = V(d+) <= V(d)``, so the
product of the local sets stays inside X_f; and ``|d_i+|^2_{S_i} <= c_i(new)`` exactly
when ``|d_i|^2_{S_i} <= c_i(old)``, so the shifted plan with the tail u_i = u_i^O + K_i d_i
is feasible for the new local sets: recursive feasibility and the usual MPC Lyapunov
argument carry over from MPCdiag (for a constant load and an exactly solved P^N; ADMM's
inexactness is reported by the status, not hidden). This is the distributed analogue of
MPCdiag (compare the time-varying local terminal sets of Conte, Jones, Morari & Zeilinger
2016); its P^N is MPCdiag with X_f restricted to the product set, so it equals the
centralized MPCdiag whenever the terminal constraints are inactive. A local QP whose
ellipsoid is active is solved through its scalar multiplier
(:meth:`LocalSolver.solve_ellipsoid`, verified).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from pnsmpc.distributed.common import (
    LocalSettings,
    check_measurement,
    distributed_spec,
    equilibrium_outside,
    local_settings,
    make_mailbox,
    shift,
    step_result,
)
from pnsmpc.distributed.local_qp import LocalModel, LocalSolver, build_local_qp
from pnsmpc.distributed.mailbox import Mailbox
from pnsmpc.distributed.partition import AreaBlocks, partition_dss
from pnsmpc.errors import ControllerConfigError
from pnsmpc.model.discretize import DiscreteModel
from pnsmpc.network.layout import STATES_PER_AREA as NX
from pnsmpc.network.network import Network

__all__ = ["AdmmOptions", "AdmmArea", "AdmmMpc"]

TERMINAL_SYNTHESES = ("centralized", "distributed")
GUARANTEES = {
    "zero": "MPCzero's (recursive feasibility, asymptotic stability) on steps where ADMM converged; "
            "other steps are reported",
    "diag": "MPCdiag's with local terminal sets (levels sum <= 1) on steps where ADMM converged; "
            "other steps are reported",
}


def area_terminal(design, network: Network) -> tuple[list, list, float]:
    """Per-area ``S_i`` (4, 4), ``K_i`` (4,) and the network level of a block-diagonal design.

    Accepts an ``lmi.TerminalDesign`` (dense block-diagonal ``S``, ``K``, ``level``) or a
    :class:`pnsmpc.mpc.distributed_terminal.DistributedTerminal` (dicts by area id,
    ``network_level``).
    """
    M = network.n_areas
    if isinstance(design.S, dict):
        ids = network.area_ids
        return ([np.asarray(design.S[a], float) for a in ids],
                [np.asarray(design.K[a], float).reshape(NX) for a in ids], float(design.network_level))
    rows = [slice(NX * i, NX * (i + 1)) for i in range(M)]
    return ([design.S[r, r] for r in rows], [design.K[i, r] for i, r in enumerate(rows)], float(design.level))


@dataclass(frozen=True)
class AdmmOptions:
    """Settings of :class:`AdmmMpc`.

    Attributes
    ----------
    rho : float
        ADMM penalty (cost units per rad^2), fixed.
    eps_primal, eps_dual : float
        Tolerances of the primal and dual residuals [rad].
    max_iterations : int
    tol : float
        Verification tolerance of every local QP solve.
    relaxation : float
        Over-relaxation alpha in (0, 2) (Boyd et al. 2011, section 3.4.3): the averaging and
        dual steps use ``alpha * x + (1 - alpha) * tbar_previous``; 1 is plain ADMM.
    terminal_synthesis : {"centralized", "distributed"}
        ``diag`` only: block-diagonal S, K from the whole network's LMI
        (:func:`pnsmpc.mpc.terminal.terminal_design`) or from the area-by-area synthesis
        :func:`pnsmpc.mpc.distributed_terminal.distributed_terminal`.
    """

    rho: float = 1000.0
    eps_primal: float = 1e-5
    eps_dual: float = 1e-5
    max_iterations: int = 100
    tol: float = 1e-8
    terminal_synthesis: str = "centralized"
    relaxation: float = 1.0

    def __post_init__(self) -> None:
        if not (isinstance(self.relaxation, (int, float)) and 0.0 < self.relaxation < 2.0):
            raise ControllerConfigError(f"options.relaxation: expected a number in (0, 2), found {self.relaxation!r}")
        if self.terminal_synthesis not in TERMINAL_SYNTHESES:
            raise ControllerConfigError(f"options.terminal_synthesis: expected one of "
                                        f"{', '.join(TERMINAL_SYNTHESES)}, found {self.terminal_synthesis!r}")
        for name in ("rho", "eps_primal", "eps_dual", "tol"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ControllerConfigError(f"options.{name}: expected a finite number > 0, found {value!r}")
        if isinstance(self.max_iterations, bool) or not isinstance(self.max_iterations, int) \
                or self.max_iterations < 1:
            raise ControllerConfigError(f"options.max_iterations: expected an integer >= 1, "
                                        f"found {self.max_iterations!r}")


class AdmmArea:
    """Area i's part of the ADMM: its local QP, its consensus angles and its duals.

    Decision ``y = (u_i(0..N-1), v_i)`` with ``v_i[r] = `` copy of neighbour r's
    theta(1..N-1); parameter ``p = (x_i(0), dP_L_i, theta_nbr(0), targets)``.
    """

    def __init__(self, blocks: AreaBlocks, settings: LocalSettings, rho: float, tol: float,
                 S: np.ndarray | None, K: np.ndarray | None, level: float, relaxation: float = 1.0) -> None:
        self.index, self.neighbours = blocks.index, blocks.neighbours
        self.relaxation = float(relaxation)
        self.blocks = blocks
        N, d = settings.N, len(blocks.neighbours)
        n1 = N - 1
        self.N, self.d, self.n1 = N, d, n1
        ny, npar = N + d * n1, 5 + d + (1 + d) * n1
        Wy, Wp = np.zeros((N * d, ny)), np.zeros((N * d, npar))
        for r in range(d):
            Wp[r, 5 + r] = 1.0
            for k in range(1, N):
                Wy[k * d + r, N + r * n1 + k - 1] = 1.0
        self._t0 = 5 + d  # first target entry in p
        npen = (1 + d) * n1
        Cx = np.zeros((npen, N * NX))
        Cx[np.arange(n1), NX * np.arange(n1)] = 1.0  # theta_i(k), k = 1..N-1
        Cy = np.zeros((npen, ny))
        Cy[n1:, N:] = np.eye(d * n1)
        Cp = np.zeros((npen, npar))
        Cp[:, self._t0:] = -np.eye(npen)
        model = LocalModel(A=blocks.A, b=blocks.b, l=blocks.l, E=blocks.a)
        i = blocks.index
        self.S, self.K = S, K
        self.qp = build_local_qp(model, N=N, q_diag=settings.q_diag, r=settings.r,
                                 theta_max=settings.theta_max[i], u_max=settings.u_max[i], Wy=Wy, Wp=Wp,
                                 terminal="zero" if S is None else "ellipsoid", S=S, rho=rho,
                                 Cy=Cy, Cp=Cp, Cx=Cx)
        self.solver = LocalSolver(self.qp, tol=tol)
        self._own_y = self.qp.Xy[0:n1 * NX:NX]
        self._own_p = self.qp.Xp[0:n1 * NX:NX]
        self.p = np.zeros(npar)
        self.level0 = level
        self.reset()

    def reset(self) -> None:
        """Forget the warm start (consensus angles, duals) and the terminal level."""
        self.tbar = None  # own consensus angles theta_i(1..N-1)
        self.nbar = np.zeros((self.d, self.n1))  # neighbours' consensus angles, as received
        self.w_own = np.zeros(self.n1)
        self.w_nb = np.zeros((self.d, self.n1))
        self.level = self.level0
        self.y = None

    def begin_step(self, x_i: np.ndarray, load_i: float) -> np.ndarray:
        """Set the local data; return the first message (theta_i(0), tbar_i), N floats."""
        self.p[:NX] = x_i
        self.p[NX] = load_i
        if self.tbar is None:
            self.tbar = np.full(self.n1, x_i[0])
        else:
            self.tbar = shift(self.tbar)
            self.w_own = shift(self.w_own)
            self.w_nb = shift(self.w_nb)
        self.ok = True
        return np.concatenate(([x_i[0]], self.tbar))

    def receive_first(self, r: int, payload: np.ndarray) -> None:
        self.p[5 + r] = payload[0]
        self.nbar[r] = payload[1:]

    def local_solve(self) -> None:
        """Step 1: the local QP at the current targets (verified), own angles and copies."""
        p, t0, n1 = self.p, self._t0, self.n1
        p[t0:t0 + n1] = self.tbar - self.w_own
        p[t0 + n1:] = (self.nbar - self.w_nb).ravel()
        ok, y, _ = self.solver.solve_terminal(p, self.S, self.level)
        if not ok:
            self.ok = False
            return
        self.y = y
        self.own = self._own_y @ y + self._own_p @ p
        self.copies = y[self.N:].reshape(self.d, n1)

    def outgoing_copies(self) -> np.ndarray:
        """Step 2a: ``v_ij + w_ij`` for each neighbour (rows in neighbour order), relaxed."""
        a = self.relaxation
        if a != 1.0:
            self.own_hat = a * self.own + (1.0 - a) * self.tbar
            self.copies_hat = a * self.copies + (1.0 - a) * self.nbar
        else:
            self.own_hat, self.copies_hat = self.own, self.copies
        return self.copies_hat + self.w_nb

    def average(self, received: list[np.ndarray]) -> np.ndarray:
        """Step 2b: the new consensus angles of this area from its own and the copies."""
        total = self.own_hat + self.w_own
        for payload in received:
            total = total + payload
        self.tbar_new = total / (1 + self.d)
        return self.tbar_new

    def update_duals(self, nbar_new: np.ndarray) -> tuple[float, float]:
        """Step 3: duals; return (primal residual, dual residual) of this area."""
        r_own = self.own - self.tbar_new
        r_nb = self.copies - nbar_new
        self.w_own += self.own_hat - self.tbar_new
        self.w_nb += self.copies_hat - nbar_new
        primal = max(np.abs(r_own).max(), np.abs(r_nb).max(initial=0.0))
        dual = float(np.abs(self.tbar_new - self.tbar).max())
        self.tbar, self.nbar = self.tbar_new, nbar_new
        return float(primal), dual

    def relabel(self, blocks: AreaBlocks) -> None:
        """Take the area's new position (same model, same neighbours, renumbered) after an event."""
        self.blocks, self.index, self.neighbours = blocks, blocks.index, blocks.neighbours

    def adopt_warm_start(self, old: AdmmArea, old_ids: list[int], new_ids: list[int]) -> None:
        """Keep ``old``'s consensus angles and duals (rows of the neighbours it still has, by id)."""
        self.tbar = None if old.tbar is None else old.tbar.copy()
        self.w_own = old.w_own.copy()
        for r, a in enumerate(new_ids):
            if a in old_ids:
                k = old_ids.index(a)
                self.nbar[r], self.w_nb[r] = old.nbar[k], old.w_nb[k]

    def set_level(self, level: float) -> None:
        """Start (and reset to) the terminal level ``level``."""
        self.level0 = self.level = float(level)

    def terminal_state(self) -> np.ndarray:
        """d_i = x_i(N) - x_i^O of the current plan."""
        return self.qp.Ty @ self.y + self.qp.Tp @ self.p

    def update_level(self, nbr_terminal_angles: np.ndarray) -> None:
        """The level update of the module docstring (diag)."""
        d = self.terminal_state()
        b = self.blocks
        d_plus = (b.A + np.outer(b.b, self.K)) @ d + b.a @ nbr_terminal_angles
        self.level = max(0.0, self.level + float(d_plus @ self.S @ d_plus) - float(d @ self.S @ d))


class AdmmMpc:
    """Cooperative distributed MPC by consensus ADMM (see the module docstring).

    Parameters
    ----------
    network : Network
    model : DiscreteModel
        The Dss model (refused otherwise).
    options : AdmmOptions, optional
    design : lmi.TerminalDesign or DistributedTerminal, optional
        Block-diagonal terminal ingredients (``diag``); None for ``zero``.
    design_time : float
        Wall time the design took [s], recorded in :attr:`spec`.

    Attributes
    ----------
    spec : ControllerSpec
        What the controller runs with (updated by :meth:`handle_event`).
    """

    def __init__(self, network: Network, model: DiscreteModel, options: AdmmOptions | None = None,
                 design=None, *, design_time: float = 0.0) -> None:
        self.options = AdmmOptions() if options is None else options
        self.spec = distributed_spec("admm", network, model, design, design_time,
                                     GUARANTEES["zero" if design is None else "diag"], "neighbours")
        self.network, self.model = network, model
        self.settings = local_settings(network)
        blocks = partition_dss(model, network)
        M = network.n_areas
        self.mailbox: Mailbox = make_mailbox(network)
        self.areas: list[AdmmArea] = []
        Ss, Ks, total = area_terminal(design, network) if design is not None else ([None] * M, [None] * M, 1.0)
        for b in blocks:
            self.areas.append(self._new_area(b, Ss[b.index], Ks[b.index], total / M))
        self.reset()

    def _new_area(self, blocks: AreaBlocks, S, K, level: float) -> AdmmArea:
        opt = self.options
        return AdmmArea(blocks, self.settings, opt.rho, opt.tol, S, K, level=level, relaxation=opt.relaxation)

    def reset(self) -> None:
        for area in self.areas:
            area.reset()
        self.mailbox.clear()

    def handle_event(self, event, network_after: Network) -> dict:
        """Local redesign on a ``plug_in`` / ``unplug`` (:mod:`pnsmpc.distributed.admm_events`).

        Only the areas whose local Dss model changes (the joining area and its neighbours; the
        leaving area's former neighbours) get new blocks, computed from their own and their
        neighbours' data, and a new local QP; with ``diag`` their terminal ingredients follow
        the synthesis (distributed: the plug-in check decides, an unplug redesigns only the
        neighbours whose local check fails). Every other area keeps its :class:`AdmmArea`
        object, warm start included; a rebuilt area keeps its own warm start and its duals
        towards the neighbours it still has, a joining area starts cold. The mailbox follows
        the new ties, and ``spec`` (model, S) describes what runs after the event. With
        ``diag`` the level budget is split again, ``c_i = network_level / M`` for every
        area (as at the start; it needs the design's network level and M).

        Returns
        -------
        dict
            ``accepted``, ``reason``, ``redesigned`` (ids of the areas whose local QP or
            terminal ingredients were recomputed), ``design_time`` [s, wall].
        """
        from pnsmpc.distributed import admm_events as ev

        start = time.perf_counter()
        before = self.network
        changed = ev.changed_areas(event.action, event.area, before, network_after)
        old = {before.area_ids[a.index]: a for a in self.areas}
        blocks = {a: (ev.local_blocks(network_after, a) if a in changed else ev.relabel(old[a].blocks, before,
                                                                                        network_after))
                  for a in network_after.area_ids}
        model = ev.dss_model([blocks[a] for a in network_after.area_ids], network_after)
        current = self.spec.terminal
        synthesis = "distributed" if current is not None and isinstance(current.S, dict) else "centralized"
        term = ev.terminal_after(current, synthesis, event.action, event.area, network_after, model)
        if event.action == "plug_in" and not term.accepted:
            reason = term.reason if term.reason.startswith("refused") else f"refused: {term.reason}"
            return {"accepted": False, "reason": reason, "redesigned": [],
                    "design_time": time.perf_counter() - start}
        rebuilt = sorted(set(changed) | set(term.redesigned), key=network_after.area_index)
        self._install(network_after, model, blocks, old, rebuilt, term)
        return {"accepted": term.accepted, "reason": self._event_reason(event, changed, term),
                "redesigned": sorted(rebuilt), "design_time": time.perf_counter() - start}

    def _install(self, after: Network, model: DiscreteModel, blocks: dict, old: dict, rebuilt: list,
                 term) -> None:
        """The areas of ``after``: new objects for ``rebuilt``, the others kept (relabelled)."""
        before = self.network
        self.network, self.model, self.settings = after, model, local_settings(after)
        M = after.n_areas
        if term.design is not None:
            Ss, Ks, total = area_terminal(term.design, after)
        else:
            Ss, Ks, total = [None] * M, [None] * M, 1.0
        areas = []
        for k, a in enumerate(after.area_ids):
            b = blocks[a]
            if a in rebuilt:
                area = self._new_area(b, Ss[k], Ks[k], total / M)
                if a in old:
                    area.adopt_warm_start(old[a], [before.area_ids[j] for j in old[a].neighbours],
                                          [after.area_ids[j] for j in b.neighbours])
            else:
                area = old[a]
                area.relabel(b)
                if area.S is not None:
                    area.set_level(total / M)
            areas.append(area)
        self.areas = areas
        self.mailbox = make_mailbox(after)
        S = None if term.design is None else scipy.linalg.block_diag(*Ss)
        self.spec = dataclasses.replace(self.spec, model=model, S=S, terminal=term.design)

    @staticmethod
    def _event_reason(event, changed, term) -> str:
        what = "local QPs rebuilt (their Dss model changed): " + str(list(changed))
        if term.design is None:
            return f"{term.reason}; {what}"
        kept = [a for a in changed if a not in term.redesigned]
        text = f"{term.reason}; terminal S_i, K_i redesigned: {list(term.redesigned)}"
        if kept:
            text += f"; local check passed, S_i kept: {kept}"
        return f"{text}; {what}"

    def _exchange_first(self, xs, load, times) -> None:
        box = self.mailbox
        for area in self.areas:
            t = time.thread_time()
            msg = area.begin_step(xs[area.index], load[area.index])
            times[area.index] += time.thread_time() - t
            for j in area.neighbours:
                box.send(area.index, j, msg)
        box.new_round()
        for area in self.areas:
            for r, j in enumerate(area.neighbours):
                area.receive_first(r, box.receive(area.index, j))

    def _iterate(self, times) -> tuple[float, float]:
        box, areas = self.mailbox, self.areas
        for area in areas:
            t = time.thread_time()
            area.local_solve()
            times[area.index] += time.thread_time() - t
            if not area.ok:
                return np.inf, np.inf
        for area in areas:
            out = area.outgoing_copies()
            for r, j in enumerate(area.neighbours):
                box.send(area.index, j, out[r])
        box.new_round()
        received = [[box.receive(area.index, j) for j in area.neighbours] for area in areas]
        for area in areas:
            t = time.thread_time()
            msg = area.average(received[area.index])
            times[area.index] += time.thread_time() - t
            for j in area.neighbours:
                box.send(area.index, j, msg)
        box.new_round()
        primal = dual = 0.0
        for area in areas:
            nbar = np.array([box.receive(area.index, j) for j in area.neighbours]).reshape(area.d, -1)
            t = time.thread_time()
            rp, rd = area.update_duals(nbar)
            times[area.index] += time.thread_time() - t
            primal, dual = max(primal, rp), max(dual, rd)
        return primal, dual

    def _update_levels(self) -> None:
        box = self.mailbox
        for area in self.areas:
            theta_N = area.terminal_state()[0]
            for j in area.neighbours:
                box.send(area.index, j, [theta_N])
        box.new_round()
        for area in self.areas:
            angles = np.array([box.receive(area.index, j)[0] for j in area.neighbours])
            area.update_level(angles)

    def step(self, x, load):
        """One sample: ADMM iterations until both residuals meet the tolerances."""
        t0 = time.perf_counter()
        M, opt = len(self.areas), self.options
        xs, load = check_measurement(x, load, M)
        self.mailbox.reset_step()
        times = np.zeros(M)
        self._exchange_first(xs, load, times)
        stop, it, primal, dual = "max_iterations", 0, np.inf, np.inf
        while it < opt.max_iterations:
            it += 1
            primal, dual = self._iterate(times)
            if not np.isfinite(primal):
                stop = "local_qp_failed"
                break
            if primal <= opt.eps_primal and dual <= opt.eps_dual:
                stop = "converged"
                break
        u = np.empty(M)
        all_ok = all(a.ok for a in self.areas)
        for area in self.areas:
            i = area.index
            umax = self.settings.u_max[i]
            u[i] = area.y[0] if (area.ok and area.y is not None) else min(max(load[i], -umax), umax)
        if all_ok and self.areas[0].S is not None:
            self._update_levels()
        status = "optimal" if stop == "converged" else "solver_failed"
        extras = {"primal_residual": primal, "dual_residual": dual, "reduction_floats": 2 * M * it}
        if status != "optimal":
            extras["reason"] = stop
        outside = equilibrium_outside(load, self.settings.u_max, self.network.area_ids)
        if outside:
            status, extras["reason"] = "infeasible_load", outside
        return step_result(np.clip(u, -self.settings.u_max, self.settings.u_max), status, t0,
                           time.perf_counter(), "admm", iterations=it, mailbox=self.mailbox,
                           area_times=times, stop=stop, extras=extras)
