"""Shared fixtures: the reference figures derived from the benchmark's Matlab data.

``tests/data/hycon2_reference.npz`` and ``hycon2_reference_indexes.json`` were written by
``tests/derive_reference.py`` from the 18 ``dataSim.mat`` files of the HYCON2 PNS
benchmark (Riverso & Ferrari-Trecate, 2012). Keys are ``"<scenario>/<disc>_<mpc>"``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parent / "data"
SCENARIOS = ("scenario1", "scenario2", "scenario3")
SCHEMES = ("D", "Dss")
MPCS = ("MPCfull", "MPCdiag", "MPCzero")
EXPERIMENTS = [f"{s}/{d}_{m}" for s in SCENARIOS for d in SCHEMES for m in MPCS]


class Reference:
    """Lazy access to one experiment's reference arrays: ``ref["scenario1/D_MPCzero"]["A"]``."""

    def __init__(self) -> None:
        self._npz = np.load(DATA / "hycon2_reference.npz")
        self.indexes = json.loads((DATA / "hycon2_reference_indexes.json").read_text())

    def __getitem__(self, key: str) -> dict[str, np.ndarray]:
        prefix = key + "/"
        return {k[len(prefix):]: self._npz[k] for k in self._npz.files if k.startswith(prefix)}


@pytest.fixture(scope="session")
def reference() -> Reference:
    return Reference()
