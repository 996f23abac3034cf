"""Distributed terminal ingredients of a power network (block-diagonal S, local gains), via :mod:`lmi`.

Glue between a :class:`~pnsmpc.network.network.Network` and :mod:`lmi.distributed`: each
area is one subsystem with its own ``Dss`` blocks (``A_ii``, ``B_i`` and the angle columns
of its ``A_ij``: :attr:`pnsmpc.model.discretize.DiscreteModel.partition`, computed area by
area, O(M + E) work and memory, so M = 1000 is fine), ``Q_i``, ``R_i``, the bound
``|dtheta_i| <= theta_max_i`` and ``|K_i x_i| <= u_max_i - input_margin_i``. The coupling
output of an area is its angle.

A distributed MPC with block-diagonal terminal ingredients (``--mpc diag``) calls
:func:`distributed_terminal` and uses, per area id ``i``, ``S[i]`` (4 x 4), ``K[i]`` and the
network level ``network_level``: the terminal set is
``{x : sum_i x_i' S_i x_i <= network_level}``, imposed as ``x_i(N)' S_i x_i(N) <= c_i``
with local levels ``c_i >= 0``, ``sum_i c_i <= network_level`` (see :mod:`lmi.distributed`
for why this set, and not the product of the local ellipsoids ``levels[i]``, is
invariant). ``certificate.passed`` is the global check. On events, :func:`plug_in` and
:func:`unplug` redesign only the areas that must.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from lmi import LmiError
from lmi.distributed import (
    DistributedDesign,
    GlobalCertificate,
    PlugInDecision,
    Subsystem,
    check_plug_in,
    check_unplug,
    design_distributed,
)
from pnsmpc.errors import DesignError
from pnsmpc.model.continuous import continuous_model
from pnsmpc.model.discretize import discretize
from pnsmpc.network.layout import STATES_PER_AREA, THETA
from pnsmpc.network.network import Network

__all__ = ["DistributedTerminal", "area_subsystems", "distributed_terminal", "plug_in", "unplug"]


@dataclass
class DistributedTerminal:
    """What a distributed MPC needs, keyed by area id.

    Attributes
    ----------
    S : dict of int to ndarray (4, 4)
    K : dict of int to ndarray (1, 4)
        Local terminal gains u_i = K_i x_i (relative to the equilibrium).
    levels : dict of int to float
        Largest level of {x_i'S_ix_i <= c} inside area i's own constraints.
    network_level : float
        Level of the invariant terminal set {sum_i x_i'S_ix_i <= network_level}.
    certificate : lmi.distributed.GlobalCertificate
    design : lmi.distributed.DistributedDesign
        The full design (tie matrices, per-area times), for :func:`plug_in` / :func:`unplug`.
    """

    S: dict
    K: dict
    levels: dict
    network_level: float
    certificate: GlobalCertificate
    design: DistributedDesign


def _margins(network: Network, input_margin) -> np.ndarray:
    M = network.n_areas
    if input_margin is None:
        return np.zeros(M)
    if isinstance(input_margin, Mapping):
        missing = [a for a in network.area_ids if a not in input_margin]
        if missing:
            raise DesignError(None, f"input_margin has no entry for area(s) {missing}")
        return np.array([float(input_margin[a]) for a in network.area_ids])
    margin = np.asarray(input_margin, dtype=float).reshape(-1)
    if margin.shape != (M,):
        raise DesignError(None, f"input_margin has shape {margin.shape} but should be ({M},)")
    return margin


def area_subsystems(network: Network, input_margin: np.ndarray | Mapping | None = None,
                    Ts: float | None = None) -> dict[int, Subsystem]:
    """The generic subsystems of :mod:`lmi.distributed`, one per area id (Dss, angle coupling).

    Parameters
    ----------
    network : Network
    input_margin : ndarray (M,) in area order, or mapping area id -> float, optional
        Subtracted from ``u_max`` (room for the equilibrium input, e.g. max |dP_L|). Across
        events pass the same mapping for every network (e.g. each area's largest load over
        the whole run), so that the areas that do not redesign keep identical data.
    Ts : float, optional
        Sampling time (default ``network.Ts``).
    """
    margin = _margins(network, input_margin)
    Q, R = np.diag(network.mpc.Q), np.array([[network.mpc.R]])
    H = np.zeros((1, STATES_PER_AREA))
    H[0, THETA] = 1.0
    blocks = discretize(continuous_model(network), "Dss", network.Ts if Ts is None else Ts).partition
    subs = {}
    for i, (area, b) in enumerate(zip(network.areas, blocks.blocks)):
        coupling = {network.area_ids[j]: Aij[:, THETA:THETA + 1] for j, Aij in b.A_ij.items()}
        xb = np.full(STATES_PER_AREA, np.inf)
        xb[THETA] = area.theta_max
        ub = area.u_max - margin[i]
        if not ub > 0:
            raise DesignError(None, f"area {area.id}: u_max - input_margin = {ub:.3g} must be > 0")
        subs[area.id] = Subsystem(b.A_ii, b.B_i, Q, R, H, coupling, xb, np.array([ub]))
    return subs


def _result(design: DistributedDesign) -> DistributedTerminal:
    return DistributedTerminal(S=dict(design.S), K=dict(design.K), levels=dict(design.levels),
                               network_level=design.network_level, certificate=design.certificate,
                               design=design)


def distributed_terminal(network: Network, input_margin: np.ndarray | None = None, *,
                         max_iterations: int = 150) -> DistributedTerminal:
    """Design and certify the block-diagonal terminal ingredients of a network, area by area.

    Raises
    ------
    DesignError
        The design failed; the message names the area id(s) (from :mod:`lmi`'s error).
    """
    try:
        design = design_distributed(area_subsystems(network, input_margin), max_iterations=max_iterations)
    except LmiError as exc:
        raise DesignError(None, f"network {network.name!r}: distributed terminal design failed: {exc}") from exc
    return _result(design)


def plug_in(current: DistributedTerminal, network_after: Network, area_id: int,
            input_margin: np.ndarray | None = None, min_level: float = 0.0) -> tuple[PlugInDecision, DistributedTerminal]:
    """Area ``area_id`` joins ``network_after``: redesign it and its neighbours, or refuse.

    Returns the decision (``accepted``, ``reason``, ``redesigned`` area ids,
    ``design_time``) and the terminal ingredients in force afterwards (``current`` when
    refused).
    """
    subs = area_subsystems(network_after, input_margin)
    decision = check_plug_in(current.design, subs, area_id, min_level=min_level)
    return decision, (_result(decision.design) if decision.accepted else current)


def unplug(current: DistributedTerminal, network_after: Network, area_id: int,
           input_margin: np.ndarray | None = None) -> tuple[PlugInDecision, DistributedTerminal]:
    """Area ``area_id`` leaves: its former neighbours redesign only if their local check fails."""
    subs = area_subsystems(network_after, input_margin)
    decision = check_unplug(current.design, subs, area_id)
    return decision, (_result(decision.design) if decision.accepted else current)
