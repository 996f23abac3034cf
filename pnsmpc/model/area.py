"""Continuous-time dynamics of one generation area, written once as CasADi expressions.

Paper eq. (1)-(2) (Riverso & Ferrari-Trecate, 2012; Saadat, *Power System Analysis*, ch. 12):
the state of area i is ``x_i = (dtheta_i, domega_i, dP_m_i, dP_v_i)``, its input
``u_i = dP_ref_i`` and its disturbance the load ``dP_L_i``. Neighbours act through their
angles only, via the tie-line coefficients ``P_ij``::

    dtheta' = domega
    domega' = (-sum_j P_ij (theta_i - theta_j) - D domega + dP_m - dP_L) / (2 H)
    dP_m'   = (dP_v - dP_m) / T_t
    dP_v'   = (u - domega / R - dP_v) / T_g

The model is linear; the network's ``A``, ``B``, ``L`` are its CasADi Jacobians.
"""

from __future__ import annotations

import casadi as ca

from pnsmpc.network.layout import OMEGA, PM, PV, STATES_PER_AREA, THETA

__all__ = ["area_rhs", "area_function"]


def area_rhs(
    x: ca.SX,
    u: ca.SX,
    load: ca.SX,
    theta_neighbours: ca.SX,
    H: ca.SX | float,
    R: ca.SX | float,
    D: ca.SX | float,
    Tt: ca.SX | float,
    Tg: ca.SX | float,
    P: ca.SX,
) -> ca.SX:
    """Right-hand side ``x_i'`` of one area (paper eq. 1-2).

    Parameters
    ----------
    x : casadi.SX, shape (4, 1)
        Area state ``(dtheta, domega, dPm, dPv)``.
    u : casadi.SX, scalar
        Power reference deviation ``dP_ref``.
    load : casadi.SX, scalar
        Load deviation ``dP_L``.
    theta_neighbours : casadi.SX, shape (k, 1)
        Angles ``dtheta_j`` of the k neighbours, in the order of ``P``.
    H, R, D, Tt, Tg : casadi.SX or float
        Inertia, speed regulation, load damping, prime-mover and governor time constants.
    P : casadi.SX, shape (k, 1)
        Tie-line coefficients ``P_ij`` to the k neighbours.

    Returns
    -------
    casadi.SX, shape (4, 1)
    """
    theta, omega, pm, pv = x[THETA], x[OMEGA], x[PM], x[PV]
    tie_power = ca.dot(P, theta - theta_neighbours) if P.numel() else 0
    return ca.vertcat(
        omega,
        (-tie_power - D * omega + pm - load) / (2 * H),
        (pv - pm) / Tt,
        (u - omega / R - pv) / Tg,
    )


def area_function(n_neighbours: int) -> ca.Function:
    """CasADi function of one area with ``n_neighbours`` tie-lines, parameters symbolic.

    Inputs ``(x[4], u, dP_L, theta_nb[k], H, R, D, Tt, Tg, P[k])``, output ``xdot[4]``.
    """
    x = ca.SX.sym("x", STATES_PER_AREA)
    u, load = ca.SX.sym("u"), ca.SX.sym("dP_L")
    theta_nb = ca.SX.sym("theta_nb", n_neighbours)
    H, R, D, Tt, Tg = (ca.SX.sym(name) for name in ("H", "R", "D", "Tt", "Tg"))
    P = ca.SX.sym("P", n_neighbours)
    xdot = area_rhs(x, u, load, theta_nb, H, R, D, Tt, Tg, P)
    return ca.Function(
        "area",
        [x, u, load, theta_nb, H, R, D, Tt, Tg, P],
        [xdot],
        ["x", "u", "dP_L", "theta_nb", "H", "R", "D", "Tt", "Tg", "P"],
        ["xdot"],
    )
