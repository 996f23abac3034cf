"""``pnp-dempc``: plug-and-play decentralized MPC (Riverso, Farina & Ferrari-Trecate, IEEE TAC 2013).

Each area i runs its own tube MPC on the Dss model ``x_i+ = A_ii x_i + b_i u_i + l_i dP_L_i +
sum_j A_ij x_j``, where the neighbours' coupling ``sum_j A_ij x_j`` (through their angles
only) is a bounded disturbance: ``|dtheta_j| <= theta_max_j`` is kept by area j's own
constraints. No message is exchanged on line; each area measures only its own state and load.

Local design (:mod:`pnsmpc.mpc.invariant`, from the area's own model and its neighbours'
``theta_max_j`` and tie coefficients only): an LQR gain ``K_i`` (the ``dtheta`` weight scaled
until the local test passes), the exact zonotope tightening of the ``dtheta`` and input bounds
along the horizon, a polytopic robust terminal set and the terminal cost ``P_i`` (local
Lyapunov equation). Local problem, in deviations ``z = x_i - x_i^O(dP_L_i)``,
``v = u_i - dP_L_i``, with the decisions ``c(k)`` and ``v(k) = K_i z(k) + c(k)``::

    min  sum_{k<N} z(k)'Q_i z(k) + R_i v(k)^2 + z(N)'P_i z(N)
    s.t. z(0) = measured, z(k+1) = F_i z(k) + b_i c(k),
         |dtheta(k)| <= theta_max_i - sigma_x(k)                      (1 <= k < N)
         -u_max_i - dP_L_i + sigma_v(k) <= v(k) <= u_max_i - dP_L_i - sigma_v(k)   (k < N)
         z(N) in X_f,i

Guarantee (for the prediction model Dss, under constant loads, from a feasible state):
every local problem stays feasible and every area keeps ``|dtheta_i| <= theta_max_i`` and
``|u_i| <= u_max_i`` whatever its neighbours do within their bounds; the decentralized
linear law ``u = u^O + K (x - x^O)`` is stable by the l-inf small-gain bound of the local
test. Asymptotic stability of the MPC loop itself is not certified, nor is anything for
the continuous plant (a model mismatch, as for every Dss controller). Load steps can make
a local problem infeasible: the step is reported (``infeasible`` / ``solver_failed``) and
the area applies its local linear law clipped to the bounds.

Events (:meth:`PnpDempc.handle_event`): on the plug-in of area i, area i and its neighbours
design (the plug-in test); if one of them fails the plug-in is refused and nothing changes.
On an unplug, the areas whose local model changed (the leaving area's neighbours, whose
``A_jj`` loses the tie term) run the local check with their current gain first and
redesign the gain only if it fails. Areas whose local data did not change keep everything.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from pnsmpc.control.protocol import ControllerSpec, ControlStep
from pnsmpc.distributed.common import equilibrium_outside
from pnsmpc.errors import ControllerConfigError, DesignError
from pnsmpc.model.continuous import continuous_model
from pnsmpc.model.discretize import DiscreteModel, discretize
from pnsmpc.mpc.invariant import LocalDesign, design_local, local_check
from pnsmpc.network.layout import STATES_PER_AREA, THETA
from pnsmpc.network.network import Network
from pnsmpc.qp.parametric import ParametricQp
from pnsmpc.qp.verified import VerifiedQpSolver

__all__ = ["GUARANTEE", "PnpDempc", "PnpOptions", "local_data"]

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
    """What area i's design uses: own model, neighbours' coupling columns and bounds, own bounds."""

    A: np.ndarray
    b: np.ndarray
    G: np.ndarray  # columns a_ij * theta_max_j
    theta_max: float
    u_max: float
    margin: float  # largest |dP_L_i| of the run: the input bound of the design is u_max - margin

    def same_as(self, other: LocalData | None) -> bool:
        return other is not None and all(np.array_equal(getattr(self, k), getattr(other, k))
                                         for k in ("A", "b", "G", "theta_max", "u_max", "margin"))


def local_data(network: Network, model: DiscreteModel, area_id: int) -> LocalData:
    """Area ``area_id``'s block of the Dss model and its neighbours' coupling (theta columns only).

    Raises
    ------
    ControllerConfigError
        If the model couples the area through anything but its neighbours' angles (not Dss).
    """
    i = network.area_index(area_id)
    s = STATES_PER_AREA
    rows = slice(s * i, s * (i + 1))
    coupling = model.A[rows].copy()
    coupling[:, rows] = 0.0
    nbrs = [j for j, _ in network.neighbours(i)]
    cols = [s * j + THETA for j in nbrs]
    rest = coupling.copy()
    rest[:, cols] = 0.0
    B_rest = np.delete(model.B[rows], i, axis=1)
    if np.abs(rest).max(initial=0.0) > 0 or np.abs(B_rest).max(initial=0.0) > 0:
        raise ControllerConfigError(f"pnp-dempc: area {area_id} is coupled through more than its neighbours' "
                                    f"angles in the {model.scheme} model (expected the Dss model)")
    G = coupling[:, cols] * network.theta_max[nbrs] if nbrs else np.zeros((s, 0))
    margin = float(np.abs(network.load_profile()[:, i]).max(initial=0.0))
    return LocalData(A=model.A[rows, rows].copy(), b=model.B[rows, i].copy(), G=G,
                     theta_max=float(network.theta_max[i]), u_max=float(network.u_max[i]), margin=margin)


class LocalTubeMpc:
    """Area i's local problem (module docstring) as a verified parametric QP in ``theta = (z(0), dP_L_i)``."""

    def __init__(self, data: LocalData, design: LocalDesign, Q: np.ndarray, R: float, N: int,
                 solver: str = "auto") -> None:
        self.data, self.design, self.N = data, design, N
        n = data.A.shape[0]
        F = data.A + np.outer(data.b, design.K)
        Phi = [np.linalg.matrix_power(F, k) for k in range(N + 1)]
        Gam = np.zeros((N + 1, n, N))
        for k in range(1, N + 1):
            Gam[k] = F @ Gam[k - 1]
            Gam[k][:, k - 1] += data.b
        K = design.K.ravel()
        Vz = np.array([K @ Phi[k] for k in range(N)])  # v(k) = Vz z0 + Vc c
        Vc = np.array([K @ Gam[k] for k in range(N)]) + np.eye(N)
        Zz, Zc = np.vstack(Phi), np.vstack(Gam)
        Qbar = sla.block_diag(*([Q] * N), design.P)
        H = 2.0 * (Zc.T @ Qbar @ Zc + R * Vc.T @ Vc)
        Fz = 2.0 * (Zc.T @ Qbar @ Zz + R * Vc.T @ Vz)
        self._build(0.5 * (H + H.T), np.hstack((Fz, np.zeros((N, 1)))), Phi, Gam, Vz, Vc, solver)

    def _build(self, H, F, Phi, Gam, Vz, Vc, solver) -> None:
        d, des, N = self.data, self.design, self.N
        rows, rhs0, rhs_th = [], [], []

        def add(a_c, a_z, a_d, bound):  # a_c c + a_z z0 + a_d d <= bound  ->  a_c c <= bound - a_z z0 - a_d d
            rows.append(a_c)
            rhs0.append(bound)
            rhs_th.append(np.append(-a_z, -a_d))

        for k in range(1, N):
            for sign in (1.0, -1.0):
                add(sign * Gam[k][THETA], sign * Phi[k][THETA], 0.0, d.theta_max - des.sigma_x[k])
        for k in range(N):
            add(Vc[k], Vz[k], 1.0, d.u_max - des.sigma_v[k])
            add(-Vc[k], -Vz[k], -1.0, d.u_max - des.sigma_v[k])
        for h_row, h in zip(des.Hf, des.hf):
            for sign in (1.0, -1.0):
                add(sign * h_row @ Gam[N], sign * h_row @ Phi[N], 0.0, h)
        qp = ParametricQp.from_one_sided(H, F, np.array(rows), np.array(rhs0), np.array(rhs_th))
        self.solver = VerifiedQpSolver(qp, solver)
        self.n_rows = len(rows)

    def control(self, x: np.ndarray, load: float) -> tuple[float, str, str, dict]:
        """``(u_i, status, path, extras)`` at the measured state and load of the area."""
        z0 = np.asarray(x, dtype=float) - np.array([0.0, 0.0, load, load])
        sol = self.solver.solve(np.append(z0, load))
        K = self.design.K.ravel()
        if sol.found:
            v = float(K @ z0 + sol.z[0])
            return float(np.clip(load + v, -self.data.u_max, self.data.u_max)), "optimal", sol.path, {"kkt": sol.kkt}
        u = float(np.clip(load + K @ z0, -self.data.u_max, self.data.u_max))
        return u, sol.status, "local_gain_clipped", {"reason": sol.extras.get("solver_status", "")}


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
        for a in network.area_ids:
            self.local[a] = self._make(network, model, a, None)
        self._install(network, model, time.perf_counter() - start)

    def _make(self, network: Network, model: DiscreteModel, area_id: int, K: np.ndarray | None) -> LocalTubeMpc:
        data = local_data(network, model, area_id)
        try:
            design = _design(data, network, self.opts, K)
        except DesignError as exc:
            raise DesignError(None, f"area {area_id}: {exc.detail}") from exc
        s = network.mpc
        return LocalTubeMpc(data, design, np.diag(s.Q), float(s.R), int(s.N), self.opts.solver)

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
        changed = [a for a in network_after.area_ids
                   if not local_data(network_after, model, a).same_as(self.local[a].data if a in self.local else None)]
        new, notes = {}, []
        for a in changed:
            try:
                new[a] = self._redesign(network_after, model, a, event.action, notes)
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

    def _redesign(self, network: Network, model: DiscreteModel, a: int, action: str, notes: list) -> LocalTubeMpc:
        if action == "unplug" and a in self.local:
            try:
                out = self._make(network, model, a, self.local[a].design.K)
                notes.append(f"area {a}: local check passed with its current gain (tube and terminal set recomputed)")
                return out
            except DesignError as exc:
                notes.append(f"{exc}: gain redesigned")
        out = self._make(network, model, a, None)
        notes.append(f"area {a}: designed (dtheta weight x{out.design.weight_scale:g}, tightening gains "
                     f"{out.design.gain_x:.3f} / {out.design.gain_v:.3f})")
        return out
