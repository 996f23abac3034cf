"""What every command line of ``experiments`` shares: usage errors are one line on stderr, exit 2.

:class:`UsageError` is bad command-line input found before any work (a refused argument,
network file, output folder or cluster address); :class:`OneLineErrorParser` is an
:class:`argparse.ArgumentParser` whose own errors are reported the same way.
"""

from __future__ import annotations

import argparse

__all__ = ["OneLineErrorParser", "UsageError"]


class UsageError(Exception):
    """Bad command-line input: reported as one line on stderr, exit code 2, nothing written."""


class OneLineErrorParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr and exit code 2."""

    def error(self, message: str) -> None:  # one line, no usage dump
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")
