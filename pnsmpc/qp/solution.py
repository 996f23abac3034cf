"""The answer of a verified QP solve."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

__all__ = ["QpPath", "QpSolution", "QpStatus"]

QpStatus = Literal["optimal", "infeasible", "solver_failed"]
"""``"optimal"``: KKT-verified to the tolerance; ``"infeasible"``: the solver says so;
``"solver_failed"``: no verified answer."""

QpPath = Literal["active_set_map", "qp", "qp_unpolished", "daqp_soft"]
"""``"active_set_map"``: a cached affine law; ``"qp"``: DAQP's active set, polished by its
affine law (now cached); ``"qp_unpolished"``: DAQP's own point and multipliers, which passed
the KKT check; ``"daqp_soft"``: the soft QP by DAQP's own soft rows
(:class:`pnsmpc.qp.soft_daqp.DaqpSoftSolver`), KKT-checked the same way."""


@dataclass
class QpSolution:
    """Result of :meth:`pnsmpc.qp.verified.VerifiedQpSolver.solve`.

    Attributes
    ----------
    found : bool
        True when ``z`` is a verified optimum (``status == "optimal"``).
    status : QpStatus
    z : ndarray, shape (nz,) or None
    lam_x : ndarray, shape (nz,) or None
        Bound multipliers, CasADi's convention (> 0 on an active upper side).
    lam_a : ndarray, shape (ng + ne,) or None
        Multipliers of the general rows, then of the equalities.
    active : tuple of int or None
        Active one-sided rows (:attr:`pnsmpc.qp.parametric.ParametricQp.rows`); None for an
        unpolished answer.
    kkt : float
        Worst verified residual (inf when nothing was verified).
    path : QpPath or None
        None when not found.
    time : float
        Wall time of the solve [s].
    extras : dict
        ``solver_status`` (the solver's words, when it was called), ``polished``.
    """

    found: bool
    status: QpStatus
    z: np.ndarray | None
    lam_x: np.ndarray | None = None
    lam_a: np.ndarray | None = None
    active: tuple[int, ...] | None = None
    kkt: float = np.inf
    path: QpPath | None = None
    time: float = 0.0
    extras: dict = field(default_factory=dict)
