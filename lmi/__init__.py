"""lmi: certified MPC terminal ingredients (S, K_aux) by convex optimization.

Given x+ = A x + B u, weights Q >= 0, R > 0, state and input constraints and optionally
a subsystem partition, :func:`design_terminal` finds S = S' > 0 and K with

    (A + B K)' S (A + B K) - S <= -Q - K' R K

maximizing the volume of {x : x' S x <= 1} subject to the state constraints holding on
it and u = K x satisfying the input constraints on it. ``structure="block"`` restricts
S and K to be block-diagonal for a partition (state and input block sizes).

Method: the convex form E = S^-1, Y = K E (Schur complements, maximize log det E),
solved with cvxpy + Clarabel in coordinates rescaled by powers of two chosen from the
Riccati solution (:mod:`lmi.scaling`), with Clarabel's chordal decomposition disabled
and tight tolerances. Every solve is checked by eigenvalues in the original
coordinates (:mod:`lmi.certificate`); a small failure is repaired by enlarging S by a
factor 1 + delta (delta <= 1e-6, computed from a generalized eigenvalue) and
re-verified, else the problem is re-solved with a rescaling from the solution and then
with a small back-off; a design is never returned without a passed certificate.

Finding on the HYCON2 PNS benchmark (Riverso & Ferrari-Trecate 2012): the benchmark's
MPCfull S is the solution of the discrete Riccati equation for (A, B, Q, R) to ~1e-8
relative, i.e. the unconstrained optimum of the full design; at it the constraints
|dtheta_i| <= 0.1 and |K_i x| <= u_max_i - max|dP_L,i| are inactive (see
``pnsmpc.terminal``), so the state and input constraints, with any input margin up to
the largest load, reproduce both the MPCfull and MPCdiag S (log det to ~1e-7).
"""

from .certificate import Certificate, certify
from .design import TerminalDesign, design_terminal
from .errors import LmiError, LmiInfeasibleError, LmiInputError, LmiNumericalError

__all__ = [
    "Certificate",
    "LmiError",
    "LmiInfeasibleError",
    "LmiInputError",
    "LmiNumericalError",
    "TerminalDesign",
    "certify",
    "design_terminal",
]
