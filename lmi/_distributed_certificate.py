"""The checks of :mod:`lmi.distributed`: the sparse global certificate and the local one."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from ._distributed_local import area_level, local_lmi, local_min_eig, tie_keys, validated, view
from .settings import GLOBAL_TOL

if TYPE_CHECKING:
    from .distributed import DistributedDesign

__all__ = ["GlobalCertificate", "certify_global", "local_margins", "min_pivot"]


@dataclass
class GlobalCertificate:
    """Global checks of an assembled design (sparse linear algebra).

    Attributes
    ----------
    decrease_ok : bool
        -(A+BK)'S(A+BK) + (1-eps)S - Q - K'RK + tol lambda_max(S) I has no negative or
        zero pivot in a sparse LDL' (so (1) holds up to ``tol`` relative).
    schur_ok : bool
        S - (A+BK)'S(A+BK) is positive definite (LDL' inertia): A + BK is Schur.
    min_pivot_decrease, min_pivot_schur : float
        Smallest LDL' pivots of those two matrices (relative to lambda_max(S)).
    min_eig_S : float
        Smallest eigenvalue over the blocks S_i (each by ``eigvalsh``).
    local_min_eig : float
        Smallest eigenvalue over the local LMIs (2) minus their margin (>= 0: the local
        certificate, a sufficient condition for (1), holds).
    constraint_margins : dict
        Per label, the smallest relative constraint margin on X_f (must be >= 0).
    network_level : float
    eps, tol : float
    passed : bool
    failures : list of str
    """

    decrease_ok: bool
    schur_ok: bool
    min_pivot_decrease: float
    min_pivot_schur: float
    min_eig_S: float
    local_min_eig: float
    constraint_margins: dict
    network_level: float
    eps: float
    tol: float
    passed: bool
    failures: list[str] = field(default_factory=list)


def _assemble(design: DistributedDesign) -> tuple:
    """Sparse global A, B, K, S, Q, R (state order of ``design.labels``)."""
    subs, labels = design.subsystems, design.labels
    pos = {lab: k for k, lab in enumerate(labels)}
    Ablocks = [[None] * len(labels) for _ in labels]
    for lab in labels:
        i = pos[lab]
        Ablocks[i][i] = sp.csr_matrix(subs[lab].A)
        for j, C in subs[lab].coupling.items():
            Ablocks[i][pos[j]] = sp.csr_matrix(np.asarray(C, dtype=float) @ subs[j].H)
    A = sp.bmat(Ablocks, format="csr")
    diag = lambda mats: sp.block_diag(mats, format="csr")  # noqa: E731
    return (A, diag([subs[lab].B for lab in labels]), diag([design.K[lab] for lab in labels]),
            diag([design.S[lab] for lab in labels]), diag([subs[lab].Q for lab in labels]),
            diag([subs[lab].R for lab in labels]))


def min_pivot(M: sp.spmatrix) -> float:
    """Smallest pivot of a sparse LDL' (qdldl, fill-reducing order): > 0 iff M is positive definite."""
    import qdldl  # osqp's LDL'; imported here so that lmi imports without it

    try:
        d = qdldl.Solver(sp.csc_matrix(M)).factors()[1]
    except (RuntimeError, ValueError):
        # qdldl stops at a zero pivot; a positive definite matrix never has one
        return float("-inf")
    return float(np.min(d))


def local_margins(design: DistributedDesign) -> dict:
    """Per label, min eig of its local LMI (2) with the stored S_i, K_i, Z (normalized units).

    All > 0 is the local certificate: the local inequalities sum to (1) because the tie
    matrices enter with opposite signs at the two ends.
    """
    subs, nbrs = design.subsystems, validated(design.subsystems)[1]
    keys = tie_keys(design.labels, nbrs, design)
    out = {}
    for lab in design.labels:
        loc = local_lmi(lab, subs, nbrs, keys, design.K[lab], design.eps, design.scale)
        W = [view(design.Z[k] / design.scale, k, lab, pf) for k, pf in zip(loc.keys, loc.p_first)]
        out[lab] = local_min_eig(loc, design.S[lab] / design.scale, W)
    return out


def certify_global(design: DistributedDesign, tol: float = GLOBAL_TOL) -> GlobalCertificate:
    """Check (1), Schur stability, S_i > 0 and the constraint inclusions of an assembled design.

    Sparse: the decrease matrix has the pattern of the ties' two-step neighbourhoods, and
    its definiteness is read from the pivots of a sparse LDL' (Sylvester's law of inertia).
    """
    A, B, K, S, Q, R = _assemble(design)
    lam = [np.linalg.eigvalsh(design.S[lab]) for lab in design.labels]
    min_eig_S = min(float(v[0]) for v in lam)
    smax = max(float(v[-1]) for v in lam)
    Acl = (A + B @ K).tocsr()
    AtSA = (Acl.T @ S @ Acl).tocsr()
    decrease = AtSA - (1.0 - design.eps) * S + Q + K.T @ R @ K
    decrease = 0.5 * (decrease + decrease.T)
    eye = sp.identity(S.shape[0], format="csr")
    piv_dec = min_pivot(-decrease + tol * smax * eye) / smax
    piv_schur = min_pivot(0.5 * ((S - AtSA) + (S - AtSA).T)) / smax
    local = local_margins(design)
    c = design.network_level
    margins = {}
    for lab in design.labels:
        lv = area_level(design.subsystems[lab], design.S[lab], design.K[lab])
        margins[lab] = 1.0 - np.sqrt(c / lv) if np.isfinite(lv) else 1.0
    failures = []
    if not min_eig_S > 0:
        failures.append(f"an S_i is not positive definite (min eigenvalue {min_eig_S:.3g})")
    if not piv_dec > 0:
        failures.append(f"global decrease fails: LDL' pivot {piv_dec:.3g} <= 0 (relative to max eig S)")
    if not piv_schur > 0:
        failures.append(f"S - (A+BK)'S(A+BK) is not positive definite (pivot {piv_schur:.3g})")
    worst = min(margins, key=margins.get)
    if not margins[worst] >= 0:
        failures.append(f"subsystem {worst!r}: constraint margin {margins[worst]:.3g} < 0 at level {c:.3g}")
    bad = [lab for lab, v in local.items() if not v > 0]
    if bad:
        failures.append(f"local LMI (2) fails for subsystem(s) {bad[:10]!r} (min eig {min(local.values()):.3g})")
    return GlobalCertificate(
        decrease_ok=piv_dec > 0, schur_ok=piv_schur > 0, min_pivot_decrease=piv_dec,
        min_pivot_schur=piv_schur, min_eig_S=min_eig_S, local_min_eig=min(local.values()),
        constraint_margins=margins, network_level=c, eps=design.eps, tol=tol,
        passed=not failures, failures=failures)
