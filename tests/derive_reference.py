"""Derive the reference figures the tests need from the benchmark's Matlab data.

Run once, by hand, from the repository root::

    python tests/derive_reference.py ../shared/reference/hycon2

It reads the 18 ``dataSim.mat`` files of the HYCON2 PNS benchmark (Riverso &
Ferrari-Trecate, 2012) and writes

* ``tests/data/hycon2_reference.npz``: for every experiment ``<scenario>/<disc>_<mpc>``
  the arrays ``Ac, Lc, A, B, L, Q, R, S, xO, uO, load, u, x`` exactly as stored
  (float64, integer fields cast), with ``load = deltaPload.signals.values``,
  ``u = deltaPref.signals.values`` and ``x = x.signals.values``;
* ``tests/data/hycon2_reference_indexes.json``: the stored ``eta`` and ``Phi`` of each
  experiment, printed with 17 significant digits.

Nothing in the package or the tests reads the shared folder; they read these files.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import scipy.io as sio

SCENARIOS = ("scenario1", "scenario2", "scenario3")
DISCRETIZATIONS = ("D", "Dss")
MPCS = ("MPCfull", "MPCdiag", "MPCzero")
MATRICES = ("Ac", "Lc", "A", "B", "L", "Q", "R", "S", "xO", "uO")


def _signal(data: dict, name: str) -> np.ndarray:
    return np.asarray(data[name][0, 0]["signals"][0, 0]["values"], dtype=float)


def derive(root: Path, out_dir: Path) -> None:
    arrays: dict[str, np.ndarray] = {}
    indexes: dict[str, dict[str, float]] = {}
    for scenario in SCENARIOS:
        for disc in DISCRETIZATIONS:
            for mpc in MPCS:
                key = f"{scenario}/{disc}_{mpc}"
                data = sio.loadmat(root / scenario / f"{disc}_{mpc}" / "dataSim.mat")
                for name in MATRICES:
                    arrays[f"{key}/{name}"] = np.asarray(data[name], dtype=float)
                arrays[f"{key}/load"] = _signal(data, "deltaPload")
                arrays[f"{key}/u"] = _signal(data, "deltaPref")
                arrays[f"{key}/x"] = _signal(data, "x")
                indexes[key] = {
                    "eta": float(data["eta"][0, 0]),
                    "Phi": float(data["Phi"][0, 0]),
                    "N": int(data["N"][0, 0]),
                    "Tsim": int(data["Tsim"][0, 0]),
                    "Ts": float(data["Ts"][0, 0]),
                }
    out_dir.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out_dir / "hycon2_reference.npz", **arrays)
    text = json.dumps(indexes, indent=1, sort_keys=True, default=lambda v: v)
    (out_dir / "hycon2_reference_indexes.json").write_text(text + "\n")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python tests/derive_reference.py PATH/TO/reference/hycon2")
    derive(Path(sys.argv[1]), Path(__file__).resolve().parent / "data")
