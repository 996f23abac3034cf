"""Values printed in the paper's Tables of performance indexes.

Transcribed from Riverso & Ferrari-Trecate (2012), "Hycon2 Benchmark: Power Network
System", section "Control Experiments": Table ``tab:simulationsEta`` (values of eta)
and Table ``tab:simulationsPhi`` (values of Phi), both printed with four decimals
(so a printed value may differ from the exact one by up to 5e-5).
Keys are ``(scenario, discretization, mpc)`` with mpc in ``"full", "diag", "zero"``.
"""

from __future__ import annotations

SCENARIOS = ("scenario1", "scenario2", "scenario3")
DISCRETIZATIONS = ("D", "Dss")
MPCS = ("full", "diag", "zero")

#: Half a unit of the last printed digit: the rounding of the printed tables.
PRINT_ROUNDING = 5e-5

# Rows MPCfull, MPCdiag, MPCzero; columns S1-D, S1-Dss, S2-D, S2-Dss, S3-D, S3-Dss.
_ETA_ROWS = {
    "full": (0.0249, 0.0249, 0.0346, 0.0347, 0.0510, 0.0511),
    "diag": (0.0249, 0.0249, 0.0346, 0.0347, 0.0510, 0.0511),
    "zero": (0.0249, 0.0249, 0.0346, 0.0347, 0.0510, 0.0511),
}
_PHI_ROWS = {
    "full": (0.0030, 0.0029, 0.0063, 0.0060, 0.0060, 0.0058),
    "diag": (0.0030, 0.0029, 0.0063, 0.0061, 0.0060, 0.0058),
    "zero": (0.0030, 0.0028, 0.0063, 0.0059, 0.0059, 0.0058),
}
_COLUMNS = [(s, d) for s in SCENARIOS for d in DISCRETIZATIONS]

PAPER_ETA: dict[tuple[str, str, str], float] = {
    (s, d, m): row[c] for m, row in _ETA_ROWS.items() for c, (s, d) in enumerate(_COLUMNS)}
PAPER_PHI: dict[tuple[str, str, str], float] = {
    (s, d, m): row[c] for m, row in _PHI_ROWS.items() for c, (s, d) in enumerate(_COLUMNS)}


def paper_values(scenario: str, discretization: str, mpc: str) -> tuple[float, float] | None:
    """Return the paper's ``(eta, Phi)`` for one experiment, or None if it is not in the paper.

    Parameters
    ----------
    scenario : str
        ``"scenario1"``, ``"scenario2"`` or ``"scenario3"``.
    discretization : str
        ``"D"`` or ``"Dss"``.
    mpc : str
        ``"full"``, ``"diag"`` or ``"zero"``.
    """
    key = (scenario, discretization, mpc)
    if key not in PAPER_ETA:
        return None
    return PAPER_ETA[key], PAPER_PHI[key]
