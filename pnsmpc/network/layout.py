"""The state layout of a generation area, shared by every part of pnsmpc.

Area i owns the states ``4 i .. 4 i + 3`` of the network's state vector, in this order
(paper eq. 1): ``dtheta_i`` (rotor angle deviation), ``domega_i`` (speed deviation),
``dP_m_i`` (mechanical power), ``dP_v_i`` (valve position); and input ``i``
(``dP_ref_i``).
"""

from __future__ import annotations

__all__ = ["STATES_PER_AREA", "THETA", "OMEGA", "PM", "PV"]

STATES_PER_AREA = 4
THETA, OMEGA, PM, PV = range(STATES_PER_AREA)
