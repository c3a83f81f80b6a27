"""The outer search that finds the task's optimum among the local minima of the belief problem.

Local solvers keep the qualitative shape of their initial guess (docs/model.md): from a still gaze the
eye never moves, a saccade stays near the time the guess put it, a hand that starts around a gate
stays around it.  So the search works in three stages, each solving many starts with a local
solver on all cores, and keeps the cheapest converged plan:

1. schedules: the plain still-gaze start, and one start per gaze order x lead time x target
   delay, hands through their gates (plus `search.init`, a start read from a file);
2. routes: the best schedule with the other hand routes of `search.routes` (straight to the
   target, around a gate on either side), so that a plan whose hands go around competes;
3. timing: the jump times of the best `search.refine_plans` plans are decision variables of a
   pattern search (each evaluation a local solve warm-started from the plan's hands, with the
   gaze moved to the new times) at the steps `search.refine_steps_s`, so that the reported
   timing is the best one found, not the one a guess put there.

Every plan evaluated is kept, so that what lies within 1% of the best can be reported.

For the full belief, whose local solves cost ~100 times more, `run_surrogate_search` runs the three
stages on a cheap stand-in (the marginal problem: the correlations dropped) and re-solves its best
plans, one per order and routes, on the full problem (`search.surrogate`).
"""
from __future__ import annotations

import functools
import itertools
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from .executors import LocalExecutor
from .guesses import ORDER_TOKENS, gate_midpoints, hand_paths, initial_guess
from .model import layout
from .problem import EyeHandProblem
from .solvers.result import SolverResult

__all__ = ["ORDER_TOKENS", "SearchOptions", "Start", "SearchResult", "build_starts", "route_starts", "run_search",
           "starts_summary", "given_start", "random_starts", "StartRunner", "Search"]

THROUGH = ("through", "through")


@dataclass(frozen=True)
class SearchOptions:
    """What the search's stages take (the config's `search` section, read once by
    pipeline.settings): the gaze orders x lead times x target delays of stage 1 and the minimum
    dwell between jumps and the saccade's duration of every guess; the hand routes of stage 2;
    the plans, steps and budget of the timing stage 3; the plain still-gaze start; and how many of
    a surrogate search's plans are re-solved."""

    orders: tuple[tuple[str, ...], ...]
    lead_times_s: tuple[float, ...]
    target_delays_s: tuple[float, ...]
    min_dwell_s: float
    saccade_s: float
    routes: tuple[tuple[str, str], ...]
    refine_plans: int
    refine_steps_s: tuple[float, ...]
    refine_max_solves: int
    include_plain: bool
    surrogate_plans: int


@dataclass(frozen=True)
class Start:
    """An initial guess: its gaze schedule ((jump time s, element label), ...), hand routes
    (left hand, right hand), the stage that made it, and its controls U0 (N, 6)."""

    name: str
    schedule: tuple[tuple[float, str], ...]
    routes: tuple[str, str]
    stage: str  # plain | schedule | init | route | timing | warm_start | surrogate
    U0: np.ndarray = field(repr=False)

    @property
    def key(self) -> tuple:
        return (self.schedule, self.routes, self.stage == "init")


@dataclass
class SearchResult:
    """Every start solved (in the order solved), its result, and the index of the best."""

    starts: list[Start]
    results: list[SolverResult]
    best: int
    wall_time_s: float
    surrogate: "SearchResult | None" = None  # the stand-in's own search (run_surrogate_search)

    @property
    def result(self) -> SolverResult:
        return self.results[self.best]

    @property
    def start(self) -> Start:
        return self.starts[self.best]


def given_start(name: str, U0: np.ndarray) -> Start:
    """A start that is not built from a schedule: a warm start, search.init, the plain guess."""
    return Start(name, (), THROUGH, name, np.asarray(U0, dtype=float))


def gate_crossing_times(problem: EyeHandProblem) -> dict[str, float]:
    """When each hand reaches its gate's level on the through-the-gates guess (seconds)."""
    tau = problem.params.tau
    h1, h2 = hand_paths(problem.scene, problem.N)
    mid = gate_midpoints(problem.scene)
    out = {}
    for gate, path in (("left", h1), ("right", h2)):
        k = int(np.argmax(path[:, 1] >= mid[gate][1]))
        out[gate] = k * tau
    return out


def _resolve(token: str, crossing: dict[str, float]) -> str:
    first, second = sorted(crossing, key=crossing.get)
    return {"first_gate": f"{first}_gate", "second_gate": f"{second}_gate"}.get(token, token)


def schedule_points(problem: EyeHandProblem) -> dict[str, np.ndarray]:
    """The point each schedule label sends the gaze to: gate midpoints and the target."""
    points = {f"{g}_gate": p for g, p in gate_midpoints(problem.scene).items()}
    points["target"] = np.asarray(problem.scene.target, dtype=float)
    return points


def schedule_name(schedule, routes=THROUGH) -> str:
    name = "-".join(f"{lab}@{t:.2f}" for t, lab in schedule) or "still"
    return name if routes == THROUGH else f"{name} hands {routes[0]}/{routes[1]}"


def make_start(problem: EyeHandProblem, schedule, routes, stage: str, options: SearchOptions,
               hands_U: np.ndarray | None = None) -> Start:
    """A start from a schedule and routes; hands_U (N, 4) replaces the routes' hand controls
    (a warm start from a solved plan's hands)."""
    sc, N, tau = problem.scene, problem.N, problem.params.tau
    points = schedule_points(problem)
    U0 = initial_guess(sc, N, tau, [(t, points[lab]) for t, lab in schedule], routes,
                       options.saccade_s)
    if hands_U is not None:
        U0[:, :4] = hands_U
    name = "plain" if stage == "plain" else schedule_name(schedule, routes)
    return Start(name, tuple(schedule), tuple(routes), stage, U0)


def _clip_schedule(times, labels, options: SearchOptions, horizon, tau):
    out, t_prev = [], -np.inf
    for t, lab in zip(times, labels):
        t = float(np.clip(max(t, t_prev + options.min_dwell_s), tau, horizon - 2 * tau))
        out.append((round(t, 6), lab))
        t_prev = t
    return tuple(out)


def build_starts(problem: EyeHandProblem, options: SearchOptions, init_U0: np.ndarray | None = None) -> list[Start]:
    """Stage 1: the plain start (still gaze), one start per order x lead time x target delay
    (hands through their gates), and the start read from `search.init` if given.

    A gate is entered `lead` seconds before its hand reaches it on the guess (never earlier than
    `min_dwell` after the previous jump); the target `target_delay` after the hand of the last gate
    visited passed it.
    """
    N, tau = problem.N, problem.params.tau
    crossing = gate_crossing_times(problem)
    starts = []
    if options.include_plain:
        starts.append(make_start(problem, (), THROUGH, "plain", options))
    if init_U0 is not None:
        starts.append(given_start("init", init_U0))
    for order, lead, delay in itertools.product(options.orders, options.lead_times_s,
                                                options.target_delays_s):
        labels = [_resolve(tok, crossing) for tok in order]
        times, last_gate_time = [], 0.0
        for label in labels:
            if label == "target":
                times.append(last_gate_time + delay)
            else:
                last_gate_time = crossing[label.split("_")[0]]
                times.append(last_gate_time - lead)
        schedule = _clip_schedule(times, labels, options, N * tau, tau)
        starts.append(make_start(problem, schedule, THROUGH, "schedule", options))
    return unique_starts(starts)


def route_starts(problem: EyeHandProblem, schedule, options: SearchOptions) -> list[Start]:
    """Stage 2: the schedule with every hand-route pair of `search.routes` but through/through."""
    return [make_start(problem, schedule, tuple(r), "route", options)
            for r in options.routes if tuple(r) != THROUGH]


def unique_starts(starts: list[Start], seen: set | None = None) -> list[Start]:
    """Starts with a schedule and routes not seen before (each is solved once)."""
    seen = set() if seen is None else seen
    out = []
    for s in starts:
        if s.key not in seen:
            seen.add(s.key)
            out.append(s)
    return out


def _timed_solve(solve: Callable[[np.ndarray], SolverResult], U0: np.ndarray) -> SolverResult:
    t0 = time.perf_counter()
    res = solve(U0)
    res.wall_time_s = time.perf_counter() - t0
    return res


class StartRunner:
    """Solves lists of starts with one local solver (e.g. a solver object's bound `solve`) through
    an executor (eyehand_casadi/executors.py): by default forked processes, `workers` of them
    (0 = all cores; 1 = in this process), started at the first list and kept for the whole search,
    so that the search's many small stages do not fork again.  With a DaskExecutor the starts are
    tasks of a cluster and `solve` must be picklable (pipeline.WorkerSolve)."""

    def __init__(self, solve: Callable[[np.ndarray], SolverResult], workers: int = 0, executor=None):
        self.solve = solve
        self._own = executor is None
        self.executor = LocalExecutor(workers) if executor is None else executor
        self._timed = functools.partial(_timed_solve, solve)  # one object: the executor keeps its workers

    def solve_all(self, starts: list[Start]) -> list[SolverResult]:
        return self.executor.map(self._timed, [s.U0 for s in starts])

    def close(self):
        if self._own:
            self.executor.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def rank_key(res: SolverResult) -> tuple:
    """Sort key of a result: a converged start beats an unconverged one whatever their costs (only
    a converged plan is a local optimum), a finite cost beats a NaN; then the lower cost wins."""
    return (not np.isfinite(res.cost), not res.converged, res.cost)


def best_index(results: list[SolverResult]) -> int:
    return min(range(len(results)), key=lambda i: rank_key(results[i]))


def _timing_candidates(start: Start, delta: float, options: SearchOptions, horizon: float, tau: float):
    """Schedules with one jump moved by +-delta, clipped to the trial (so that a coarse step can
    move the first jump to the trial's start), order kept, jumps at least min_dwell apart."""
    times = [t for t, _ in start.schedule]
    labels = [lab for _, lab in start.schedule]
    gap = options.min_dwell_s
    out = []
    for j, sign in itertools.product(range(len(times)), (1.0, -1.0)):
        new = list(times)
        new[j] = round(float(np.clip(new[j] + sign * delta, tau, horizon - 2 * tau)), 6)
        ok = new[j] != times[j] and all(b - a >= gap - 1e-9 for a, b in zip(new, new[1:]))
        if ok:
            out.append(tuple(zip(new, labels)))
    return out


class Search:
    """The three stages of the module docstring over one problem and one StartRunner; every start
    solved is appended to `starts` / `results`."""

    def __init__(self, problem: EyeHandProblem, options: SearchOptions, runner: StartRunner, echo=print):
        self.problem, self.options, self.runner, self.echo = problem, options, runner, echo
        self.starts: list[Start] = []
        self.results: list[SolverResult] = []
        self._seen: set = set()

    def solve(self, starts: list[Start], report: bool = True) -> list[int]:
        starts = unique_starts(starts, self._seen)
        results = self.runner.solve_all(starts)
        first = len(self.starts)
        self.starts += starts
        self.results += results
        if report:
            for i, (s, r) in enumerate(zip(starts, results), first):
                self.echo(f"  {i + 1:3d} {s.stage:8s} {s.name:66s} cost {r.cost:.6g}  {r.status:18s} "
                          f"{r.iterations:4d} it  {r.wall_time_s:6.2f} s")
        return list(range(first, len(self.starts)))

    def best(self, indices=None) -> int:
        idx = list(range(len(self.results))) if indices is None else list(indices)
        return idx[best_index([self.results[i] for i in idx])]

    def refine_timing(self, i: int) -> int:
        """Pattern search on the jump times of plan i (stage 3); returns the index of the best."""
        problem, options = self.problem, self.options
        horizon, tau = problem.N * problem.params.tau, problem.params.tau
        incumbent = i
        budget = options.refine_max_solves
        for delta in options.refine_steps_s:
            while budget > 0:
                inc_start, inc_res = self.starts[incumbent], self.results[incumbent]
                hands = np.asarray(inc_res.U)[:, :4]
                cands = [make_start(problem, sch, inc_start.routes, "timing", options, hands_U=hands)
                         for sch in _timing_candidates(inc_start, delta, options, horizon, tau)]
                new = self.solve(cands[:budget], report=False)
                budget -= len(new)
                if not new:
                    break
                j = self.best(new)
                if rank_key(self.results[j]) >= rank_key(self.results[incumbent]):
                    break
                incumbent = j
        return incumbent


def run_search(problem: EyeHandProblem, options: SearchOptions, solve: Callable[[np.ndarray], SolverResult],
               workers: int = 0, echo=print, init_U0: np.ndarray | None = None, executor=None) -> SearchResult:
    """The three-stage search (module docstring); the best plan is the cheapest converged one.
    The starts run on `executor` (eyehand_casadi/executors.py) when given, else on `workers`
    forked processes."""
    t0 = time.perf_counter()
    with StartRunner(solve, workers, executor) as runner:
        search = Search(problem, options, runner, echo)
        stage1 = search.solve(build_starts(problem, options, init_U0))
        scheduled = [i for i in stage1 if search.starts[i].schedule] or stage1
        best_schedule = search.starts[search.best(scheduled)].schedule
        search.solve(route_starts(problem, best_schedule, options))
        refined = []
        for i in distinct_best(search, options.refine_plans):
            before = search.results[i].cost
            j = search.refine_timing(i)
            refined.append(j)
            echo(f"  timing of {search.starts[i].name}: cost {before:.6g} -> {search.results[j].cost:.6g} "
                 f"({search.starts[j].name})")
        best = search.best()
    return SearchResult(search.starts, search.results, best, time.perf_counter() - t0)


def run_surrogate_search(problem: EyeHandProblem, surrogate: EyeHandProblem, options: SearchOptions,
                         solve: Callable[[np.ndarray], SolverResult],
                         surrogate_solve: Callable[[np.ndarray], SolverResult],
                         workers: int = 0, echo=print, init_U0: np.ndarray | None = None,
                         executor=None) -> SearchResult:
    """The three-stage search on `surrogate` (a cheap stand-in with the same controls and horizon),
    then its `search.surrogate_plans` best converged plans, one per (order, routes), re-solved by
    `solve` on `problem`, each warm-started from the stand-in plan's controls.  Both run on
    `executor` when given (as run_search), else on `workers` local processes.

    The returned starts and results are the re-solved ones (the best is the cheapest of those on
    `problem`); `surrogate` holds the stand-in's whole search.  The stand-in ranks the discrete
    choices (order, routes, timing); the re-solve then moves fixation places and times continuously
    to the problem's own optimum.
    """
    t0 = time.perf_counter()
    stand_in = run_search(surrogate, options, surrogate_solve, workers, echo, init_U0, executor)
    picks = distinct_best(stand_in, options.surrogate_plans) or [stand_in.best]
    starts = [replace(stand_in.starts[i], stage="surrogate", U0=np.asarray(stand_in.results[i].U))
              for i in picks]
    echo(f"  re-solving the surrogate's {len(starts)} best plans on the problem itself")
    with StartRunner(solve, workers, executor) as runner:
        results = runner.solve_all(starts)
    for i, st, r in zip(picks, starts, results):
        echo(f"    {st.name:<70s} surrogate {stand_in.results[i].cost:.6g} -> {r.cost:.6g}  {r.status:<12s} "
             f"{r.iterations:4d} it {r.wall_time_s:6.1f} s")
    return SearchResult(starts, results, best_index(results), time.perf_counter() - t0, stand_in)


def distinct_best(search: Search | SearchResult, n: int) -> list[int]:
    """Indices of the n best converged plans with a gaze schedule, one per (order, routes)."""
    if n <= 0:  # refine_plans: 0, no timing stage
        return []
    order = sorted(range(len(search.results)), key=lambda i: rank_key(search.results[i]))
    out, kinds = [], set()
    for i in order:
        s, r = search.starts[i], search.results[i]
        kind = (tuple(lab for _, lab in s.schedule), s.routes)
        if not s.schedule or not r.converged or kind in kinds:
            continue
        kinds.add(kind)
        out.append(i)
        if len(out) == n:
            break
    return out


def random_starts(problem: EyeHandProblem, options: SearchOptions, rng: np.random.Generator, count: int) -> list[Start]:
    """`count` starts drawn at random, for checking the search against a dense random one: a random
    sequence of up to two distinct gates (either order), followed by the target with probability
    0.8; jump times uniform over the trial, sorted, at least min_dwell apart; each hand's route
    uniform over HAND_ROUTES."""
    from .guesses import HAND_ROUTES

    horizon, tau = problem.N * problem.params.tau, problem.params.tau
    gap = options.min_dwell_s
    starts = []
    while len(starts) < count:
        gates = list(rng.permutation(["left_gate", "right_gate"])[: rng.integers(0, 3)])
        labels = gates + (["target"] if rng.random() < 0.8 else [])
        times = np.sort(rng.uniform(tau, horizon - 0.2, size=len(labels)))
        if np.any(np.diff(times) < gap):
            continue
        routes = tuple(str(r) for r in rng.choice(HAND_ROUTES, size=2))
        schedule = tuple((round(float(t), 4), lab) for t, lab in zip(times, labels))
        stage = "schedule" if labels else "plain"
        start = make_start(problem, schedule, routes, stage, options)
        starts.append(replace(start, name=f"random {schedule_name(schedule, routes)}"))
    return starts


def starts_summary(starts: list[Start], results: list[SolverResult]) -> list[dict]:
    return [
        {"name": s.name, "stage": s.stage, "routes": list(s.routes),
         "schedule": [{"time_s": t, "element": lab} for t, lab in s.schedule],
         "cost": r.cost, "status": r.status, "iterations": r.iterations, "solve_time_s": r.wall_time_s,
         "certificate_min_eig_quu": r.info.get("certificate_min_eig_quu"),
         "certificate_margin": r.info.get("certificate_margin")}
        for s, r in zip(starts, results)
    ]


assert layout.NU == 6
