"""Synchronizing coefficients between machines and between areas, from the network at a power-flow point.

The network is linearized at the solved power flow: every load becomes its equivalent
admittance ``(P - j Q) / V^2``, every machine an internal voltage ``E_g`` behind its
transient impedance ``r_a + j x'_d`` (the classical model: Anderson & Fouad, *Power System
Control and Stability*, ch. 2, the multimachine classical model and its network reduction;
Kundur, *Power System Stability and Control*, ch. 12, the synchronizing torque
coefficient). Eliminating every bus (Kron reduction) leaves the admittance matrix
``Y = G + j B`` between the internal nodes, and the electrical power of machine g is
``P_g = sum_h E_g E_h (G_gh cos d_gh + B_gh sin d_gh)`` with ``d_gh = d_g - d_h``. Its
linearization in the rotor angles is

    dP_g = sum_{h != g} K_gh (dd_g - dd_h),   K_gh = E_g E_h (B_gh cos d_gh - G_gh sin d_gh),

``K`` being the synchronizing power coefficients (p.u. power per radian, system base).
Between areas, with all machines of an area swinging together, the coefficient is
``S_ij = sum_{g in i, h in j} K_gh``. ``K`` (so ``S``) is not symmetric where the reduced
network has conductances (the loads): the tie coefficient of the benchmark model, one
number per pair, is the mean ``(S_ij + S_ji) / 2``, which keeps the frequency of the
inter-area mode of two areas of equal inertia.
"""

from __future__ import annotations

import numpy as np

__all__ = ["area_coupling", "internal_voltages", "kron_reduce", "synchronizing_coefficients", "unlinked_share"]


def internal_voltages(v_terminal: np.ndarray, s_generated: np.ndarray, z_internal: np.ndarray) -> np.ndarray:
    """Internal voltages ``E = V + z conj(S / V)`` of machines behind impedances ``z``.

    Parameters
    ----------
    v_terminal : complex ndarray, shape (n,)
        Terminal bus voltages (p.u.).
    s_generated : complex ndarray, shape (n,)
        Power generated ``P + j Q`` (p.u., system base).
    z_internal : complex ndarray, shape (n,)
        ``r_a + j x'_d`` on the system base.
    """
    return v_terminal + z_internal * np.conj(s_generated / v_terminal)


def kron_reduce(y_bus: np.ndarray, machine_bus: np.ndarray, y_internal: np.ndarray) -> np.ndarray:
    """Admittance matrix between the machines' internal nodes, every bus eliminated.

    Parameters
    ----------
    y_bus : complex ndarray, shape (nb, nb)
        Bus admittance matrix, loads included.
    machine_bus : int ndarray, shape (n,)
        Position of each machine's bus in ``y_bus``.
    y_internal : complex ndarray, shape (n,)
        Admittance ``1 / (r_a + j x'_d)`` between each internal node and its bus.

    Returns
    -------
    complex ndarray, shape (n, n)
        ``Y_gg - Y_gb Y_bb^-1 Y_bg`` of the network augmented with the internal nodes.
    """
    nb, n = y_bus.shape[0], len(machine_bus)
    y_bb = y_bus.astype(complex)
    np.add.at(y_bb, (machine_bus, machine_bus), y_internal)
    y_gb = np.zeros((n, nb), complex)
    y_gb[np.arange(n), machine_bus] = -y_internal
    return np.diag(y_internal) - y_gb @ np.linalg.solve(y_bb, y_gb.T)


def synchronizing_coefficients(y_reduced: np.ndarray, emf: np.ndarray) -> np.ndarray:
    """``K_gh = E_g E_h (B_gh cos d_gh - G_gh sin d_gh)`` for g != h, zero diagonal.

    Parameters
    ----------
    y_reduced : complex ndarray, shape (n, n)
        Kron-reduced admittance between the internal nodes (:func:`kron_reduce`).
    emf : complex ndarray, shape (n,)
        Internal voltages (:func:`internal_voltages`).

    Returns
    -------
    ndarray, shape (n, n)
        ``K[g, h] = -dP_g / dd_h`` [p.u./rad, system base].
    """
    e, d = np.abs(emf), np.angle(emf)
    dd = d[:, None] - d[None, :]
    k = np.outer(e, e) * (y_reduced.imag * np.cos(dd) - y_reduced.real * np.sin(dd))
    np.fill_diagonal(k, 0.0)
    return k


def area_coupling(k: np.ndarray, machine_area: np.ndarray, area_ids: tuple[int, ...]) -> np.ndarray:
    """``S[i, j] = sum_{g in i, h in j} K[g, h]`` (zero diagonal), areas in the order of ``area_ids``.

    Parameters
    ----------
    k : ndarray, shape (n, n)
        Machine synchronizing coefficients.
    machine_area : ndarray, shape (n,)
        Area id of each machine.
    area_ids : tuple of int
    """
    member = np.array([[a == i for a in machine_area] for i in area_ids], dtype=float)
    s = member @ k @ member.T
    np.fill_diagonal(s, 0.0)
    return s


def unlinked_share(s: np.ndarray, area_ids: tuple[int, ...], linked) -> float:
    """Share of the coupling between areas that are not ``linked``: ``sum |S_ij + S_ji|`` over those pairs over all.

    Parameters
    ----------
    s : ndarray, shape (M, M)
        Area coefficients (:func:`area_coupling`).
    area_ids : tuple of int
        The areas of ``s``'s rows.
    linked : iterable of (int, int)
        Pairs of area ids joined by a branch.

    Returns
    -------
    float
        In [0, 1]; 0 when there is no coupling at all.
    """
    pair = np.abs(s + s.T)
    total = pair[np.triu_indices(len(area_ids), 1)].sum()
    kept = sum(pair[area_ids.index(a), area_ids.index(b)] for a, b in {tuple(sorted(p)) for p in linked})
    return float((total - kept) / total) if total > 0 else 0.0
