"""What every controller is: ``step(x, load) -> ControlStep``.

A controller of the closed loop (:func:`pnsmpc.simulate_closed_loop`) is any object with
a ``step(x, load)`` method returning a :class:`ControlStep`. Centralized, distributed and
decentralized controllers, and a user's own, all implement this one protocol.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal, Protocol, get_args

import numpy as np

StepStatus = Literal["optimal", "feedback", "infeasible_load", "infeasible", "solver_failed",
                     "fallback_shifted", "fallback_clipped"]
"""What a step achieved. ``"optimal"``: the controller's problem was solved and the answer
KKT-verified to the verification tolerance; ``"feedback"``: a feedback law was evaluated
(no optimization problem, nothing to verify); ``"infeasible_load"``: a load whose equilibrium
input lies beyond an input bound; ``"infeasible"``: no feasible point (certified);
``"solver_failed"``: no verified answer; ``"fallback_shifted"`` / ``"fallback_clipped"``: the
previous plan shifted / the equilibrium input clipped was applied."""

STATUSES: tuple[str, ...] = get_args(StepStatus)
"""The step statuses, in order of :data:`StepStatus`."""

SUCCESSFUL: frozenset[str] = frozenset({"optimal", "feedback"})
"""The statuses of a step that did what its controller promises."""

StepPath = Literal["active_set_map", "qp", "qp_unpolished", "socp", "soft_qp", "shifted_plan",
                   "clipped_equilibrium", "sparse_schur", "decentralized", "jacobi", "admm",
                   "local_gain_clipped", "agc", "hold"]
"""How a step's answer was found. Centralized condensed MPC: ``"active_set_map"`` (a cached
affine law), ``"qp"`` (DAQP, polished by its active set's law), ``"qp_unpolished"`` (DAQP's
own point, KKT-verified), ``"socp"`` (the terminal ellipsoid active: Clarabel, polished);
sparse MPC: ``"sparse_schur"`` (the Schur dual active-set method); both: ``"soft_qp"`` (the
exact-penalty soft re-solve), ``"shifted_plan"`` (the previous plan shifted),
``"clipped_equilibrium"`` (the equilibrium input clipped). Local controllers:
``"decentralized"``, ``"jacobi"``, ``"admm"``, ``"local_gain_clipped"`` (pnp-dempc without a
local optimum), ``"agc"`` (the AGC baseline's feedback law), and ``"hold"`` (the closed loop's input while no area is present). A user's
controller may report its own path."""

PATHS: tuple[str, ...] = get_args(StepPath)
"""The step paths, in order of :data:`StepPath`."""


def equal_values(a: object, b: object) -> bool:
    """Whether two values are equal, element by element where they hold arrays.

    Arrays are equal when they have the same shape and values (NaN equal to NaN); dicts,
    lists, tuples and dataclasses (their fields with ``compare=True``) are compared item by
    item; anything else with ``==``. This is the equality of :class:`ControlStep` and of
    :class:`pnsmpc.sim.results.SimulationResult`, whose fields hold arrays.
    """
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        x, y = np.asarray(a), np.asarray(b)
        numeric = x.dtype.kind in "biufc" and y.dtype.kind in "biufc"
        return x.shape == y.shape and bool(np.array_equal(x, y, equal_nan=numeric))
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a) is type(b) and all(equal_values(getattr(a, f.name), getattr(b, f.name))
                                          for f in dataclasses.fields(a) if f.compare)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(equal_values(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(equal_values(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return True  # NaN equals NaN, as in the arrays
    return bool(a == b)


@dataclass(eq=False)
class ControlStep:
    """One sample of a controller.

    Attributes
    ----------
    u : ndarray, shape (m,)
        The input to apply now; always within the input bounds.
    status : StepStatus
        One of :data:`STATUSES`.
    solve_time : float
        Wall time of the step [s].
    path : StepPath
        How the answer was found (one of :data:`PATHS` for pnsmpc's controllers).
    extras : dict
        Details: ``reason``, ``kkt`` (worst verified residual), ``polished``, ...
    u_plan : ndarray, shape (N, m), optional
        The predicted input sequence u(0..N-1) (``u_plan[0] == u``); None if the controller
        has no plan.
    x_plan : ndarray, shape (N+1, n), optional
        The predicted states x(0..N) under ``u_plan`` (``x_plan[0]`` is the measured x);
        computed on first access from ``predict_states`` (a simulation of the horizon is not
        work for every step), None without it.
    predict_states : callable, optional
        ``() -> x_plan``, set by the controller.
    multipliers : dict, optional
        Multipliers of the solved QP in CasADi's convention (> 0 on an active upper side):
        ``"lam_x"`` (bounds of u(0..N-1)), ``"lam_a"`` (general rows, then equalities), and
        ``"mu"`` (terminal ellipsoid) when it was active; None when the step has none
        (soft re-solve, fallbacks).
    """

    u: np.ndarray
    status: StepStatus
    solve_time: float
    path: StepPath
    extras: dict = field(default_factory=dict)
    u_plan: np.ndarray | None = None
    multipliers: dict | None = None
    predict_states: Callable[[], np.ndarray] | None = field(default=None, repr=False, compare=False)

    @cached_property
    def x_plan(self) -> np.ndarray | None:
        """The predicted states x(0..N), computed once on first access (see the class docstring)."""
        return None if self.predict_states is None else self.predict_states()

    def __eq__(self, other: object) -> bool:
        """Equal fields, arrays element by element (:func:`equal_values`; ``predict_states`` aside)."""
        return equal_values(self, other) if isinstance(other, ControlStep) else NotImplemented


class Controller(Protocol):
    """A sampled controller: ``step(x, load) -> ControlStep``."""

    def step(self, x: np.ndarray, load: np.ndarray) -> ControlStep: ...


@dataclass(frozen=True)
class ControllerSpec:
    """What a controller was built from; :func:`pnsmpc.simulate_closed_loop` records it.

    Every controller made by :func:`pnsmpc.make_controller` carries one as ``.spec``, so a
    closed loop always saves the model, horizon, weights and terminal weight that were run.

    Attributes
    ----------
    kind : str
        ``"centralized"``, ``"decentralized"``, ``"jacobi"``, ``"admm"``, ``"pnp-dempc"`` or a
        user's ``"package.module:factory"``.
    mpc : str
        Terminal design: ``"full"``, ``"diag"`` or ``"zero"``.
    model : pnsmpc.model.discretize.DiscreteModel
        The discrete model the controller predicts with.
    N : int
        Horizon.
    Q : tuple of 4 floats
        Diagonal of each area's state weight.
    R : float
        Each area's input weight.
    S : ndarray or scipy.sparse matrix or None
        Terminal weight (None for ``"zero"``).
    guarantee : str
        The stability / feasibility certificate of the scheme, or ``"none"``.
    design_scope : str
        What each area's design uses: ``"whole network"``, ``"neighbours"`` or ``"own model"``.
    terminal : object or None
        The terminal design the controller runs with: an ``lmi.TerminalDesign`` (full or
        block-diagonal S of the whole network), a
        :class:`pnsmpc.mpc.distributed_terminal.DistributedTerminal` (area by area), a
        controller's own local design, or None (``"zero"``).
    design_time : float
        Wall time of the terminal design [s] (0 for ``"zero"``).
    """

    kind: str
    mpc: str
    model: object
    N: int
    Q: tuple[float, ...]
    R: float
    S: object = None
    guarantee: str = "none"
    design_scope: str = "whole network"
    terminal: object = field(default=None, compare=False, repr=False)
    design_time: float = field(default=0.0, compare=False)

    @property
    def label(self) -> str:
        """``"MPCzero"`` for the centralized controller, ``"agc"`` for the AGC baseline,
        ``"<kind> MPCzero"`` otherwise."""
        if self.kind == "agc":
            return "agc"
        return f"MPC{self.mpc}" if self.kind == "centralized" else f"{self.kind} MPC{self.mpc}"
