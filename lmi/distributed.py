"""Distributed synthesis of block-diagonal terminal ingredients, certified globally.

The network is a set of subsystems (labels ``i``), each with its own data::

    x_i+ = A_i x_i + B_i u_i + sum_{j in N_i} C_ij y_j,     y_j = H_j x_j

(``y_j`` is the coupling output of subsystem j: in a power network its angle). Sought:
block-diagonal S = diag(S_i), K = diag(K_i) with the GLOBAL decrease

    (A+BK)' S (A+BK) - (1 - eps) S + Q + K'RK <= 0.                       (1)

Method (neighbourhood relaxation in the spirit of Conte, Jones, Morari & Zeilinger,
Automatica 2016). Each area takes the local LQR gain K_i of (A_i, B_i, Q_i, R_i) (own
data only); if that certifies nothing within RUNG_ROUNDS rounds, every area takes the LQR gain
of the next rung of GAIN_LADDER, (w, r): its non-output state weights scaled by w (it then
leans less on the tie springs in A_i) and R_i by r (a firmer gain), and the consensus
restarts. With w_i = (x_i, y_j for j in N_i),
F_i = [A_i + B_i K_i, C_ij ...] and

    G_i(S_i) = F_i' S_i F_i - blkdiag((1-eps) S_i - Q_i - K_i'R_iK_i, 0)

the left side of (1) is sum_i T_i' G_i T_i (T_i picks w_i out of x). Each tie-line
e = (a, b) carries one symmetric matrix Z_e on (y_a, y_b); area a adds +Z_e, area b adds
-Z_e (same numbers), so the Gamma_i = sum_e (+-)Z_e sum to exactly zero over the
network. If every local LMI

    Gamma_i(Z) - G_i(S_i) >= delta I,   S_i >= sigma I                      (2)

holds, summing (2) over i proves (1): the LOCAL CERTIFICATE (a provable sufficient
condition, checked by dense eigenvalues of each small matrix). (2) involves only area
i's data and the Z_e of its own ties. The Z_e are found by consensus ADMM between
neighbours (each area solves (2) with a quadratic pull towards the edge averages,
then the ends of each tie average their copies); after every round each area solves
(2) with the averages fixed, and the design stops as soon as every area's fixed-Z
problem is feasible and passes its eigenvalue check (a min-consensus flag).

Events. :func:`redesign` recomputes S_i, K_i of the given areas only; their kept
neighbours re-check (2) with their own S_k, K_k fixed while the ties to them are agreed
again (a kept end decides its tie: it projects the other end's wish onto its own
feasible set). :func:`check_plug_in` redesigns the joining area and its neighbours, or
refuses with the reason (the local problems found no certified Z_e: a refusal of this
sufficient method, not a proof that no design exists). :func:`check_unplug` lets each
former neighbour check (2) with its new data (its A_ii loses the tie) and redesigns only
those whose check fails.

Independently, :func:`certify_global` assembles the sparse global matrices and checks
(1) and the Schur stability of A + BK by sparse LDL' inertia (``qdldl``; Sylvester's
law), every S_i by eigenvalues, and the constraint inclusions per area: O(M) memory,
usable at M = 1000. The solver status is never trusted.

Terminal set. The local level ``levels[i]`` is the largest c with {x_i'S_ix_i <= c}
inside area i's constraints. The network terminal set is
X_f = {x : sum_i x_i'S_ix_i <= c}, c = min_i levels[i]: by (1) V(x) = x'Sx decreases
along u = Kx, so every sublevel set of V is invariant, and V(x) <= c implies
x_i'S_ix_i <= c <= levels[i] for each i, so X_f meets every area's constraints. (The
product of the local ellipsoids is in general NOT invariant: the ties couple them.) A
distributed MPC imposes X_f as x_i(N)'S_i x_i(N) <= alpha_i with local variables
alpha_i >= 0 and sum_i alpha_i <= c.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from ._distributed_certificate import GlobalCertificate, certify_global, local_margins
from ._distributed_local import (
    LocalLmi,
    LocalProblems,
    Subsystem,
    area_level,
    coeffs,
    gamma_vector,
    local_lmi,
    local_lqr,
    local_min_eig,
    sym,
    tie_keys,
    unview,
    validated,
    view,
)
from .errors import LmiInfeasibleError, LmiInputError, LmiNumericalError
from .settings import CHECK_EVERY, DEFAULT_EPS, DEFAULT_RHO, GAIN_LADDER, RELAXATION, RUNG_ROUNDS

__all__ = [
    "DistributedDesign",
    "GlobalCertificate",
    "PlugInDecision",
    "Subsystem",
    "certify_global",
    "check_plug_in",
    "check_unplug",
    "design_distributed",
    "local_margins",
    "redesign",
]


@dataclass
class DistributedDesign:
    """A distributed terminal design (see the module docstring).

    Attributes
    ----------
    labels : tuple
        Subsystems in state order.
    S, K : dict
        Per label, S_i (n_i, n_i) and K_i (m_i, n_i); u_i = K_i x_i.
    Z : dict
        Per tie (a, b) (canonical order), Z_e on (y_a, y_b); area a adds +Z_e, b adds -Z_e.
    levels : dict
        Per label, the largest level of {x_i'S_ix_i <= c} inside area i's constraints.
    network_level : float
        c = min(levels): X_f = {sum_i x_i'S_ix_i <= c}.
    area_times, area_cpu_times : dict
        Per label, wall and CPU seconds of that area's own solves in the last (re)design
        (its share of the work; 0 for areas that took no part).
    iterations : int
        Consensus rounds of the last (re)design.
    redesigned : tuple
        Labels whose S_i, K_i the last (re)design computed (all for a first design).
    checked : tuple
        Kept labels next to a redesigned one: they re-checked their LMI (2) with their
        S_i, K_i unchanged and accepted new tie matrices Z_e on their ties to it.
    scale : float
        Normalization of the local problems (kept for redesigns).
    eps, rho : float
    subsystems : dict
        The (validated) data the design was made for.
    certificate : GlobalCertificate or None
    gain_weight, input_weight : float
        The rung (w, r) of :data:`GAIN_LADDER` that succeeded: the weight of the non-output
        states and the scale of R in the local gain design; redesigns use the same.
    """

    labels: tuple
    S: dict
    K: dict
    Z: dict
    levels: dict
    network_level: float
    area_times: dict
    area_cpu_times: dict
    iterations: int
    redesigned: tuple
    checked: tuple
    scale: float
    eps: float
    rho: float
    subsystems: dict = field(default_factory=dict, repr=False)
    certificate: GlobalCertificate | None = None
    gain_weight: float = 1.0
    input_weight: float = 1.0


@dataclass
class PlugInDecision:
    """Outcome of :func:`check_plug_in` / :func:`check_unplug`.

    Attributes
    ----------
    accepted : bool
    reason : str
    redesigned : tuple
        Labels whose ingredients were recomputed.
    design : DistributedDesign or None
        The new certified design (None when refused: the old one stays).
    design_time : float
        Wall seconds of the check and redesign.
    """

    accepted: bool
    reason: str
    redesigned: tuple
    design: DistributedDesign | None
    design_time: float


@dataclass
class _Run:
    """Outcome of one consensus run over the participating areas (normalized units)."""

    S: dict
    Z: dict
    iterations: int
    times: dict
    cpu_times: dict
    failing: list


def _consensus(locs: dict, Z: dict, free: set, problems: LocalProblems, max_iterations: int) -> _Run:
    """Consensus ADMM on the free ties' Z_e; stops when every fixed-Z local LMI (2) is certified.

    A tie between two redesigned areas is averaged (over-relaxed ADMM). A tie to a kept area
    (S_k fixed, no slack to share) is decided by the kept end: it projects the other end's
    wish onto its own feasible set, so its LMI holds at every round, and the other end
    follows through its dual variable. Each round: local steps, tie updates, duals, check.
    """
    times = {lab: 0.0 for lab in locs}
    cpu = {lab: 0.0 for lab in locs}
    U = {(lab, k): np.zeros_like(Z[k]) for lab, loc in locs.items() for k in loc.keys}
    Zbar = {k: Z[k].copy() for k in Z}
    kept = {lab: loc for lab, loc in locs.items() if loc.fixed_S is not None}
    movers = {lab: loc for lab, loc in locs.items() if loc.fixed_S is None}
    failing: list = list(locs)
    for it in range(max_iterations + 1):
        if it:
            new = _admm_round(movers, {key: Zbar[key[1]] - u for key, u in U.items() if key[0] in movers},
                              problems, times, cpu)
            new = {key: RELAXATION * z + (1.0 - RELAXATION) * Zbar[key[1]] for key, z in new.items()}
            wish = {(lab, k): new[(_other(k, lab), k)] + U[(_other(k, lab), k)]
                    for lab, loc in kept.items() for k in loc.keys}
            decided = _admm_round(kept, wish, problems, times, cpu)
            for k in free:
                if k[0] in kept or k[1] in kept:
                    Zbar[k] = decided[(k[0] if k[0] in kept else k[1], k)]
                else:
                    Zbar[k] = 0.5 * (new[(k[0], k)] + U[(k[0], k)] + new[(k[1], k)] + U[(k[1], k)])
            for (lab, k), z in new.items():
                U[(lab, k)] += z - Zbar[k]
        if it % CHECK_EVERY and it != max_iterations:
            continue
        S, failing = _check_round(locs, Zbar, problems, times, cpu)
        if not failing:
            return _Run(S, {k: Zbar[k] for k in free}, it, times, cpu, [])
    return _Run({}, {}, max_iterations, times, cpu, failing)


def _other(key: tuple, lab):
    return key[1] if key[0] == lab else key[0]


def _views(loc: LocalLmi, Zs: dict) -> list[np.ndarray]:
    return [view(Zs[k], k, loc.label, pf) for k, pf in zip(loc.keys, loc.p_first)]


def _admm_round(locs: dict, targets: dict, problems: LocalProblems, times: dict, cpu: dict) -> dict:
    """Each area's consensus step towards ``targets[(label, tie)]``; its new copies (tie orientation)."""
    new = {}
    for lab, loc in locs.items():
        tic, c0 = time.perf_counter(), time.process_time()
        target = {k: targets[(lab, k)] for k in loc.keys}
        out = problems.consensus_step(loc, np.concatenate([np.zeros(0)] + [coeffs(V) for V in _views(loc, target)]))
        off = 0
        for k, pf, size in zip(loc.keys, loc.p_first, loc.sizes):
            nk = size * (size + 1) // 2
            W = sym(out[1][off:off + nk], size) if out is not None else view(target[k], k, lab, pf)
            new[(lab, k)] = unview(W, k, lab, pf)
            off += nk
        times[lab] += time.perf_counter() - tic
        cpu[lab] += time.process_time() - c0
    return new


def _check_round(locs: dict, Zbar: dict, problems: LocalProblems, times: dict, cpu: dict) -> tuple[dict, list]:
    S, failing = {}, []
    for lab, loc in locs.items():
        tic, c0 = time.perf_counter(), time.process_time()
        W = _views(loc, Zbar)
        if loc.fixed_S is not None:
            Sn = loc.fixed_S
        else:
            s = problems.check_step(loc, gamma_vector(loc, W))
            Sn = sym(s, loc.n) if s is not None else None
        if Sn is not None and local_min_eig(loc, Sn, W) > 0:
            S[lab] = Sn
        else:
            failing.append(lab)
        times[lab] += time.perf_counter() - tic
        cpu[lab] += time.process_time() - c0
    return S, failing


# --------------------------------------------------------------------------- designs
def _same(sub: Subsystem, ref: Subsystem) -> bool:
    arrays = ("A", "B", "Q", "R", "H", "state_bound", "input_bound")
    if any(not np.array_equal(getattr(sub, f), getattr(ref, f)) for f in arrays):
        return False
    return sub.coupling.keys() == ref.coupling.keys() and all(
        np.array_equal(np.asarray(sub.coupling[j], dtype=float), np.asarray(ref.coupling[j], dtype=float))
        for j in sub.coupling)


def _ties(subs: dict, keys: dict, active: set, old: DistributedDesign | None, scale: float) -> tuple[dict, set]:
    """Warm starts (normalized) of the ties touching an active area, which are all free."""
    Z, free = {}, set()
    for k in keys.values():
        if not (k[0] in active or k[1] in active):
            continue
        free.add(k)
        if old is not None and k in old.Z:
            Z[k] = old.Z[k] / scale
        elif k[0] in active and k[1] in active:
            size = subs[k[0]].H.shape[0] + subs[k[1]].H.shape[0]
            Z[k] = np.zeros((size, size))
        else:
            raise LmiInputError(f"tie {k!r} is new but subsystem {k[0] if k[1] in active else k[1]!r} is not "
                                "redesigned; redesign both ends of a new tie")
    return Z, free


def _run_design(subs: dict, nbrs: dict, active: list, old: DistributedDesign | None, eps: float,
                rho: float, scale: float, max_iterations: int, rung: tuple[float, float],
                spent: dict | None = None) -> DistributedDesign:
    """Redesign ``active``; their kept neighbours only re-check their LMI (2) with S_k, K_k fixed.

    The ties touching an active area are free (the kept end accepts a new Z_e only if its
    own LMI still holds with its unchanged S_k); every other tie and ingredient is kept.
    ``spent`` accumulates rounds and per-area times over the rungs of a ladder (also on failure).
    """
    labels, act = tuple(subs), set(active)
    keys = tie_keys(labels, nbrs, old)
    for lab in labels:
        if lab not in act and (old is None or lab not in old.S or not _same(subs[lab], old.subsystems[lab])):
            raise LmiInputError(f"subsystem {lab!r} is not redesigned but has no design or its data changed; "
                                "redesign it too")
    K = {lab: (local_lqr(lab, subs[lab], scale, *rung) if lab in act else old.K[lab]) for lab in labels}
    Z, free = _ties(subs, keys, act, old, scale)
    checkers = [lab for lab in labels if lab not in act and any(j in act for j in nbrs[lab])]
    locs = {lab: local_lmi(lab, subs, nbrs, keys, K[lab], eps, scale) for lab in labels if lab in act}
    for lab in checkers:
        fixed = {k: old.Z[k] / scale for k in (keys[frozenset((lab, j))] for j in nbrs[lab]) if k not in free}
        locs[lab] = local_lmi(lab, subs, nbrs, keys, K[lab], eps, scale, fixed_S=old.S[lab] / scale,
                              fixed_Z=fixed)
    run = _consensus(locs, Z, free, LocalProblems(rho), max_iterations)
    spent = {"rounds": 0, "times": {}, "cpu": {}} if spent is None else spent
    spent["rounds"] += run.iterations
    for lab in run.times:
        spent["times"][lab] = spent["times"].get(lab, 0.0) + run.times[lab]
        spent["cpu"][lab] = spent["cpu"].get(lab, 0.0) + run.cpu_times[lab]
    if run.failing:
        raise LmiNumericalError(
            f"no certified local design after {run.iterations} consensus rounds: the local LMI of "
            f"subsystem(s) {run.failing[:10]!r} stays infeasible with the neighbours' tie matrices")
    S = {lab: (run.S[lab] * scale if lab in act else old.S[lab]) for lab in labels}
    Zout = {k: (run.Z[k] * scale if k in free else old.Z[k]) for k in keys.values()}
    levels = {lab: (area_level(subs[lab], S[lab], K[lab]) if lab in act else old.levels[lab]) for lab in labels}
    design = DistributedDesign(
        labels=labels, S=S, K=K, Z=Zout, levels=levels, network_level=min(levels.values()),
        area_times={lab: spent["times"].get(lab, 0.0) for lab in labels},
        area_cpu_times={lab: spent["cpu"].get(lab, 0.0) for lab in labels}, iterations=spent["rounds"],
        redesigned=tuple(lab for lab in labels if lab in act), checked=tuple(checkers), scale=scale,
        eps=eps, rho=rho, subsystems=subs, gain_weight=rung[0], input_weight=rung[1])
    design.certificate = certify_global(design)
    if not design.certificate.passed:
        raise LmiNumericalError("the assembled design failed its global certificate: "
                                + "; ".join(design.certificate.failures))
    return design


def _scale_of(subs: dict) -> float:
    return max(max(float(np.abs(s.Q).max(initial=0.0)), float(np.abs(s.R).max(initial=0.0))) for s in subs.values())


def design_distributed(subsystems: Mapping, *, eps: float = DEFAULT_EPS, rho: float = DEFAULT_RHO,
                       max_iterations: int = 150, scale: float | None = None,
                       gain_ladder: Iterable = GAIN_LADDER, rung_rounds: int = RUNG_ROUNDS) -> DistributedDesign:
    """Design block-diagonal S, K from local problems (own and neighbours' data only).

    Gain ladder: if the consensus certifies nothing within ``rung_rounds`` rounds, every area
    recomputes its gain with the next rung (w, r) of ``gain_ladder``: w on its non-output
    states (:func:`lmi._distributed_local.gain_weights`), R scaled by r; the consensus
    restarts from Z = 0 (a network-wide flag, like the stop flag). The last rung gets the rest of ``max_iterations``;
    rounds and per-area times count every rung.

    Parameters
    ----------
    subsystems : mapping of label to Subsystem
        In state order; the ties are the pairs with a coupling in either direction.
    eps : float
        Contraction margin of the certified decrease (1), 0 <= eps < 1.
    rho : float
        Consensus penalty (in units of the normalized problems).
    max_iterations : int
        Consensus rounds before giving up.
    scale : float, optional
        Normalization of Q, R (default their largest entry); kept by :func:`redesign`.
    gain_ladder : iterable of (float, float) or float
        Rungs (w, r), w in (0, 1], r > 0, tried in turn; a number w is the rung (w, 1).
    rung_rounds : int
        Rounds each rung but the last gets.

    Returns
    -------
    DistributedDesign
        With a passed :class:`GlobalCertificate`.

    Raises
    ------
    LmiInputError
        Malformed data (the message names the subsystem and field).
    LmiInfeasibleError
        A subsystem is not stabilizable by its own input, or a bound is not positive.
    LmiNumericalError
        No certified design within ``max_iterations`` rounds.
    """
    if not 0.0 <= eps < 1.0:
        raise LmiInputError(f"eps must be in [0, 1), got {eps!r}")
    if not rho > 0 or not max_iterations >= 0:
        raise LmiInputError(f"rho must be > 0 and max_iterations >= 0, got {rho!r}, {max_iterations!r}")
    ladder = _rungs(gain_ladder)
    if not rung_rounds >= 1:
        raise LmiInputError(f"rung_rounds must be >= 1, got {rung_rounds!r}")
    subs, nbrs = validated(subsystems)
    scale = _scale_of(subs) if scale is None else float(scale)
    return _ladder(subs, nbrs, eps, rho, scale, max_iterations, ladder, rung_rounds)


def _rungs(gain_ladder) -> tuple[tuple[float, float], ...]:
    """The ladder as rungs (w, r); LmiInputError unless non-empty with w in (0, 1], r > 0."""
    try:
        ladder = tuple((float(g), 1.0) if np.ndim(g) == 0 else (float(g[0]), float(g[1])) for g in gain_ladder)
        bad = not ladder or not all(0.0 < w <= 1.0 and r > 0.0 for w, r in ladder)
    except (TypeError, ValueError, IndexError):
        bad, ladder = True, gain_ladder
    if bad:
        raise LmiInputError(f"gain_ladder must be non-empty rungs (w, r) with w in (0, 1] and r > 0 (or numbers w), "
                            f"got {ladder!r}")
    return ladder


def _ladder(subs: dict, nbrs: dict, eps: float, rho: float, scale: float, max_iterations: int,
            ladder: tuple, rung_rounds: int) -> DistributedDesign:
    """First design of every area, rung after rung of the gain ladder (see :func:`design_distributed`)."""
    spent: dict = {"rounds": 0, "times": {}, "cpu": {}}
    for rung in ladder[:-1]:
        try:
            return _run_design(subs, nbrs, list(subs), None, eps, rho, scale,
                               min(rung_rounds, max_iterations - spent["rounds"]), rung, spent)
        except LmiNumericalError:
            continue  # the next rung, with the rounds left
    try:
        return _run_design(subs, nbrs, list(subs), None, eps, rho, scale, max_iterations - spent["rounds"],
                           ladder[-1], spent)
    except LmiNumericalError as exc:
        raise LmiNumericalError(f"{exc} (local gain rungs (w, r) tried: {ladder!r}; {spent['rounds']} rounds "
                                "in all)") from exc


def redesign(design: DistributedDesign, subsystems: Mapping, areas: Iterable,
             max_iterations: int = 100) -> DistributedDesign:
    """Redo only ``areas`` for new data; every other S_i, K_i and level is kept bit for bit.

    The kept neighbours of a redesigned area take part only by re-checking their LMI (2)
    with their own S_k, K_k fixed while the tie matrices to it are agreed again; ties
    between two kept areas keep their Z_e. A kept area's data must be unchanged and a new
    tie needs both ends redesigned (:class:`LmiInputError` otherwise).
    """
    subs, nbrs = validated(subsystems)
    active = [lab for lab in subs if lab in set(areas)]
    unknown = [a for a in areas if a not in subs]
    if unknown:
        raise LmiInputError(f"redesign: unknown subsystem(s) {unknown!r}")
    return _run_design(subs, nbrs, active, design, design.eps, design.rho, design.scale, max_iterations,
                          (design.gain_weight, design.input_weight))


def check_plug_in(design: DistributedDesign, subsystems: Mapping, label,
                  max_iterations: int = 100, min_level: float = 0.0) -> PlugInDecision:
    """Whether ``label`` may join: redesign it and its neighbours only, or refuse with a reason.

    ``subsystems`` is the network with the new subsystem (its neighbours' data updated for
    the new ties). Accepted iff the local designs of {label} and its neighbours are found
    (the rest of the network kept as is), the assembled design passes the global
    certificate and the network level stays >= ``min_level``. A refusal is not a proof that
    no design exists: it says this local method cannot certify the joined network.
    """
    tic = time.perf_counter()
    subs, nbrs = validated(subsystems)
    if label not in subs or label in design.S:
        raise LmiInputError(f"plug-in of {label!r}: it must be new (absent from the design) and in the data")
    active = [lab for lab in subs if lab == label or lab in set(nbrs[label])]
    try:
        new = _run_design(subs, nbrs, active, design, design.eps, design.rho, design.scale, max_iterations,
                          (design.gain_weight, design.input_weight))
    except (LmiInfeasibleError, LmiNumericalError) as exc:
        return PlugInDecision(False, f"refused: {exc}", tuple(active), None, time.perf_counter() - tic)
    if not new.network_level >= min_level:
        return PlugInDecision(False, f"refused: the network terminal level would drop to {new.network_level:.3g} "
                              f"< {min_level:.3g}", tuple(active), None, time.perf_counter() - tic)
    return PlugInDecision(True, "certified", tuple(active), new, time.perf_counter() - tic)


def check_unplug(design: DistributedDesign, subsystems: Mapping, label,
                 max_iterations: int = 100) -> PlugInDecision:
    """Remove ``label``: its neighbours keep their design if their local check passes, else redesign.

    ``subsystems`` is the network without ``label`` (its former neighbours' data updated).
    Each former neighbour checks its local LMI (2) with its current S_i, K_i, the new data
    and its remaining ties (dense eigenvalues); only those that fail are redesigned.
    """
    tic = time.perf_counter()
    subs, nbrs = validated(subsystems)
    if label in subs or label not in design.S:
        raise LmiInputError(f"unplug of {label!r}: it must be in the design and absent from the data")
    former = [j for j in design.labels if j != label and any(label in k and j in k for k in design.Z)]
    keys = tie_keys(tuple(subs), nbrs, design)
    must = []
    for j in former:
        loc = local_lmi(j, subs, nbrs, keys, design.K[j], design.eps, design.scale)
        W = [view(design.Z[k] / design.scale, k, j, pf) if k in design.Z else None
             for k, pf in zip(loc.keys, loc.p_first)]
        if any(w is None for w in W) or not local_min_eig(loc, design.S[j] / design.scale, W) > 0:
            must.append(j)
    kept_design = replace(design, S={k: v for k, v in design.S.items() if k != label},
                          subsystems={k: (subs[k] if k in former and k not in must else v)
                                      for k, v in design.subsystems.items() if k != label})
    try:
        new = _run_design(subs, nbrs, must, kept_design, design.eps, design.rho, design.scale, max_iterations,
                          (design.gain_weight, design.input_weight))
    except (LmiInfeasibleError, LmiNumericalError) as exc:
        return PlugInDecision(False, f"the remaining network could not be certified: {exc}", tuple(must), None,
                              time.perf_counter() - tic)
    return PlugInDecision(True, "certified", tuple(must), new, time.perf_counter() - tic)
