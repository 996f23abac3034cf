"""The harness trusts no controller: every step is checked before the plant gets it.

:func:`checked_step` calls ``controller.step(x, load)`` and accepts the answer only if it
is a :class:`~pnsmpc.control.protocol.ControlStep` whose ``u`` has one finite entry per area
within the input bounds (to :data:`pnsmpc.settings.INPUT_BOUND_TOL`) and whose status is
one of :data:`~pnsmpc.control.protocol.STATUSES`. Anything else, an exception raised by the
controller included, gives a :class:`StepFailure` instead: the closed loop then ends the run
there, keeps the trajectory so far and records the failure.
"""

from __future__ import annotations

import traceback
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from pnsmpc.control.protocol import STATUSES, Controller, ControlStep
from pnsmpc.settings import INPUT_BOUND_TOL

__all__ = ["FAILURE_KINDS", "StepFailure", "checked_step"]

FailureKind = Literal["exception", "not_a_control_step", "shape", "non_finite", "input_bound",
                      "unknown_status", "plant"]
FAILURE_KINDS: tuple[str, ...] = FailureKind.__args__
"""What can end a run early: the controller raised, returned something else than a
ControlStep, an input of the wrong shape, a non-finite or out-of-bounds input, an unknown
status; or the plant could not advance (:class:`pnsmpc.errors.PlantError`)."""


@dataclass(frozen=True)
class StepFailure:
    """Why a closed loop ended before ``Tsim``.

    Attributes
    ----------
    step : int
        The sample at which it happened (steps ``0 .. step - 1`` were applied).
    kind : str
        One of :data:`FAILURE_KINDS`.
    detail : str
        What was wrong, e.g. ``"u[2] = 0.71 is beyond u_max = 0.65 of area 3"``.
    traceback : str
        The controller's (or plant's) traceback when it raised, else ``""``.
    """

    step: int
    kind: str
    detail: str
    traceback: str = ""

    def as_record(self) -> dict[str, Any]:
        """The failure as a JSON-ready dict."""
        return asdict(self)

    def __str__(self) -> str:
        return f"step {self.step}: {self.kind}: {self.detail}"



def checked_step(controller: Controller, x: np.ndarray, load: np.ndarray, k: int, u_max: np.ndarray,
                 area_ids: tuple[int, ...], tol: float = INPUT_BOUND_TOL) -> ControlStep | StepFailure:
    """``controller.step(x, load)``, accepted only when it is a valid step (module docstring).

    Parameters
    ----------
    controller : Controller
    x, load : ndarray
        What the controller is given.
    k : int
        The sample index (for the failure record).
    u_max : ndarray, shape (M,)
        The input bounds of the areas the controller drives.
    area_ids : tuple of int
        Their ids (for the messages).
    tol : float
        ``|u_i| <= u_max_i + tol * max(1, u_max_i)`` is accepted.

    Returns
    -------
    ControlStep or StepFailure
        The step when it is valid, else the failure: the step, the kind of failure and what
        was found.
    """
    try:
        step = controller.step(x, load)
    except Exception as exc:  # the controller's own failure ends the run, recorded with its traceback
        return StepFailure(k, "exception", f"{type(exc).__name__}: {exc}", traceback.format_exc())
    if not isinstance(step, ControlStep):
        return StepFailure(k, "not_a_control_step",
                      f"step() returned a {type(step).__name__}, expected a pnsmpc.ControlStep")
    M = len(u_max)
    try:
        u = np.asarray(step.u, dtype=float)
    except (TypeError, ValueError) as exc:
        return StepFailure(k, "shape", f"u is a {type(step.u).__name__} that is not an array of floats ({exc})")
    if u.shape != (M,):
        return StepFailure(k, "shape", f"u has shape {u.shape} but should be ({M},)")
    bad = np.flatnonzero(~np.isfinite(u))
    if bad.size:
        i = int(bad[0])
        return StepFailure(k, "non_finite", f"u[{i}] = {u[i]} (area {area_ids[i]}) is not finite")
    over = np.abs(u) - u_max - tol * np.maximum(1.0, u_max)
    if np.any(over > 0):
        i = int(np.argmax(over))
        return StepFailure(k, "input_bound", f"u[{i}] = {u[i]:.6g} is beyond u_max = {u_max[i]:.6g} of area "
                                        f"{area_ids[i]} (tolerance {tol:g} x max(1, u_max))")
    if step.status not in STATUSES:
        return StepFailure(k, "unknown_status", f"status {step.status!r}, expected one of {', '.join(STATUSES)}")
    return step
