"""Exception hierarchy of pnsmpc.

Every error the package raises on purpose derives from :class:`PnsmpcError`, so a
caller can catch them all with one clause and still tell them apart.
"""

from __future__ import annotations


class PnsmpcError(Exception):
    """Base class of every error raised on purpose by pnsmpc."""


class NetworkError(PnsmpcError, ValueError):
    """A network description is inconsistent (built in Python, not read from a file)."""


class NetworkFileError(NetworkError):
    """A network description file is missing, unreadable or malformed.

    Attributes
    ----------
    path : str
        The file that was read.
    field : str or None
        The offending field, e.g. ``"area[2].H"``, or None for file-level errors.
    """

    def __init__(self, path: str, field: str | None, message: str) -> None:
        self.path = str(path)
        self.field = field
        where = f"{self.path}: {field}" if field else self.path
        super().__init__(f"{where}: {message}")


class ResultFileError(PnsmpcError, ValueError):
    """A results file (``dataSim.mat``) is missing a variable or has the wrong shape."""
