"""Cooperative distributed MPC: the centralized P^N solved by consensus ADMM.

Area i's local problem is its part of P^N (:func:`pnsmpc.distributed.common.local_problem`)
in which its copies ``v_ij`` of the neighbours' predicted angles theta_j(1..N-1) are
decisions (the exogenous input ``w(1..N-1)``; ``w(0)`` is the neighbours' measured angles,
sent once per step), plus the ADMM penalty on its own angles and its copies. Consensus ADMM
with one global angle trajectory ``tbar_j`` per area, owned by area j, and scaled duals;
per iteration:

1. every area solves its local QP at the current targets (one verified solve; the penalty
   Hessian is constant, so one affine law usually answers);
2. area i sends ``v_ij + w_ij`` to neighbour j (N-1 floats); area j averages its own
   angles and the received copies into the new ``tbar_j`` and sends it back (N-1 floats);
3. duals ``w += copy - tbar``.

It stops when the primal residual ``max |copy - tbar|`` and the dual residual
``max |tbar - tbar_previous|`` (both in radians) meet their tolerances, or after
``max_iterations``; ``extras["stop"]`` says which. The stopping test is a max over the
areas' two local residuals (an all-reduce of two floats per area and iteration, counted in
``extras["reduction_floats"]``); the iterates travel only between neighbours, through the
mailbox. Warm start: the previous step's ``tbar`` and duals shifted by one sample. An area
without ties solves its own problem (its consensus is with itself).

Status: ``"optimal"`` only when both tolerances were met and every local solve of the step
was verified; otherwise ``"solver_failed"`` with ``extras["reason"]`` (``"max_iterations"``
or ``"local_qp_failed"``), and an area without a verified plan applies its equilibrium input
clipped to its bounds. A load whose equilibrium input ``u_i^O = dP_L_i`` lies outside an
area's bound makes P^N infeasible: status ``"infeasible_load"`` (checked locally by each
area), ``extras["reason"]`` naming the areas. ``u`` is always within bounds.

Terminal ingredients: ``zero`` (x_i(N) = x_i^O, exactly the centralized MPCzero) or ``diag``
(the block-diagonal S_i, K_i of a certified design, terminal cost ``|x_i(N)-x_i^O|^2_{S_i}``
and local terminal sets ``{d_i'S_i d_i <= c_i}`` with ``sum_i c_i`` at most the network's
level, the levels updated locally after each step; the argument that this keeps the
network's terminal set invariant is in ``docs/theory/admm.md``). Events:
:meth:`AdmmMpc.handle_event` (:mod:`pnsmpc.distributed.admm_events`).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from pnsmpc.distributed.common import (
    check_measurement,
    clipped_equilibrium,
    distributed_spec,
    dss_blocks,
    equilibrium_outside,
    local_problem,
    make_mailbox,
    shift,
    step_result,
)
from pnsmpc.distributed.mailbox import Mailbox
from pnsmpc.errors import ControllerConfigError
from pnsmpc.model.discretize import DiscreteModel
from pnsmpc.model.partitioned import AreaBlocks, PartitionedModel
from pnsmpc.mpc.condensed import build_condensed
from pnsmpc.mpc.socp import CondensedSolver
from pnsmpc.network.layout import STATES_PER_AREA, THETA
from pnsmpc.network.network import Network
from pnsmpc.settings import VERIFY_TOL

__all__ = ["AdmmArea", "AdmmMpc", "AdmmOptions", "area_terminal"]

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
    nx = STATES_PER_AREA
    if isinstance(design.S, dict):
        ids = network.area_ids
        return ([np.asarray(design.S[a], float) for a in ids],
                [np.asarray(design.K[a], float).reshape(nx) for a in ids], float(design.network_level))
    rows = [slice(nx * i, nx * (i + 1)) for i in range(network.n_areas)]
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
    terminal_synthesis : {"centralized", "distributed"}
        ``diag`` only: block-diagonal S, K from the whole network's LMI
        (:func:`pnsmpc.mpc.terminal.terminal_design`) or from the area-by-area synthesis
        :func:`pnsmpc.mpc.distributed_terminal.distributed_terminal`.
    relaxation : float
        Over-relaxation alpha in (0, 2) (Boyd et al. 2011, section 3.4.3): the averaging and
        dual steps use ``alpha * x + (1 - alpha) * tbar_previous``; 1 is plain ADMM.
    """

    rho: float = 1000.0
    eps_primal: float = 1e-5
    eps_dual: float = 1e-5
    max_iterations: int = 100
    tol: float = VERIFY_TOL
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

    Decisions ``y = (u_i(0..N-1), w(1..N-1))``, ``w(k)[r]`` the copy of neighbour r's
    theta(k); parameter ``p = (x_i(0), dP_L_i, theta_nbr(0), targets)``, the targets being
    ``tbar_i - w_own`` (N-1) then ``nbar_r - w_nb_r`` for each neighbour r (N-1 each).
    """

    def __init__(self, index: int, blocks: AreaBlocks, network: Network, options: AdmmOptions,
                 S: np.ndarray | None, K: np.ndarray | None, level: float) -> None:
        self.index, self.blocks, self.neighbours = index, blocks, blocks.neighbours
        self.relaxation = float(options.relaxation)
        N, d = network.mpc.N, len(blocks.neighbours)
        n1 = N - 1
        self.N, self.d, self.n1 = N, d, n1
        problem = local_problem(network, index, blocks.A_ii, blocks.B_i, blocks.L_i, blocks.theta_coupling(),
                                S, level)
        self.condensed = cq = build_condensed(problem, decide_w_from=1).with_parameters((1 + d) * n1)
        self._t0 = STATES_PER_AREA + 1 + d  # first target entry in p
        self._own_y, self._own_p = cq.predicted(range(1, N), [THETA])  # theta_i(k), k = 1..N-1
        copies = np.zeros((d * n1, cq.qp.nz))  # row r n1 + k - 1: the copy w(k)[r]
        for r in range(d):
            copies[r * n1 + np.arange(n1), N + np.arange(n1) * d + r] = 1.0
        Gp = np.vstack((self._own_p, np.zeros((d * n1, cq.qp.nth))))
        Gp[:, self._t0:] -= np.eye((1 + d) * n1)
        self.condensed = cq = cq.add_cost(np.vstack((self._own_y, copies)), Gp, weight=options.rho)
        self.solver = CondensedSolver(cq, tol=options.tol)
        self.S, self.K = S, K
        self.p = np.zeros(cq.qp.nth)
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
        self.p[:STATES_PER_AREA] = x_i
        self.p[STATES_PER_AREA] = load_i
        if self.tbar is None:
            self.tbar = np.full(self.n1, x_i[THETA])
        else:
            self.tbar = shift(self.tbar)
            self.w_own = shift(self.w_own)
            self.w_nb = shift(self.w_nb)
        self.ok = True
        return np.concatenate(([x_i[THETA]], self.tbar))

    def receive_first(self, r: int, payload: np.ndarray) -> None:
        self.p[STATES_PER_AREA + 1 + r] = payload[0]
        self.nbar[r] = payload[1:]

    def local_solve(self) -> None:
        """Step 1: the local QP at the current targets (verified), own angles and copies."""
        p, t0, n1 = self.p, self._t0, self.n1
        p[t0:t0 + n1] = self.tbar - self.w_own
        p[t0 + n1:] = (self.nbar - self.w_nb).ravel()
        sol = self.solver.solve(p, self.level)
        if not sol.found:
            self.ok = False
            return
        self.y = sol.z
        self.own = self._own_y @ self.y + self._own_p @ p
        self.copies = self.y[self.N:].reshape(n1, self.d).T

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

    def relabel(self, index: int, blocks: AreaBlocks) -> None:
        """Take the area's new position after an event (the same blocks, its neighbours renumbered)."""
        self.index, self.blocks, self.neighbours = index, blocks, blocks.neighbours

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
        return self.condensed.T @ self.y + self.condensed.Tth @ self.p

    def update_level(self, nbr_terminal_angles: np.ndarray) -> None:
        """``c_i <- c_i + |d_i+|^2_{S_i} - |d_i|^2_{S_i}``, ``d_i+`` the terminal state under the
        terminal law (``docs/theory/admm.md``); needs the neighbours' terminal angles."""
        d = self.terminal_state()
        b = self.blocks
        d_plus = (b.A_ii + np.outer(b.B_i, self.K)) @ d + b.theta_coupling() @ nbr_terminal_angles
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
        M = network.n_areas
        self.mailbox: Mailbox = make_mailbox(network)
        Ss, Ks, total = area_terminal(design, network) if design is not None else ([None] * M, [None] * M, 1.0)
        self.areas: list[AdmmArea] = [AdmmArea(i, b, network, self.options, Ss[i], Ks[i], total / M)
                                      for i, b in enumerate(dss_blocks(model, network).blocks)]
        self.reset()

    def reset(self) -> None:
        for area in self.areas:
            area.reset()
        self.mailbox.clear()

    def handle_event(self, event, network_after: Network) -> dict:
        """Local redesign on a ``plug_in`` / ``unplug`` (:mod:`pnsmpc.distributed.admm_events`).

        Only the areas whose local Dss model changes (the joining area and its neighbours; the
        leaving area's former neighbours) get a new local QP; with ``diag`` their terminal
        ingredients follow the synthesis (distributed: the plug-in check decides, an unplug
        redesigns only the neighbours whose local check fails). Every other area keeps its
        :class:`AdmmArea` object, warm start included; a rebuilt area keeps its own warm
        start and its duals towards the neighbours it still has, a joining area starts cold.
        The mailbox follows the new ties, and ``spec`` (model, S) describes what runs after
        the event. With ``diag`` the level budget is split again, ``c_i = network_level / M``
        for every area (as at the start).

        Returns
        -------
        dict
            ``accepted``, ``reason``, ``redesigned`` (ids of the areas whose local QP or
            terminal ingredients were recomputed), ``design_time`` [s, wall].
        """
        from pnsmpc.distributed import admm_events as ev

        start = time.perf_counter()
        before = self.network
        model, blocks = ev.dss_model(network_after)
        old = {before.area_ids[a.index]: a for a in self.areas}
        changed = ev.changed_areas({a: area.blocks for a, area in old.items()}, before, blocks, network_after)
        current = self.spec.terminal
        synthesis = "distributed" if current is not None and isinstance(current.S, dict) else "centralized"
        term = ev.terminal_after(current, synthesis, event.action, event.area, network_after, model)
        if event.action == "plug_in" and not term.accepted:
            reason = term.reason if term.reason.startswith("refused") else f"refused: {term.reason}"
            return {"accepted": False, "reason": reason, "redesigned": [],
                    "design_time": time.perf_counter() - start}
        rebuilt = sorted(set(changed) | set(term.redesigned), key=network_after.area_index)
        self._install(network_after, model, blocks, old, rebuilt, term)
        return {"accepted": term.accepted, "reason": self._event_reason(changed, term),
                "redesigned": sorted(rebuilt), "design_time": time.perf_counter() - start}

    def _install(self, after: Network, model: DiscreteModel, blocks: PartitionedModel, old: dict,
                 rebuilt: list, term) -> None:
        """The areas of ``after``: new objects for ``rebuilt``, the others kept (relabelled)."""
        before = self.network
        self.network, self.model = after, model
        M = after.n_areas
        if term.design is not None:
            Ss, Ks, total = area_terminal(term.design, after)
        else:
            Ss, Ks, total = [None] * M, [None] * M, 1.0
        areas = []
        for k, (a, b) in enumerate(zip(after.area_ids, blocks.blocks)):
            if a in rebuilt:
                area = AdmmArea(k, b, after, self.options, Ss[k], Ks[k], total / M)
                if a in old:
                    area.adopt_warm_start(old[a], [before.area_ids[j] for j in old[a].neighbours],
                                          [after.area_ids[j] for j in b.neighbours])
            else:
                area = old[a]
                area.relabel(k, b)
                if area.S is not None:
                    area.set_level(total / M)
            areas.append(area)
        self.areas = areas
        self.mailbox = make_mailbox(after)
        S = None if term.design is None else scipy.linalg.block_diag(*Ss)
        self.spec = dataclasses.replace(self.spec, model=model, S=S, terminal=term.design)

    @staticmethod
    def _event_reason(changed, term) -> str:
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
            nbar = np.array([box.receive(area.index, j) for j in area.neighbours]).reshape(area.d, area.n1)
            t = time.thread_time()
            rp, rd = area.update_duals(nbar)
            times[area.index] += time.thread_time() - t
            primal, dual = max(primal, rp), max(dual, rd)
        return primal, dual

    def _update_levels(self) -> None:
        box = self.mailbox
        for area in self.areas:
            theta_N = area.terminal_state()[THETA]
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
        u_max = self.network.u_max
        u = np.array([area.y[0] if (area.ok and area.y is not None) else clipped_equilibrium(load[area.index],
                                                                                              u_max[area.index])
                      for area in self.areas])
        if all(a.ok for a in self.areas) and self.areas[0].S is not None:
            self._update_levels()
        status = "optimal" if stop == "converged" else "solver_failed"
        extras = {"primal_residual": primal, "dual_residual": dual, "reduction_floats": 2 * M * it}
        if status != "optimal":
            extras["reason"] = stop
        outside = equilibrium_outside(load, u_max, self.network.area_ids)
        if outside:
            status, extras["reason"] = "infeasible_load", outside
        return step_result(np.clip(u, -u_max, u_max), status, t0, time.perf_counter(), "admm", iterations=it,
                           mailbox=self.mailbox, area_times=times, stop=stop, extras=extras)
