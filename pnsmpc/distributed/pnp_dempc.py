"""``pnp-dempc``: plug-and-play decentralized MPC (Riverso, Farina & Ferrari-Trecate, IEEE TAC 2013).

Each area i runs its own tube MPC on the Dss model ``x_i+ = A_ii x_i + b_i u_i + l_i dP_L_i +
sum_j A_ij x_j``, where the neighbours' coupling ``sum_j A_ij x_j`` (through their angles
only) is a bounded disturbance: ``|dtheta_j| <= theta_max_j`` is kept by area j's own
constraints. No message is exchanged on line; each area measures only its own state and load.

Local design (:mod:`pnsmpc.mpc.invariant`, from the area's own model and its neighbours'
``theta_max_j`` and tie coefficients only): a gain ``K_i`` that passes the local test, the
exact tightening ``sigma_x(k)``, ``sigma_v(k)`` of the ``dtheta`` and input bounds along the
horizon, a polytopic robust terminal set ``X_f,i`` and the terminal cost ``P_i``. The local
problem is the area's part of P^N (:class:`~pnsmpc.mpc.problem.MpcProblem`, no exogenous
input) with these tightened bounds, terminal set and terminal cost::

    min  sum_{k<N} |x(k)-x^O|^2_Q_i + R_i (u(k)-u^O)^2 + |x(N)-x^O|^2_P_i
    s.t. |dtheta(k)| <= theta_max_i - sigma_x(k)  (1 <= k < N),   |u(k)| <= u_max_i - sigma_v(k)  (k < N),
         x(N) - x^O in X_f,i

Guarantee (for the prediction model Dss, under constant loads, from a feasible state, the
argument in ``docs/theory/tube_mpc.md``): every local problem stays feasible and every area
keeps ``|dtheta_i| <= theta_max_i`` and ``|u_i| <= u_max_i`` whatever its neighbours do
within their bounds; the decentralized linear law ``u = u^O + K (x - x^O)`` is stable by the
l-inf small-gain bound of the local test. Asymptotic stability of the MPC loop itself is not
certified, nor is anything for the continuous plant. A step whose local problem has no
verified optimum (e.g. after a load step) is reported (``infeasible`` / ``solver_failed``)
and the area applies its local linear law clipped to the bounds.

Events (:meth:`PnpDempc.handle_event`): on the plug-in of area i, area i and its neighbours
design (the plug-in test); if one of them fails the plug-in is refused and nothing changes.
On an unplug, the areas whose local model changed (the leaving area's neighbours, whose
``A_jj`` loses the tie term) run the local check with their current gain first and
redesign the gain only if it fails. Areas whose local data did not change keep everything.
An area without ties has no disturbance: no tightening.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from pnsmpc.control.protocol import ControllerSpec, ControlStep
from pnsmpc.distributed.common import dss_blocks, equilibrium_outside, local_problem
from pnsmpc.errors import ControllerConfigError, DesignError
from pnsmpc.model.continuous import continuous_model
from pnsmpc.model.discretize import DiscreteModel, discretize
from pnsmpc.model.partitioned import PartitionedModel
from pnsmpc.mpc.condensed import build_condensed
from pnsmpc.mpc.invariant import LocalDesign, design_local, local_check
from pnsmpc.mpc.socp import CondensedSolver
from pnsmpc.network.layout import PM, PV, STATES_PER_AREA, THETA
from pnsmpc.network.network import Network

__all__ = ["GUARANTEE", "LocalData", "LocalTubeMpc", "PnpDempc", "PnpOptions", "local_data"]

GUARANTEE = ("recursive feasibility and |dtheta_i| <= theta_max_i, |u_i| <= u_max_i for the Dss model under "
             "constant loads (tube: neighbours' coupling bounded by their theta_max); decentralized linear "
             "law stable by l-inf small gain; MPC asymptotic stability not certified")


@dataclass(frozen=True)
class PnpOptions:
    """Options of :class:`PnpDempc`.

    Attributes
    ----------
    rho : float
        The local test needs both tightening gains ``<= rho`` (0 < rho < 1).
    scales : tuple of float
        Factors of the ``dtheta`` weight tried for the local LQR gain.
    solver : str
        QP plugin of the local problems (``"auto"``: DAQP).
    """

    rho: float = 0.95
    scales: tuple[float, ...] = (1.0, 3.0, 10.0, 30.0, 100.0)
    solver: str = "auto"

    def __post_init__(self) -> None:
        if not 0.0 < self.rho < 1.0:
            raise ControllerConfigError(f"options.rho: expected 0 < rho < 1, found {self.rho!r}")
        if not self.scales or any(not s > 0 for s in self.scales):
            raise ControllerConfigError(f"options.scales: expected positive factors, found {list(self.scales)}")


@dataclass(frozen=True)
class LocalData:
    """What area i's design and local problem use: own Dss blocks, neighbours' coupling, own bounds."""

    A: np.ndarray
    b: np.ndarray
    l: np.ndarray
    G: np.ndarray  # columns a_ij * theta_max_j
    theta_max: float
    u_max: float
    margin: float  # largest |dP_L_i| of the run: the input bound of the design is u_max - margin

    def same_as(self, other: LocalData | None) -> bool:
        return other is not None and all(np.array_equal(getattr(self, f.name), getattr(other, f.name))
                                         for f in dataclasses.fields(self))


def local_data(network: Network, blocks: PartitionedModel, area_id: int) -> LocalData:
    """Area ``area_id``'s Dss blocks (``blocks``: :func:`pnsmpc.distributed.common.dss_blocks`
    of the network's model) and its neighbours' coupling columns scaled by their ``theta_max``."""
    i = network.area_index(area_id)
    b = blocks.blocks[i]
    G = b.theta_coupling() * network.theta_max[list(b.neighbours)]
    margin = float(np.abs(network.load_profile()[:, i]).max(initial=0.0))
    return LocalData(A=b.A_ii.copy(), b=b.B_i[:, 0].copy(), l=b.L_i[:, 0].copy(), G=G,
                     theta_max=float(network.theta_max[i]), u_max=float(network.u_max[i]), margin=margin)


class LocalTubeMpc:
    """Area i's local problem (module docstring), solved and verified in ``theta = (x_i, dP_L_i)``."""

    def __init__(self, network: Network, i: int, data: LocalData, design: LocalDesign, solver: str = "auto") -> None:
        self.data, self.design = data, design
        N = network.mpc.N
        x_tightening = np.zeros((N - 1, STATES_PER_AREA))
        x_tightening[:, THETA] = design.sigma_x[1:N]
        problem = dataclasses.replace(local_problem(network, i, data.A, data.b, data.l, None),
                                      terminal="polytope", S=design.P, Hf=np.vstack((design.Hf, -design.Hf)),
                                      hf=np.concatenate((design.hf, design.hf)), x_tightening=x_tightening,
                                      u_tightening=design.sigma_v[:N, None])
        self.solver = CondensedSolver(build_condensed(problem), solver)

    def control(self, x: np.ndarray, load: float) -> tuple[float, str, str, dict]:
        """``(u_i, status, path, extras)`` at the measured state and load of the area."""
        x = np.asarray(x, dtype=float)
        sol = self.solver.solve(np.append(x, load))
        u_max = self.data.u_max
        if sol.found:
            return float(np.clip(sol.z[0], -u_max, u_max)), "optimal", sol.path, {"kkt": sol.kkt}
        z0 = x.copy()
        z0[[PM, PV]] -= load
        u = float(np.clip(load + self.design.K.ravel() @ z0, -u_max, u_max))
        return u, sol.status, "local_gain_clipped", {"reason": sol.extras.get("detail", "")}


def _design(data: LocalData, network: Network, opts: PnpOptions, K: np.ndarray | None = None) -> LocalDesign:
    """The local test with gain ``K`` (the local check) or, when None, the gain search."""
    s = network.mpc
    common = {"Q": np.diag(s.Q), "R": float(s.R), "x_index": THETA, "x_max": data.theta_max,
              "v_max": data.u_max - data.margin, "N": int(s.N), "rho": opts.rho}
    if K is not None:
        return local_check(data.A, data.b, data.G, K, **common)
    return design_local(data.A, data.b, data.G, scales=opts.scales, **common)


class PnpDempc:
    """Plug-and-play decentralized MPC (module docstring); ``step(x, load) -> ControlStep``.

    Parameters
    ----------
    network : Network
        A fixed network (no events): the areas in and the ties among them.
    model : DiscreteModel
        Its Dss model.
    options : PnpOptions, optional

    Attributes
    ----------
    spec : ControllerSpec
        ``mpc = "diag"`` (the terminal ingredients are always the local ones); its
        ``terminal`` is the dict of local designs by area id, ``design_time`` their time.

    Raises
    ------
    ControllerConfigError
        If the model is not Dss.
    ModelError
        If the model does not have the Dss structure of the network
        (:func:`pnsmpc.distributed.common.dss_blocks`).
    DesignError
        If an area fails the local test (the message names the area and the conditions).
    """

    def __init__(self, network: Network, model: DiscreteModel, options: PnpOptions | None = None) -> None:
        if getattr(model, "scheme", None) != "Dss":
            raise ControllerConfigError(f"discretization: pnp-dempc predicts with the Dss model, found "
                                        f"{getattr(model, 'scheme', None)!r}")
        self.opts = options or PnpOptions()
        self.local: dict[int, LocalTubeMpc] = {}
        start = time.perf_counter()
        blocks = dss_blocks(model, network)
        for a in network.area_ids:
            self.local[a] = self._make(network, blocks, a, None)
        self._install(network, model, time.perf_counter() - start)

    def _make(self, network: Network, blocks: PartitionedModel, area_id: int, K: np.ndarray | None) -> LocalTubeMpc:
        data = local_data(network, blocks, area_id)
        try:
            design = _design(data, network, self.opts, K)
        except DesignError as exc:
            raise DesignError(None, f"area {area_id}: {exc.detail}") from exc
        return LocalTubeMpc(network, network.area_index(area_id), data, design, self.opts.solver)

    def _install(self, network: Network, model: DiscreteModel, design_time: float) -> None:
        self.network, self.model = network, model
        s = network.mpc
        S = sla.block_diag(*(self.local[a].design.P for a in network.area_ids))
        self.spec = ControllerSpec(kind="pnp-dempc", mpc="diag", model=model, N=int(s.N),
                                   Q=tuple(float(q) for q in s.Q), R=float(s.R), S=S, guarantee=GUARANTEE,
                                   design_scope="neighbours", terminal=self.designs, design_time=design_time)

    @property
    def designs(self) -> dict[int, LocalDesign]:
        """The local design of each area in, by id."""
        return {a: c.design for a, c in self.local.items()}

    def reset(self) -> None:
        for c in self.local.values():
            c.solver.reset()

    def step(self, x: np.ndarray, load: np.ndarray) -> ControlStep:
        """Every area's local problem at its own state and load (no communication)."""
        t0 = time.perf_counter()
        ids = self.network.area_ids
        x = np.asarray(x, dtype=float).reshape(len(ids), STATES_PER_AREA)
        load = np.asarray(load, dtype=float).ravel()
        u, times, statuses, paths, details = np.zeros(len(ids)), np.zeros(len(ids)), {}, [], {}
        for k, a in enumerate(ids):
            start = time.perf_counter()
            u[k], statuses[a], path, details[a] = self.local[a].control(x[k], float(load[k]))
            times[k] = time.perf_counter() - start
            paths.append(path)
        bad = [a for a in ids if statuses[a] != "optimal"]
        status = statuses[bad[0]] if bad else "optimal"
        outside = equilibrium_outside(load, self.network.u_max, ids)  # each area checks its own load
        path = "local_gain_clipped" if bad else ("qp" if "qp" in paths else "active_set_map")
        zeros = np.zeros(len(ids), dtype=int)
        extras = {"iterations": 1, "rounds": 0, "messages": zeros, "floats": zeros.copy(), "area_times": times,
                  "stop": "local", "area_status": statuses, "not_optimal": bad,
                  "kkt": max((d.get("kkt", 0.0) for d in details.values()), default=0.0)}
        if outside:
            status, extras["reason"] = "infeasible_load", outside
        return ControlStep(u=u, status=status, solve_time=time.perf_counter() - t0, path=path, extras=extras)

    def handle_event(self, event, network_after: Network) -> dict:
        """Redesign the areas whose local data change; the plug-in test decides a plug-in.

        Parameters
        ----------
        event : pnsmpc.network.events.Event
        network_after : Network
            The fixed network after the event.

        Returns
        -------
        dict
            ``accepted``, ``reason``, ``redesigned`` (ids of the areas whose local ingredients
            were recomputed), ``design_time`` (wall time of the model update and the local
            designs, run one after the other here; each uses its own and its neighbours' data).
        """
        start = time.perf_counter()
        model = discretize(continuous_model(network_after), "Dss", network_after.Ts)
        blocks = dss_blocks(model, network_after)
        changed = [a for a in network_after.area_ids if not local_data(network_after, blocks, a).same_as(
            self.local[a].data if a in self.local else None)]
        new, notes = {}, []
        for a in changed:
            try:
                new[a] = self._redesign(network_after, blocks, a, event.action, notes)
            except DesignError as exc:
                if event.action == "plug_in":
                    return {"accepted": False, "reason": f"plug-in test failed: {exc}", "redesigned": [],
                            "design_time": time.perf_counter() - start}
                notes.append(f"{exc} (its old design is kept, without guarantee)")
        accepted = all(a in new for a in changed)
        for a in [a for a in self.local if a not in network_after.area_ids]:
            del self.local[a]
        self.local.update(new)
        self._install(network_after, model, self.spec.design_time)
        return {"accepted": accepted, "reason": "; ".join(notes) or "no area's local data changed",
                "redesigned": sorted(new), "design_time": time.perf_counter() - start}

    def _redesign(self, network: Network, blocks: PartitionedModel, a: int, action: str,
                  notes: list) -> LocalTubeMpc:
        if action == "unplug" and a in self.local:
            try:
                out = self._make(network, blocks, a, self.local[a].design.K)
                notes.append(f"area {a}: local check passed with its current gain (tube and terminal set recomputed)")
                return out
            except DesignError as exc:
                notes.append(f"{exc}: gain redesigned")
        out = self._make(network, blocks, a, None)
        notes.append(f"area {a}: designed (dtheta weight x{out.design.weight_scale:g}, tightening gains "
                     f"{out.design.gain_x:.3f} / {out.design.gain_v:.3f})")
        return out
