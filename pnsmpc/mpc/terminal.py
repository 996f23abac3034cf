"""Terminal ingredients (S, K_aux) of the benchmark's MPCfull / MPCdiag, via :mod:`lmi`.

Thin glue: it turns the per-area benchmark data into the generic problem of
:func:`lmi.design_terminal`. State i of area a is ``x[4a + i]`` with i = 0 the angle
deviation dtheta; area a has one input (dPref).

Constraints used (what reproduces the benchmark's reference ``dataSim.mat`` files):
``|dtheta_a| <= theta_max_a`` on the ellipsoid ``{x'Sx <= 1}`` and
``|(K x)_a| <= u_max_a - input_margin_a``. The benchmark's MPCfull S equals the discrete
Riccati solution of (A, B, Q, R) (relative difference about 1e-8), i.e. the design's
constraints are all inactive there (on the Riccati ellipsoid ``max |dtheta|`` is 0.03-0.04
against 0.1, ``max |K_a x| <= 0.17`` against ``u_max - max|dP_L| >= 0.27``), and the MPCdiag S
is likewise the constraint-free block-diagonal optimum. Hence the default margin
(zero) and any margin up to the largest load of the scenario give the same S.
"""

from __future__ import annotations

import re

import numpy as np

from lmi import LmiError, LmiInputError, TerminalDesign, design_terminal
from pnsmpc.errors import ControllerConfigError, DesignError
from pnsmpc.network.layout import STATES_PER_AREA
from pnsmpc.network.network import Network

__all__ = ["MPC_NAMES", "design_terminal_ingredients", "terminal_design"]

MPC_NAMES = ("full", "diag", "zero")
"""Terminal designs: certified full S, certified block-diagonal S, zero terminal constraint."""


def design_terminal_ingredients(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    theta_max: np.ndarray,
    u_max: np.ndarray,
    structure: str,
    input_margin: np.ndarray | None = None,
) -> TerminalDesign:
    """Design the MPCfull (``"full"``) or MPCdiag (``"diag"``) terminal ingredients.

    Parameters
    ----------
    A : ndarray, shape (4M, 4M)
    B : ndarray, shape (4M, M)
    Q : ndarray, shape (4M, 4M)
    R : ndarray, shape (M, M)
    theta_max : ndarray, shape (M,)
        Bound on ``|dtheta|`` of each area (state 4a).
    u_max : ndarray, shape (M,)
        Input bound ``|dPref_a| <= u_max_a``.
    structure : {"full", "diag"}
        ``"diag"``: S and K block-diagonal with 4 states and 1 input per area.
    input_margin : ndarray, shape (M,), optional
        Subtracted from ``u_max`` for the bound on K x over the ellipsoid, to leave room
        for the equilibrium input ``u^O = dP_L`` (pass ``max |dP_L|`` of the scenario); default
        zero, which reproduces the benchmark (its input constraints are inactive).

    Returns
    -------
    lmi.TerminalDesign

    Raises
    ------
    lmi.LmiInputError, lmi.LmiInfeasibleError, lmi.LmiNumericalError
    """
    B = np.asarray(B, dtype=float)
    if B.ndim != 2:
        raise LmiInputError(f"B must be a matrix (4M x M), got shape {B.shape}")
    M = B.shape[1]
    n = STATES_PER_AREA * M
    if B.shape != (n, M):
        raise LmiInputError(f"B must have shape (4M, M) = ({n}, {M}), got {B.shape}")
    theta_max = np.asarray(theta_max, dtype=float).reshape(-1)
    u_max = np.asarray(u_max, dtype=float).reshape(-1)
    margin = np.zeros(M) if input_margin is None else np.asarray(input_margin, float).reshape(-1)
    for name, v in (("theta_max", theta_max), ("u_max", u_max), ("input_margin", margin)):
        if v.size != M:
            raise LmiInputError(f"{name} must have length M = {M}, got {v.size}")
    if structure not in ("full", "diag"):
        raise LmiInputError(f"structure must be 'full' or 'diag', got {structure!r}")
    state_bound = np.full(n, np.inf)
    state_bound[::STATES_PER_AREA] = theta_max
    kwargs = {}
    if structure == "diag":
        kwargs = {"structure": "block",
                  "partition": (np.full(M, STATES_PER_AREA), np.ones(M, dtype=int))}
    return design_terminal(A, B, Q, R, state_bound=state_bound, input_bound=u_max - margin,
                           **kwargs)


def terminal_design(network: Network, model, mpc: str) -> TerminalDesign | None:
    """The certified terminal ingredients of ``mpc`` for this network (None for ``"zero"``).

    The ellipsoid is centred at ``x^O(dP_L)`` and the auxiliary law is ``u = u^O + K (x - x^O)``,
    so each area's input bound leaves room for the largest ``|u^O| = |dP_L|`` of the run: the
    input margin is each area's largest ``|dP_L|`` over ``network.load_profile()``. (It does not change
    the benchmark's S, whose design constraints are all inactive.)

    Parameters
    ----------
    network : Network
    model : DiscreteModel
        The model the controller predicts with.
    mpc : {"full", "diag", "zero"}

    Returns
    -------
    lmi.TerminalDesign or None

    Raises
    ------
    ControllerConfigError
        For an unknown ``mpc``.
    DesignError
        When an area's largest load leaves no room under its ``u_max`` (field
        ``area[i].u_max``), or the LMI design fails (no certified design exists or none
        could be certified; its message with the rows named as the areas' fields).
    """
    if mpc not in MPC_NAMES:
        raise ControllerConfigError(f"mpc: expected one of {', '.join(MPC_NAMES)}, found {mpc!r}")
    if mpc == "zero":
        return None
    margin = np.abs(network.load_profile()).max(axis=0)
    _check_margin(network, mpc, margin)
    try:
        return design_terminal_ingredients(model.A, model.B, network.Q_matrix(), network.R_matrix(),
                                           network.theta_max, network.u_max, mpc, input_margin=margin)
    except LmiError as exc:
        raise DesignError(None, f"terminal design {mpc!r} of network {network.name!r}: "
                                        f"{_in_network_terms(network, str(exc))} ({type(exc).__name__})") from exc


def _check_margin(network: Network, mpc: str, margin: np.ndarray) -> None:
    """Refuse, in network terms, an area whose largest load leaves no room for u = u^O + K(x - x^O)."""
    for i, (area, room) in enumerate(zip(network.areas, network.u_max - margin)):
        if room > 0:
            continue
        k, step = max(((k, s) for k, s in enumerate(network.load_steps, start=1) if s.area == area.id),
                      key=lambda t: abs(t[1].level))
        raise DesignError(
            f"area[{i + 1}].u_max", f"terminal design {mpc!r}: expected room for the auxiliary law "
            f"u = u^O + K (x - x^O) in area {area.id} above its largest load |dP_L| = {abs(step.level):g} "
            f"(load_step[{k}].level), found u_max = {area.u_max:g} (use mpc='zero' for an overload run)")


def _in_network_terms(network: Network, message: str) -> str:
    """The LMI's ``input_bound[i]`` / ``state_bound[j]`` (0-based) as the areas' fields."""
    def inputs(match: re.Match) -> str:
        i = int(match.group(1))
        return f"area[{i + 1}].u_max (area {network.areas[i].id})" if i < network.n_areas else match.group(0)

    def states(match: re.Match) -> str:
        j = int(match.group(1))
        i = j // STATES_PER_AREA
        return f"area[{i + 1}].theta_max (area {network.areas[i].id})" if i < network.n_areas else match.group(0)

    return re.sub(r"state_bound\[(\d+)\]", states, re.sub(r"input_bound\[(\d+)\]", inputs, message))
