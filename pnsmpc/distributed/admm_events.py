"""Plug-and-play of the consensus-ADMM controller: what changes on a ``plug_in`` / ``unplug``.

Used by :meth:`pnsmpc.distributed.admm.AdmmMpc.handle_event`. With ``Dss`` an area's
blocks (``A_ii``, ``B_i``, ``L_i`` and its neighbours' angle columns) depend only on its
own parameters and on its ties, so an event changes the local model of:

* ``plug_in`` of area i: area i and its neighbours in the new network;
* ``unplug`` of area i: its former neighbours (their ``A_jj`` loses the tie term).

:func:`dss_model` is the new network's ``Dss`` model, :func:`changed_areas` names the areas
whose blocks differ from those in force (exactly the ones above); the other areas keep
theirs. :func:`terminal_after` updates the terminal ingredients:

* ``zero``: none (x_i(N) = x_i^O is separable);
* ``diag`` with the distributed synthesis: :func:`pnsmpc.mpc.distributed_terminal.plug_in`
  (the joining area and its neighbours redesign; the plug-in check decides) or
  :func:`~pnsmpc.mpc.distributed_terminal.unplug` (former neighbours redesign only if
  their local check fails);
* ``diag`` with the centralized synthesis: the whole network's block-diagonal LMI again
  (every area redesigns; the event record says so).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lmi import LmiError
from pnsmpc.distributed.common import dss_blocks, same_local_model
from pnsmpc.errors import PnsmpcError
from pnsmpc.model.continuous import continuous_model
from pnsmpc.model.discretize import DiscreteModel, discretize
from pnsmpc.model.partitioned import AreaBlocks, PartitionedModel
from pnsmpc.network.network import Network

__all__ = ["TerminalUpdate", "changed_areas", "dss_model", "input_margins", "terminal_after"]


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


def dss_model(network: Network) -> tuple[DiscreteModel, PartitionedModel]:
    """The network's Dss model and its checked blocks (:func:`pnsmpc.distributed.common.dss_blocks`)."""
    model = discretize(continuous_model(network), "Dss", network.Ts)
    return model, dss_blocks(model, network)


def changed_areas(blocks_before: dict[int, AreaBlocks], before: Network, blocks_after: PartitionedModel,
                  after: Network) -> tuple[int, ...]:
    """Ids (in ``after``'s order) of the areas whose local Dss model differs from ``blocks_before``
    (by area id; compared bit for bit, couplings by the neighbours' ids), new areas included."""
    return tuple(a for a, b in zip(after.area_ids, blocks_after.blocks)
                 if a not in blocks_before
                 or not same_local_model(blocks_before[a], before.area_ids, b, after.area_ids))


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
