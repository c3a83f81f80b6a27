"""The search's stages over one problem (Search, run_search) and the surrogate search
(run_surrogate_search), the starts solved through an executor (StartRunner)."""
from __future__ import annotations

import functools
import time
from dataclasses import replace
from typing import Callable

import numpy as np

from ..executors import LocalExecutor
from ..problem import EyeHandProblem
from ..solvers.result import SolverResult
from .starts import (SearchOptions, SearchResult, Start, _timing_candidates, build_starts, make_start, route_starts,
                     unique_starts)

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
