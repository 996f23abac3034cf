"""Plug-and-play of the consensus-ADMM controller: what changes on a ``plug_in`` / ``unplug``.

Used by :meth:`pnsmpc.distributed.admm.AdmmMpc.handle_event`. With ``Dss`` an area's
blocks (``A_ii``, ``b_i``, ``l_i`` and its neighbours' angle columns) depend only on its
own parameters and on its ties, so an event changes the local model of:

* ``plug_in`` of area i: area i and its neighbours in the new network;
* ``unplug`` of area i: its former neighbours (their ``A_jj`` loses the tie term).

:func:`changed_areas` names them; :func:`local_blocks` computes one area's blocks from its
own and its neighbours' data (:func:`pnsmpc.mpc.distributed_terminal.area_dss_blocks`, the
zero-order hold of that area alone); the other areas keep their blocks, relabelled to
their new positions (:func:`relabel`). :func:`dss_model` assembles the new network's
``Dss`` model from the blocks (for the controller's spec): nothing is re-discretized
beyond the changed areas. :func:`terminal_after` updates the terminal ingredients:

* ``zero``: none (x_i(N) = x_i^O is separable);
* ``diag`` with the distributed synthesis: :func:`pnsmpc.mpc.distributed_terminal.plug_in`
  (the joining area and its neighbours redesign; the plug-in check decides) or
  :func:`~pnsmpc.mpc.distributed_terminal.unplug` (former neighbours redesign only if
  their local check fails);
* ``diag`` with the centralized synthesis: the whole network's block-diagonal LMI again
  (every area redesigns; the event record says so).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from lmi import LmiError
from pnsmpc.distributed.partition import AreaBlocks
from pnsmpc.errors import ModelError, PnsmpcError
from pnsmpc.model.discretize import DiscreteModel
from pnsmpc.model.partitioned import AreaBlocks as ModelBlocks
from pnsmpc.model.partitioned import PartitionedModel
from pnsmpc.network.layout import STATES_PER_AREA, THETA
from pnsmpc.network.network import Network

__all__ = ["TerminalUpdate", "changed_areas", "dss_model", "input_margins", "local_blocks", "relabel",
           "terminal_after"]


@dataclass
class TerminalUpdate:
    """Terminal ingredients after an event.

    Attributes
    ----------
    accepted : bool
        False: a plug-in refused, or the remaining network not re-certified after an unplug.
    reason : str
    redesigned : tuple of int
        Ids of the areas whose ``S_i``, ``K_i`` were recomputed.
    design : object or None
        ``DistributedTerminal`` or ``lmi.TerminalDesign`` in force afterwards (None: zero).
    """

    accepted: bool
    reason: str
    redesigned: tuple[int, ...]
    design: object | None


def changed_areas(action: str, area_id: int, before: Network, after: Network) -> tuple[int, ...]:
    """Ids (in ``after``'s order) of the areas whose local Dss model the event changes."""
    if action == "plug_in":
        i = after.area_index(area_id)
        ids = {area_id} | {after.area_ids[j] for j, _ in after.neighbours(i)}
    else:
        i = before.area_index(area_id)
        ids = {before.area_ids[j] for j, _ in before.neighbours(i)}
    return tuple(a for a in after.area_ids if a in ids)


def local_blocks(network: Network, area_id: int) -> AreaBlocks:
    """Area ``area_id``'s Dss blocks in ``network``, from its own and its neighbours' data only."""
    from pnsmpc.mpc.distributed_terminal import area_dss_blocks

    i = network.area_index(area_id)
    A, b, l, a = area_dss_blocks(network, i)
    order = [j for j, _ in network.neighbours(i)]
    nbrs = tuple(sorted(order))
    a = a[:, [order.index(j) for j in nbrs]] if nbrs else np.zeros((STATES_PER_AREA, 0))
    return AreaBlocks(index=i, A=A, b=b.ravel().copy(), l=l.ravel().copy(), neighbours=nbrs, a=a)


def relabel(blocks: AreaBlocks, before: Network, after: Network) -> AreaBlocks:
    """The same blocks at the area's position in ``after`` (its neighbours must be unchanged).

    Raises
    ------
    ModelError
        If the area's neighbours in ``after`` differ from those of the blocks.
    """
    area_id = before.area_ids[blocks.index]
    i = after.area_index(area_id)
    nbrs = tuple(after.area_index(before.area_ids[j]) for j in blocks.neighbours)
    expected = tuple(sorted(j for j, _ in after.neighbours(i)))
    if nbrs != expected:
        raise ModelError(f"area {area_id}: its neighbours changed ({[after.area_ids[j] for j in expected]} "
                             f"after the event), so its local model must be rebuilt, not kept")
    return dataclasses.replace(blocks, index=i, neighbours=nbrs)


def dss_model(blocks: list[AreaBlocks], network: Network) -> DiscreteModel:
    """The network's Dss model assembled from the areas' blocks (in state order)."""
    out = []
    for b in blocks:
        coupling = {}
        for r, j in enumerate(b.neighbours):
            Aij = np.zeros((STATES_PER_AREA, STATES_PER_AREA))
            Aij[:, THETA] = b.a[:, r]
            coupling[j] = Aij
        out.append(ModelBlocks(network.area_ids[b.index], b.A, b.b.reshape(-1, 1), b.l.reshape(-1, 1), coupling))
    return DiscreteModel(Ts=network.Ts, scheme="Dss", partition=PartitionedModel(tuple(out), "Dss", network.Ts))


def input_margins(network: Network) -> dict[int, float]:
    """Each area's largest |dP_L| over the run, by id (the same for an area in every sub-network)."""
    peak = np.abs(network.load_profile()).max(axis=0, initial=0.0)
    return {a: float(peak[k]) for k, a in enumerate(network.area_ids)}


def terminal_after(current, synthesis: str, action: str, area_id: int, after: Network,
                   model_after: DiscreteModel) -> TerminalUpdate:
    """The terminal ingredients after the event (see the module docstring)."""
    if current is None:
        return TerminalUpdate(True, "mpc zero: terminal x_i(N) = x_i^O (separable), no terminal design", (), None)
    if synthesis == "centralized":
        from pnsmpc.mpc.terminal import terminal_design

        try:
            design = terminal_design(after, model_after, "diag")
        except (PnsmpcError, LmiError) as exc:
            return TerminalUpdate(False, f"the whole network's diag LMI failed ({type(exc).__name__}: {exc})",
                                  (), current)
        return TerminalUpdate(True, "centralized synthesis: the whole network's block-diagonal LMI redesigned "
                              "(every area)", after.area_ids, design)
    from pnsmpc.mpc.distributed_terminal import plug_in, unplug

    step = plug_in if action == "plug_in" else unplug
    try:
        decision, design = step(current, after, area_id, input_margins(after))
    except (PnsmpcError, LmiError) as exc:
        return TerminalUpdate(False, f"distributed terminal {action} failed ({type(exc).__name__}: {exc})",
                              (), current)
    ids = tuple(int(a) for a in decision.redesigned) if decision.accepted else ()
    return TerminalUpdate(bool(decision.accepted), str(decision.reason), ids, design)
