"""Input validation for :func:`lmi.design_terminal` (messages name the argument)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import LmiInfeasibleError, LmiInputError
from .settings import SYMMETRY_TOL as _SYM_TOL


@dataclass(frozen=True)
class Problem:
    """Validated, normalized data of a design problem (original coordinates)."""

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    H: np.ndarray  # state constraints H x <= h, rows normalized so that h = 1
    G: np.ndarray  # input constraints G u <= g, rows normalized so that g = 1
    state_sizes: np.ndarray
    input_sizes: np.ndarray
    structure: str


def _matrix(name: str, value, shape: tuple[int | None, int | None]) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise LmiInputError(f"{name} must be a real numeric array ({exc})") from exc
    if arr.ndim != 2 or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        want = "x".join("?" if s is None else str(s) for s in shape)
        raise LmiInputError(f"{name} must have shape ({want}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise LmiInputError(f"{name} contains NaN or infinite entries")
    return arr


def _symmetric(name: str, M: np.ndarray, definite: bool) -> np.ndarray:
    scale = max(1.0, float(np.abs(M).max(initial=0.0)))
    if np.abs(M - M.T).max(initial=0.0) > _SYM_TOL * scale:
        raise LmiInputError(f"{name} must be symmetric (max |{name} - {name}'| too large)")
    M = 0.5 * (M + M.T)
    lam = np.linalg.eigvalsh(M)
    if definite and lam[0] <= _SYM_TOL * scale:
        raise LmiInputError(f"{name} must be positive definite (min eigenvalue {lam[0]:.3g})")
    if not definite and lam[0] < -_SYM_TOL * scale:
        raise LmiInputError(
            f"{name} must be positive semidefinite (min eigenvalue {lam[0]:.3g})"
        )
    return M


def _vector(name: str, value, size: int | None) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise LmiInputError(f"{name} must be a real numeric vector ({exc})") from exc
    if size is not None and arr.size != size:
        raise LmiInputError(f"{name} must have length {size}, got {arr.size}")
    if np.any(np.isnan(arr)):
        raise LmiInputError(f"{name} contains NaN")
    return arr


def _rows(name: str, pair, width: int, bound, what: str) -> np.ndarray:
    """Stack ``pair = (M, b)`` (meaning M v <= b) and a box bound |v| <= bound.

    Returns the finite rows normalized so that the bound is 1 (``M / b``).
    """
    blocks = []
    if pair is not None:
        if not isinstance(pair, (tuple, list)) or len(pair) != 2:
            raise LmiInputError(f"{name} must be a pair (matrix, vector)")
        M = _matrix(f"{name}[0]", pair[0], (None, width))
        b = _vector(f"{name}[1]", pair[1], M.shape[0])
        blocks.append((M, b, f"{name}[1]"))
    if bound is not None:
        b = _vector(f"{what}_bound", bound, width)
        blocks.append((np.eye(width), b, f"{what}_bound"))
    out = [np.zeros((0, width))]
    for M, b, label in blocks:
        nonzero = np.any(M != 0.0, axis=1)
        bad = (b < 0.0) if what == "input" else (b <= 0.0)
        bad &= nonzero
        bad |= ~nonzero & (b < 0.0)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise LmiInfeasibleError(
                f"{label}[{i}] = {b[i]:.3g}: an ellipsoid centred at the origin with "
                f"positive volume cannot satisfy this {what} constraint; "
                "the design is infeasible"
            )
        if np.any(nonzero & (b == 0.0)):
            i = int(np.flatnonzero(nonzero & (b == 0.0))[0])
            raise LmiInputError(
                f"{label}[{i}] = 0 forces that input combination to zero; remove it "
                "from B instead of bounding it by 0"
            )
        keep = nonzero & np.isfinite(b)
        out.append(M[keep] / b[keep, None])
    return np.vstack(out)


def _partition(partition, n: int, m: int, structure: str) -> tuple[np.ndarray, np.ndarray]:
    if structure == "full":
        if partition is not None:
            raise LmiInputError("partition is only used with structure='block'")
        return np.array([n]), np.array([m])
    if partition is None:
        raise LmiInputError("structure='block' needs partition=(state_sizes, input_sizes)")
    if not isinstance(partition, (tuple, list)) or len(partition) != 2:
        raise LmiInputError("partition must be a pair (state_sizes, input_sizes)")
    ss = np.array(partition[0]).reshape(-1)
    ii = np.array(partition[1]).reshape(-1)
    for label, v in (("state_sizes", ss), ("input_sizes", ii)):
        if v.size == 0 or not np.issubdtype(v.dtype, np.integer) or np.any(v < 0):
            raise LmiInputError(f"partition {label} must be non-negative integers")
    if ss.size != ii.size:
        raise LmiInputError(
            f"partition has {ss.size} state blocks but {ii.size} input blocks"
        )
    if np.any(ss == 0):
        raise LmiInputError("partition state_sizes must be positive")
    if ss.sum() != n or ii.sum() != m:
        raise LmiInputError(
            f"partition sizes sum to ({ss.sum()}, {ii.sum()}), expected (n, m) = ({n}, {m})"
        )
    return ss.astype(int), ii.astype(int)


def validate(
    A, B, Q, R, state_constraints, input_constraints, state_bound, input_bound,
    structure, partition,
) -> Problem:
    """Check and normalize the arguments of :func:`lmi.design_terminal`.

    Raises
    ------
    LmiInputError
        Malformed argument; the message names it and, for shapes, the expected shape.
    LmiInfeasibleError
        Well-formed constraints that no ellipsoid centred at the origin can satisfy.
    """
    if structure not in ("full", "block"):
        raise LmiInputError(f"structure must be 'full' or 'block', got {structure!r}")
    A = _matrix("A", A, (None, None))
    n = A.shape[0]
    if A.shape != (n, n) or n == 0:
        raise LmiInputError(f"A must be square and non-empty, got shape {A.shape}")
    B = _matrix("B", B, (n, None))
    m = B.shape[1]
    if m == 0:
        raise LmiInputError("B must have at least one column (input)")
    Q = _symmetric("Q", _matrix("Q", Q, (n, n)), definite=False)
    R = _symmetric("R", _matrix("R", R, (m, m)), definite=True)
    H = _rows("state_constraints", state_constraints, n, state_bound, "state")
    G = _rows("input_constraints", input_constraints, m, input_bound, "input")
    ss, ii = _partition(partition, n, m, structure)
    return Problem(A, B, Q, R, H, G, ss, ii, structure)
