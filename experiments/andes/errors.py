"""Errors of the ANDES experiments: a case that cannot be reduced or simulated, and a missing ANDES."""

from __future__ import annotations

from pnsmpc.errors import PnsmpcError

__all__ = ["INSTALL_HINT", "AndesCaseError", "AndesMissingError", "UnsupportedDeviceError"]

INSTALL_HINT = "pip install 'pnsmpc[andes]'"


class AndesCaseError(PnsmpcError, ValueError):
    """An ANDES case that cannot be loaded, solved or reduced.

    The message reads ``"<case>: <what was expected>, found <what>"``.

    Attributes
    ----------
    case : str
        The case as given (a path or a name of a bundled case).
    detail : str
        What was expected and what was found (for a failure inside ANDES, its own message).
    """

    def __init__(self, case: str, detail: str) -> None:
        self.case = str(case)
        self.detail = detail
        super().__init__(f"{self.case}: {detail}")


class UnsupportedDeviceError(AndesCaseError):
    """A device whose model the reduction does not represent (a governor, machine or other dynamic model).

    Attributes
    ----------
    model : str
        The ANDES model name, e.g. ``"HYGOV"``.
    idx : object
        The ANDES idx of the first such device.
    """

    def __init__(self, case: str, model: str, idx: object, detail: str) -> None:
        self.model = model
        self.idx = idx
        super().__init__(case, detail)


class AndesMissingError(PnsmpcError, ImportError):
    """ANDES is not installed (it is the optional extra ``pnsmpc[andes]``)."""

    def __init__(self) -> None:
        super().__init__(f"ANDES is not installed; install the extra with {INSTALL_HINT}")
