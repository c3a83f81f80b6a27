"""Refinement to convergence in the time step (issue 22): the search's plans re-solved at tau/2, tau/4, ...

The search runs at the config's step tau.  A saccade of the model lasts 50-120 ms, 3-6 steps at the
default tau 0.02 s, so its start and end, and with them the leads (when the gaze leaves a gate before
its hand passes), are quantised to the step: at tau 0.02 the default scene's leads were 0.04-0.07 s off
the model's converged prediction and its cost 0.6% low.  So after the search, the best plan and the
near-optimal band's plans are re-solved at finer steps, each level halving tau and doubling N (same
horizon), until between the last two levels the best plan's leads move by less than `lead_tol_s` and
its cost by less than `cost_tol` (relative), or `max_levels` halvings were made.  The finest level's
best plan is the result; `DiscretisationRecord` says what happened at every level.

Warm start.  The controls are the per-step displacements of the hands and the gaze (model.dynamics:
position_{k+1} = position_k + u_k), so a plan is resampled as positions in time: the coarse plan's
positions (the cumulative sums of its controls) are interpolated linearly at the fine times and the
fine controls are their differences (`resample_controls`).  This is exact with respect to the
dynamics (the fine rollout passes through the coarse plan's positions at the coarse times, so its
gaze visits the same places at the same times); halving a step it splits each displacement into two
equal halves.  Resampling the controls themselves (e.g. repeating u_k) would double every distance
travelled.

Error estimate.  With costs J_l at tau_l = tau_0 / 2^l converging as J* + c tau^p, the error of the
finest level is about (J_L - J_{L-1}) / (2^p - 1) (Richardson); p is estimated from the last three
levels when there are three and the ratio is sensible, else p = 1 (the discretisation is first order:
Euler steps of the belief, rectangle-rule cost integrals).  A lead is read off the step grid (the end
of a fixation is a sample time), so its error is the larger of its Richardson estimate and half the
finest step.

This module knows the problem and the solver, not the config: `refine` takes a `level_solver` that
builds the problem and its local solver at a given (tau, N) (pipeline.solve builds them from the settings).
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Callable

import numpy as np

from ..analysis.metrics import analyse
from ..model import layout
from ..problem import EyeHandProblem
from ..solvers.result import SolverResult
from .stages import StartRunner, best_index
from .starts import SearchResult

__all__ = ["RefineOptions", "LevelRecord", "DiscretisationRecord", "Refinement", "resample_controls",
           "plan_numbers", "band_indices", "richardson", "refine"]

GATE_NAMES = ("left", "right")
# Bounds of a Richardson order estimated from three levels; outside them (a pre-asymptotic or
# noisy sequence) p = 1, the scheme's formal order, is used instead.
ORDER_BOUNDS = (0.5, 4.0)


@dataclass(frozen=True)
class RefineOptions:
    """The stopping rule: at most `max_levels` halvings of tau; stop when between the last two
    levels every lead moved by < lead_tol_s and the cost by < cost_tol (relative).  After a level
    that is not the last, only the band's plans within `carry_within` (relative) of that level's
    best cost are carried to the next level (1.0: all of them); see `refine`.  `min_levels`: go on
    to at least this many halvings even when the rule holds earlier (a second plan refined to the
    step of a first, e.g. the closed loop's certainty-equivalent plan to its belief plan's)."""

    max_levels: int
    lead_tol_s: float
    cost_tol: float
    carry_within: float = 1.0
    min_levels: int = 0


@dataclass
class LevelRecord:
    """One level: its step, the reported plan's cost, leads, fixation order and status there, and
    over the level's band: how many plans were solved, their iterations, the time it took."""

    level: int
    tau: float
    N: int
    cost: float
    leads_s: dict
    fixation_order: list
    gates_passed: dict
    status: str
    plans: int
    iterations: list
    time_s: float
    carried: int | None = None  # of the level's band, the plans solved at the next level (None: the last level)


@dataclass
class DiscretisationRecord:
    """summary.json's `discretisation`: every level, the estimated error of the reported numbers
    (the finest level's), and whether the stopping rule was met (else the cap stopped it)."""

    levels: list[LevelRecord]
    converged: bool
    cost_error: float | None = None          # absolute, Richardson
    cost_error_rel: float | None = None
    cost_order: float | None = None          # the p used
    cost_extrapolated: float | None = None
    lead_error_s: dict = field(default_factory=dict)
    lead_tol_s: float | None = None
    cost_tol: float | None = None
    max_levels: int | None = None
    search_best: dict = field(default_factory=dict)  # the search's best plan at its step (level 0 is the reported plan's)
    search_tau: float | None = None          # the search's step (the config's horizon.tau, N); the reported plan's
    search_N: int | None = None              # step is the finest level's
    carry_within: float | None = None
    # the band's plans not carried to a finer level (refine's carry rule): each with the level where
    # it was last solved, its tau, cost (relative to that level's best), leads and fixation order
    not_carried: list = field(default_factory=list)
    warm_start: str = "positions resampled linearly in time, controls their differences"

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class Refinement:
    """What `refine` returns: the record, the finest level's problem and its plans as a
    SearchResult (the starts are the search's, the results the finest level's), for the
    near-optimal band at that level."""

    record: DiscretisationRecord
    problem: EyeHandProblem
    search: SearchResult


def resample_controls(U: np.ndarray, tau: float, fine_tau: float, fine_N: int) -> np.ndarray:
    """Displacement controls (fine_N, 6) at step fine_tau from controls U (N, 6) at step tau: the
    positions (cumulative sums of U, from 0) interpolated linearly at the fine times, differenced
    (module docstring)."""
    U = np.asarray(U, dtype=float)
    positions = np.vstack([np.zeros((1, U.shape[1])), np.cumsum(U, axis=0)])
    t = np.arange(U.shape[0] + 1) * tau
    t_fine = np.minimum(np.arange(fine_N + 1) * fine_tau, t[-1])
    fine = np.column_stack([np.interp(t_fine, t, positions[:, c]) for c in range(U.shape[1])])
    return np.diff(fine, axis=0)


def plan_numbers(problem: EyeHandProblem, result: SolverResult) -> dict:
    """The reported numbers of a plan: cost, each gate's lead, fixation order, gates passed."""
    mean, _ = problem.split(result.X)
    m = analyse({"t": problem.times(), "mean": mean, "fovea_radius": problem.params.eta})
    return {"cost": float(result.cost), "leads_s": {g: m["gaze_lead_s"][g]["lead_s"] for g in GATE_NAMES},
            "fixation_order": m["fixation_order"], "gates_passed": m["gates_passed"]}


def band_indices(problem: EyeHandProblem, search: SearchResult, within: float) -> list[int]:
    """The search's best plan, then its other converged plans within `within` of the best cost,
    distinct by fixation order and leads (to 1 ms): the near-optimal band's plans, cheapest first."""
    best = search.result.cost
    out, seen = [search.best], set()
    for i in sorted(range(len(search.results)), key=lambda i: search.results[i].cost):
        res = search.results[i]
        if not res.converged or res.cost > best + within * abs(best):
            continue
        nums = plan_numbers(problem, res)
        key = (tuple(nums["fixation_order"]), tuple(None if v is None else round(v, 3) for v in nums["leads_s"].values()))
        if key not in seen:
            seen.add(key)
            out += [i] if i != search.best else []
    return out


def _moved(a: dict, b: dict, opts: RefineOptions) -> bool:
    """True if one plan's leads or cost (plan_numbers at two levels) moved by the tolerances or more
    (a lead that appears or vanishes has moved)."""
    for g in GATE_NAMES:
        la, lb = a["leads_s"][g], b["leads_s"][g]
        if (la is None) != (lb is None) or (la is not None and abs(la - lb) >= opts.lead_tol_s):
            return True
    return abs(b["cost"] - a["cost"]) >= opts.cost_tol * abs(b["cost"])


def richardson(values: list[float]) -> tuple[float | None, float | None, float | None]:
    """(error of the last value, the order p used, the extrapolated value) of a sequence at steps
    halving each time (module docstring); None for fewer than two values."""
    if len(values) < 2:
        return None, None, None
    d1 = values[-1] - values[-2]
    p = 1.0
    if len(values) >= 3:
        d0 = values[-2] - values[-3]
        if d0 != 0.0 and d1 != 0.0 and d0 * d1 > 0:
            est = math.log2(abs(d0 / d1))
            if ORDER_BOUNDS[0] <= est <= ORDER_BOUNDS[1]:
                p = est
    corr = d1 / (2.0 ** p - 1.0)
    return abs(corr), p, values[-1] + corr


def _lead_errors(levels: list[LevelRecord]) -> dict:
    out = {}
    for g in GATE_NAMES:
        vals = [lv.leads_s[g] for lv in levels]
        if vals[-1] is None or any(v is None for v in vals[-3:]):
            out[g] = None
            continue
        err, _, _ = richardson([v for v in vals[-3:]])
        out[g] = max(err or 0.0, 0.5 * levels[-1].tau)
    return out


def _numbers(problem: EyeHandProblem, result: SolverResult) -> dict:
    return {**plan_numbers(problem, result), "status": result.status}


class _Band:
    """The plans followed through the levels: each plan's numbers per level (`history`), the ones
    still in the band (`active`), their latest results."""

    def __init__(self, problem: EyeHandProblem, search: SearchResult, plans: list[int]):
        self.starts = {i: search.starts[i] for i in plans}
        self.results = {i: search.results[i] for i in plans}
        self.history = {i: [_numbers(problem, search.results[i])] for i in plans}
        self.active = list(plans)
        self.levels = [(problem.params.tau, problem.N, [search.results[i].iterations for i in plans], 0.0)]
        self.carried: list[int] = [len(plans)]  # level 0's band is carried whole (its ranking is the coarsest)
        self.not_carried: list[dict] = []

    def best(self) -> int:
        return self.active[best_index([self.results[i] for i in self.active])]

    def update(self, problem: EyeHandProblem, results: list[SolverResult], within: float, t: float):
        """Record a level's results; keep in the band the converged plans within `within` of the
        level's best, one per fixation order and leads (to 1 ms) and cost (to 1e-7)."""
        for i, r in zip(self.active, results):
            self.results[i] = r
            self.history[i].append(_numbers(problem, r))
        self.levels.append((problem.params.tau, problem.N, [r.iterations for r in results], t))
        best = self.results[self.best()].cost
        keep, seen = [], set()
        for i in sorted(self.active, key=lambda i: self.results[i].cost):
            n, r = self.history[i][-1], self.results[i]
            key = (tuple(n["fixation_order"]), tuple(None if v is None else round(v, 3) for v in n["leads_s"].values()),
                   round(n["cost"] / abs(best), 7))
            if (r.converged and r.cost <= best + within * abs(best) and key not in seen) or i == self.best():
                seen.add(key)
                keep.append(i)
        self.active = [i for i in self.active if i in keep]

    def carry(self, within: float, names: list[str]):
        """Keep in the band only the plans within `within` (relative) of the level's best cost (the
        best itself always); the others are listed in `not_carried` with their numbers here."""
        b = self.best()
        best, level = self.results[b].cost, len(self.levels) - 1
        carried = [i for i in self.active if i == b or self.results[i].cost <= best + within * abs(best)]
        tau = self.levels[-1][0]
        for i in self.active:
            if i not in carried:
                n = self.history[i][-1]
                self.not_carried.append({"start": names[i], "level": level, "tau": tau, "cost": n["cost"],
                                         "cost_rel_best": n["cost"] / best - 1.0, "leads_s": n["leads_s"],
                                         "fixation_order": n["fixation_order"]})
        self.carried.append(len(carried))
        self.active = carried

    def record(self, i: int) -> list[LevelRecord]:
        """The levels as plan i saw them."""
        carried = self.carried + [None] * (len(self.levels) - len(self.carried))
        return [LevelRecord(lv, tau, N, n["cost"], n["leads_s"], n["fixation_order"], n["gates_passed"],
                            n["status"], len(its), its, t, c)
                for lv, (n, (tau, N, its, t), c) in enumerate(zip(self.history[i], self.levels, carried))]


def _finish(levels: list[LevelRecord], converged: bool, opts: RefineOptions, search_best: dict,
            not_carried: list) -> DiscretisationRecord:
    err, p, extra = richardson([lv.cost for lv in levels])
    return DiscretisationRecord(levels, converged, err, None if err is None else err / abs(levels[-1].cost), p, extra,
                                _lead_errors(levels) if len(levels) > 1 else {}, opts.lead_tol_s, opts.cost_tol,
                                opts.max_levels, search_best, levels[0].tau, levels[0].N, opts.carry_within,
                                not_carried)


def refine(problem: EyeHandProblem, search: SearchResult, plans: list[int], opts: RefineOptions,
           level_solver: Callable[[float, int], tuple[EyeHandProblem, Callable]], workers: int = 0,
           executor=None, echo=print, within: float = 0.01) -> Refinement:
    """Re-solve the search's `plans` (indices; the first is the search's best) at tau/2, tau/4, ...
    until the stopping rule of `opts` holds for the level's best plan against its own numbers at
    the level before (module docstring).  Each level's plans are warm-started from their previous
    level's, solved in parallel on `executor` (or `workers` forked processes); after each level
    the band keeps the plans within `within` of its best (distinct ones), and when a finer level
    follows, only those within `opts.carry_within` of the best are solved there (the others are
    listed in the record's `not_carried`): after level 1 the ranking no longer changes by more
    than a few tenths of a percent per level (docs/convergence.md), while level 0's, at the
    search's step, does, so level 0's band is carried whole.  `level_solver(tau, N)` builds the
    problem at that step and its local solver U0 -> SolverResult."""
    band = _Band(problem, search, plans)
    search_best = {"start": search.start.name, **band.history.get(search.best, [_numbers(problem, search.result)])[0]}
    converged = False
    for level in range(1, opts.max_levels + 1):
        t0 = time.perf_counter()
        tau, N = problem.params.tau / 2, problem.N * 2
        fine, solve = level_solver(tau, N)
        if fine.certainty_equivalent != problem.certainty_equivalent:  # the plan must stay the same task's
            raise ValueError(f"refine: level {level}'s problem is {'not ' * problem.certainty_equivalent}certainty "
                             "equivalent, the plan's is" + " not" * (not problem.certainty_equivalent))
        starts = [replace(band.starts[i], U0=resample_controls(band.results[i].U, problem.params.tau, tau, N))
                  for i in band.active]
        with StartRunner(solve, workers, executor) as runner:
            results = runner.solve_all(starts)
        problem, solved = fine, len(starts)
        band.update(problem, results, within, time.perf_counter() - t0)
        b = band.best()
        now, before = band.history[b][-1], band.history[b][-2]
        echo(f"  refine level {level}: tau {tau:g} s, N {N}, {solved} plans ({len(band.active)} kept), best "
             f"{search.starts[b].name}: cost {now['cost']:.6g} ({band.results[b].status}), leads "
             + ", ".join(f"{g} {_fmt(now['leads_s'][g])}" for g in GATE_NAMES) + f"; {band.levels[-1][3]:.1f} s")
        converged = not _moved(before, now, opts)
        if converged and level >= opts.min_levels:
            break
        if level < opts.max_levels:
            band.carry(opts.carry_within, [s.name for s in search.starts])
    b = band.best()
    levels = band.record(b)
    refined = SearchResult([band.starts[i] for i in band.active], [band.results[i] for i in band.active],
                           band.active.index(b), sum(lv.time_s for lv in levels))
    return Refinement(_finish(levels, converged, opts, search_best, band.not_carried), problem, refined)


def _fmt(v) -> str:
    return "none" if v is None else f"{v:.3f} s"


assert layout.NU == 6  # resample_controls: all six controls are displacements of positions
