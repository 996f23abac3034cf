"""Exception hierarchy of pnsmpc.

Every error the package raises on purpose derives from :class:`PnsmpcError`, so a
caller can catch them all with one clause and still tell them apart::

    PnsmpcError
    |-- NetworkError (ValueError)         a network that is inconsistent or cannot run
    |   |-- NetworkFileError              ... read from a file (names the file)
    |   `-- DesignError                   no certified (terminal or local) design for it
    |-- ModelError (ValueError)           arrays of the wrong shape, kind or structure
    |-- ControllerConfigError (ValueError) a controller that cannot be built or run as asked
    |-- PlantError (RuntimeError)         a plant that cannot advance
    |-- ResultFileError (ValueError)      a malformed results file
    `-- OutputWriteError (OSError)        an output that cannot be written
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




class DesignError(NetworkError):
    """No certified design exists for this network, or none could be certified: a terminal
    design (centralized or area by area) or a controller's local design. ``field`` names the
    area's field when one is to blame (e.g. ``area[2].u_max``), else None."""


class ModelError(PnsmpcError, ValueError):
    """Data of the wrong shape, kind or structure given to a model, problem, QP, partition,
    mailbox or controller step (the message names what was expected and what was found)."""


class ResultFileError(PnsmpcError, ValueError):
    """A results file (``dataSim.mat``) is missing a variable or has the wrong shape."""


class ControllerConfigError(PnsmpcError, ValueError):
    """A controller cannot be built or run as asked: unknown discretization, terminal design,
    controller kind, solver or option, a user factory ``"package.module:factory"`` that cannot
    be imported, or a controller built for other settings (horizon, weights, model) than the
    network it is run on (the message names which)."""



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
