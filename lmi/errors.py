"""Typed errors raised by :mod:`lmi`."""

from __future__ import annotations

__all__ = ["LmiError", "LmiInputError", "LmiInfeasibleError", "LmiNumericalError"]


class LmiError(Exception):
    """Base class of every error raised by :mod:`lmi`."""


class LmiInputError(LmiError, ValueError):
    """The arguments are malformed (shape, symmetry, definiteness, partition...)."""


class LmiInfeasibleError(LmiError):
    """No design exists: no (structured) stabilizing gain satisfies the constraints."""


class LmiNumericalError(LmiError):
    """The solver's answer could not be certified, even after repair attempts."""
