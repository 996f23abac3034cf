"""Exception hierarchy of pnsmpc.

Every error the package raises on purpose derives from :class:`PnsmpcError`, so a
caller can catch them all with one clause and still tell them apart.
"""

from __future__ import annotations


class PnsmpcError(Exception):
    """Base class of every error raised on purpose by pnsmpc."""


class NetworkError(PnsmpcError, ValueError):
    """A network description is inconsistent.

    Attributes
    ----------
    field : str or None
        The offending field, e.g. ``"area[2].H"`` (tables counted from 1), or None.
    detail : str
        What was expected and what was found.
    """

    def __init__(self, field: str | None, detail: str) -> None:
        self.field = field
        self.detail = detail
        super().__init__(f"{field}: {detail}" if field else detail)


class NetworkFileError(NetworkError):
    """A network description file is missing, unreadable or malformed.

    The message reads ``"<path>: <field>: <what was expected>, found <what>"``.

    Attributes
    ----------
    path : str
        The file that was read.
    """

    def __init__(self, path: str, field: str | None, detail: str) -> None:
        self.path = str(path)
        super().__init__(field, detail)
        self.args = (f"{self.path}: {self}",)


class MpcError(PnsmpcError):
    """Base class of the MPC errors (:mod:`pnsmpc.mpc.problem` adds the problem and input errors)."""


class SolverNotSupportedError(MpcError, ValueError):
    """A QP solver name (or soft re-solve method) that the controller does not accept."""


class ResultFileError(PnsmpcError, ValueError):
    """A results file (``dataSim.mat``) is missing a variable or has the wrong shape."""


class ControllerConfigError(PnsmpcError, ValueError):
    """A controller cannot be built as asked: unknown discretization, terminal design,
    controller kind or option, or a user factory ``"package.module:factory"`` that cannot be
    imported (the message names which)."""


class ControllerMismatchError(PnsmpcError, ValueError):
    """A controller was built for other settings than the network it is run on: its horizon,
    weights or model differ from the network's ``[mpc]`` (the message names which)."""


class OutputWriteError(PnsmpcError, OSError):
    """An output file could not be written; the message names the user's path.

    Attributes
    ----------
    path : str
        The file that was to be written (never the temporary file).
    """

    def __init__(self, path, cause: OSError) -> None:
        reason = cause.strerror or str(cause)
        super().__init__(cause.errno, f"cannot write {path}: {reason}")
        self.path = str(path)

    def __str__(self) -> str:
        return self.strerror


class TerminalDesignError(NetworkError):
    """No certified terminal design for this network; the message names the area and field
    (e.g. ``area[2].u_max``) instead of the LMI's row indexes."""


class ModelError(PnsmpcError, ValueError):
    """Model data of the wrong shape, kind or structure (names what was expected and found)."""


class PlantError(PnsmpcError, RuntimeError):
    """The plant could not advance: a simulation that diverged or stopped mid-run.

    Attributes
    ----------
    time : float
        Simulation time [s] at which the plant stopped.
    detail : str
        What went wrong (for an external simulator, its own message).
    """

    def __init__(self, time: float, detail: str) -> None:
        self.time = float(time)
        self.detail = detail
        super().__init__(f"plant stopped at t = {self.time:g} s: {detail}")
