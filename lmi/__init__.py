"""lmi: certified MPC terminal ingredients (S, K_aux) by convex optimization.

Given ``x+ = A x + B u``, weights ``Q >= 0``, ``R > 0``, state and input constraints and
optionally a subsystem partition, :func:`design_terminal` finds ``S = S' > 0`` and ``K`` with
::

    (A + B K)' S (A + B K) - S <= -Q - K' R K

maximizing the volume of ``{x : x' S x <= 1}`` subject to the state constraints holding on
it and ``u = K x`` satisfying the input constraints on it. ``structure="block"`` restricts
S and K to be block-diagonal for a partition (state and input block sizes).

Method
------
* Convex form ``E = S^-1``, ``Y = K E``, maximize ``log det E`` (cvxpy + Clarabel), written
  as small PSD cones: a main LMI ``[E - V - U, (AE+BY)'; AE+BY, E] >= 0`` with
  ``V >= E Q E`` and ``U >= Y'RY`` (per block when Q, R are conformal with the partition),
  log det per block, ``|g'Kx| <= 1`` as ``[X, GY; (GY)', E] >= 0``, ``X_jj <= 1``
  (:mod:`lmi._sdp`). Block structure is imposed by sparse linear maps built with numpy.
* Change of coordinates ``x = T z``, ``u = W v`` with T, W block-diagonal Cholesky factors
  that whiten a reference ellipsoid (first the Riccati solution, then a previous solve), see
  :mod:`lmi.scaling`: a diagonal scaling leaves residuals of 1e-8..1e-7 relative on the
  benchmark, amplified by ``cond(E_z)``.
* Clarabel with the faer factorization, tolerances 1e-10, and its chordal decomposition
  from :data:`lmi.settings.CHORDAL_MIN_STATES` states on (:mod:`lmi.settings`).
* Every answer is certified by eigenvalues in the original coordinates
  (:mod:`lmi.certificate`); a narrow failure is repaired by enlarging S (scaling or a
  Lyapunov shift, log det change <= 1e-6 per state, :mod:`lmi.repair`) and re-verified;
  otherwise it is re-solved (re-whitened, other Clarabel settings, then a small
  back-off). It is never returned unverified: :class:`LmiNumericalError` instead.
  Infeasibility (not stabilizable, impossible bounds, or a phase-I SDP showing no
  structured S, K exist) raises :class:`LmiInfeasibleError`.
* Distributed synthesis for large networks (:mod:`lmi.distributed`): block-diagonal S, K
  from local problems with neighbours' data only, a local and a sparse global
  certificate, and plug-in / unplug redesigns of a few subsystems.
* Full structure, ``method="auto"``: every feasible S satisfies ``S >= P`` (P the Riccati
  solution), so when ``(P, K_lqr)`` satisfies the constraints it is the unique optimum and
  is returned (certified) without an SDP.
"""

from .certificate import Certificate, certify
from .design import TerminalDesign, design_terminal
from .distributed import (
                          DistributedDesign,
                          GlobalCertificate,
                          PlugInDecision,
                          Subsystem,
                          certify_global,
                          check_plug_in,
                          check_unplug,
                          design_distributed,
                          redesign,
)
from .errors import LmiError, LmiInfeasibleError, LmiInputError, LmiNumericalError

__all__ = [
    "Certificate",
    "DistributedDesign",
    "GlobalCertificate",
    "LmiError",
    "LmiInfeasibleError",
    "LmiInputError",
    "LmiNumericalError",
    "PlugInDecision",
    "Subsystem",
    "TerminalDesign",
    "certify",
    "certify_global",
    "check_plug_in",
    "check_unplug",
    "design_distributed",
    "design_terminal",
    "redesign",
]
