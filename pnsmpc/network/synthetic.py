"""Seeded synthetic power networks for testing and scaling studies.

:func:`synthetic_network` draws an M-area network with the structure of the HYCON2 PNS
benchmark (Riverso & Ferrari-Trecate 2012): every area has the four states
``(dtheta, domega, dPm, dPv)`` and one input, parameters are drawn uniformly from the
benchmark's typical ranges (its Table 2)::

    H   in [4, 12] s       R   in [0.04, 0.09]    D  in [0.6, 1.0]
    T_t in [0.3, 0.8] s    T_g in [0.1, 0.2] s    P_ij in [1.5, 4]
    u_max in [0.5, 0.65]   theta_max = 0.1

and the tie-lines form either a ring plus random chords (``"ring_chords"``) or a
(nearly square) grid (``"grid"``). Random load steps keep ``|level| <= 0.25`` and at
most ``LOAD_FRACTION * u_max`` of their area, so the equilibrium input stays well inside
the input limits and the centralized MPC problems stay feasible.

The result is an ordinary :class:`~pnsmpc.network.Network`: write it with
:func:`pnsmpc.write_network` (or run ``python -m pnsmpc.network.synthetic``) to get a network
file that :func:`pnsmpc.read_network` reads back.

Seeding: the same ``(M, topology, seed, n_chords, Tsim, n_load_steps)`` always gives the
same network. The area parameters, the chords and the load steps come from three
independent streams of one ``numpy.random.SeedSequence(seed)``, so changing the
number of load steps or chords does not change the area parameters.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

import numpy as np

from pnsmpc.errors import NetworkError
from pnsmpc.network.network import Area, LoadStep, MpcSettings, Network, TieLine

TOPOLOGIES = ("ring_chords", "grid")

#: uniform ranges of the area parameters (benchmark Table 2)
PARAMETER_RANGES: dict[str, tuple[float, float]] = {
    "H": (4.0, 12.0),
    "R": (0.04, 0.09),
    "D": (0.6, 1.0),
    "Tt": (0.3, 0.8),
    "Tg": (0.1, 0.2),
    "u_max": (0.5, 0.65),
}
#: uniform range of the tie-line coefficients P_ij
TIE_RANGE = (1.5, 4.0)
THETA_MAX = 0.1
#: load magnitudes are drawn in [LOAD_MIN, min(LOAD_MAX, LOAD_FRACTION * u_max)]
LOAD_MIN = 0.05
LOAD_MAX = 0.25
LOAD_FRACTION = 0.4


def _check_int(value, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise NetworkError(name, f"expected an integer >= {minimum}, found {value!r}")
    if value < minimum:
        raise NetworkError(name, f"expected an integer >= {minimum}, found {value}")
    return int(value)


def ring_chords_edges(M: int, n_chords: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    """Edges (0-based, i < j) of a ring over M nodes plus ``n_chords`` random distinct chords."""
    if M == 2:
        ring = [(0, 1)]
    else:
        ring = [(min(i, (i + 1) % M), max(i, (i + 1) % M)) for i in range(M)]
    # candidate chords: the pairs i < j not on the ring, in lexicographic order; row i holds
    # j = i+2 .. M-1 (and not M-1 for row 0, the closing edge of the ring): O(M) memory
    per_row = np.maximum(M - 2 - np.arange(M), 0)
    if M > 2:
        per_row[0] -= 1
    starts = np.concatenate([[0], np.cumsum(per_row)])
    n_candidates = int(starts[-1])
    if n_chords > n_candidates:
        raise NetworkError("n_chords", f"expected at most {n_candidates} chords for M={M}, found {n_chords}")
    picked = rng.choice(n_candidates, size=n_chords, replace=False) if n_chords else np.zeros(0, dtype=int)
    rows = np.searchsorted(starts, picked, side="right") - 1
    chords = [(int(i), int(i + 2 + k - starts[i])) for i, k in zip(rows, picked)]
    return ring + sorted(chords)


def grid_edges(M: int) -> list[tuple[int, int]]:
    """Edges of a row-major grid with ``ceil(sqrt(M))`` columns (last row may be partial).

    Every node is tied to its right and lower neighbours; the graph is connected.
    """
    cols = math.ceil(math.sqrt(M))
    edges = []
    for k in range(M):
        r, c = divmod(k, cols)
        if c + 1 < cols and k + 1 < M:
            edges.append((k, k + 1))
        if k + cols < M:
            edges.append((k, k + cols))
    return edges


def default_n_chords(M: int) -> int:
    """Default number of chords of the ring: ``M // 4`` (capped by what fits)."""
    max_chords = M * (M - 1) // 2 - (M if M > 2 else 1)
    return max(0, min(M // 4, max_chords))


def synthetic_network(
    M: int,
    topology: str = "ring_chords",
    seed: int = 0,
    n_chords: int | None = None,
    Tsim: int = 100,
    n_load_steps: int | None = None,
    *,
    N: int = 15,
    name: str | None = None,
) -> Network:
    """Draw a seeded synthetic M-area power network.

    Parameters
    ----------
    M : int
        Number of areas, >= 2 (the network has 4 M states and M inputs).
    topology : {"ring_chords", "grid"}
        ``"ring_chords"``: ring 1-2-...-M-1 plus ``n_chords`` random extra tie-lines;
        ``"grid"``: row-major grid with ``ceil(sqrt(M))`` columns.
    seed : int
        Seed (>= 0) of ``numpy.random.SeedSequence``.
    n_chords : int, optional
        Chords of the ring (default :func:`default_n_chords`, ``M // 4``). Only for
        ``"ring_chords"``; must be 0 or None for ``"grid"``.
    Tsim : int
        Simulation length in samples, >= 10. Load steps happen in ``[5, Tsim // 2]``.
    n_load_steps : int, optional
        Number of random load steps drawn (default ``M``), >= 0. Each sets the absolute load
        level of a random area to a random value of random sign with magnitude in
        ``[LOAD_MIN, min(LOAD_MAX, LOAD_FRACTION * u_max)]``. A draw at the sample and area
        of a later one is dropped (the later level is the one that holds), so the network
        has at most one step per sample and area.
    N : int
        MPC horizon stored in the network's settings (weights are the benchmark's).
    name : str, optional
        Network name (default ``"synthetic_<topology>_M<M>_s<seed>"``).

    Returns
    -------
    Network
        Areas have ids 1..M in state order.

    Raises
    ------
    NetworkError
        (a ``ValueError`` and ``PnsmpcError``) for invalid arguments, naming the argument.
    """
    M = _check_int(M, "M", 2)
    if topology not in TOPOLOGIES:
        raise NetworkError("topology", f"expected one of {', '.join(TOPOLOGIES)}, found {topology!r}")
    seed = _check_int(seed, "seed", 0)
    Tsim = _check_int(Tsim, "Tsim", 10)
    N = _check_int(N, "N", 1)
    if topology == "grid":
        if n_chords not in (None, 0):
            raise NetworkError("n_chords", f"expected None or 0 for topology 'grid', found {n_chords!r}")
    else:
        n_chords = default_n_chords(M) if n_chords is None else _check_int(n_chords, "n_chords", 0)
    n_load_steps = M if n_load_steps is None else _check_int(n_load_steps, "n_load_steps", 0)

    rng_par, rng_topo, rng_load = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3))
    draws = {k: rng_par.uniform(lo, hi, size=M) for k, (lo, hi) in PARAMETER_RANGES.items()}
    areas = tuple(
        Area(id=k + 1, H=float(draws["H"][k]), R=float(draws["R"][k]), D=float(draws["D"][k]),
             Tt=float(draws["Tt"][k]), Tg=float(draws["Tg"][k]), u_max=float(draws["u_max"][k]),
             theta_max=THETA_MAX)
        for k in range(M))
    edges = ring_chords_edges(M, n_chords, rng_topo) if topology == "ring_chords" else grid_edges(M)
    P = rng_topo.uniform(*TIE_RANGE, size=len(edges))
    ties = tuple(TieLine(between=(i + 1, j + 1), P=float(p)) for (i, j), p in zip(edges, P))

    steps: dict[tuple[int, int], LoadStep] = {}  # a later draw at the same (time, area) replaces the earlier
    if n_load_steps:
        times = np.sort(rng_load.integers(5, Tsim // 2 + 1, size=n_load_steps))
        where = rng_load.integers(0, M, size=n_load_steps)
        frac = rng_load.uniform(0.0, 1.0, size=n_load_steps)
        sign = rng_load.choice((-1.0, 1.0), size=n_load_steps)
        for t, k, f, s in zip(times, where, frac, sign):
            hi = min(LOAD_MAX, LOAD_FRACTION * areas[k].u_max)
            level = s * (LOAD_MIN + f * (hi - LOAD_MIN))
            steps[(int(t), int(k) + 1)] = LoadStep(time=int(t), area=int(k) + 1, level=round(float(level), 4))
    return Network(
        name=name or f"synthetic_{topology}_M{M}_s{seed}",
        areas=areas, ties=ties, load_steps=tuple(steps.values()), Ts=1.0, Tsim=Tsim,
        mpc=MpcSettings(N=N))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m pnsmpc.network.synthetic M [--topology T] [--seed S] ... --out FILE.toml``."""
    from pnsmpc.network.netfile import write_network

    ap = argparse.ArgumentParser(prog="python -m pnsmpc.network.synthetic", description=__doc__.split("\n\n")[0])
    ap.add_argument("M", type=int, help="number of areas (>= 2)")
    ap.add_argument("--topology", default="ring_chords", choices=TOPOLOGIES)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n-chords", type=int, default=None)
    ap.add_argument("--Tsim", type=int, default=100)
    ap.add_argument("--n-load-steps", type=int, default=None)
    ap.add_argument("--out", required=True, help="network file (TOML) to write")
    args = ap.parse_args(argv)
    try:
        net = synthetic_network(args.M, args.topology, args.seed, args.n_chords, args.Tsim, args.n_load_steps)
    except NetworkError as exc:
        ap.error(str(exc))
    try:
        write_network(net, args.out)
    except OSError as exc:  # OutputWriteError names the file; one line, exit 2, no traceback
        print(f"{ap.prog}: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}: {net.n_areas} areas, {len(net.ties)} ties, {len(net.load_steps)} load steps")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
