"""The outer search over gaze schedules that finds the saccadic plan.

From a still gaze every local solver converges to a plan in which the eye never moves, and a
saccade's timing is inherited from the initial guess (docs/model.md).  So the search builds initial
guesses whose gaze jumps between scene elements in plausible orders and at a range of times,
solves each with a local solver, and keeps the cheapest.  The starts are independent and run on
all cores.
"""
from __future__ import annotations

import itertools
import multiprocessing as mp
import os
import pickle
import queue
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .guesses import ORDER_TOKENS, gate_midpoints, hand_paths, plain_guess, scheduled_guess
from .problem import EyeHandProblem
from .solvers.result import SolverResult

__all__ = ["ORDER_TOKENS", "Start", "build_starts", "run_search", "starts_summary"]


@dataclass(frozen=True)
class Start:
    name: str
    schedule: tuple[tuple[float, str], ...]  # (jump time s, element label)
    U0: np.ndarray


def gate_crossing_times(problem: EyeHandProblem) -> dict[str, float]:
    """When each hand reaches its gate's level on the straight-line guess (seconds)."""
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


def build_starts(problem: EyeHandProblem, search_cfg: dict) -> list[Start]:
    """The plain start (still gaze) and one start per order x lead time x target delay.

    A gate is entered `lead` seconds before its hand reaches it on the guess (never earlier than
    `min_dwell` after the previous jump); the target `target_delay` after the hand of the last gate
    visited passed it.  Hands follow straight lines through their gates in every start.
    """
    sc, N, tau = problem.scene, problem.N, problem.params.tau
    crossing = gate_crossing_times(problem)
    points = {f"{g}_gate": p for g, p in gate_midpoints(sc).items()}
    points["target"] = np.asarray(sc.target, dtype=float)
    horizon = N * tau
    starts = []
    if search_cfg["include_plain"]:
        starts.append(Start("plain", (), plain_guess(sc, N, tau)))
    for order, lead, delay in itertools.product(search_cfg["orders"], search_cfg["lead_times_s"],
                                                search_cfg["target_delays_s"]):
        labels = [_resolve(tok, crossing) for tok in order]
        schedule, t_prev, last_gate_time = [], -np.inf, 0.0
        for label in labels:
            if label == "target":
                t = last_gate_time + delay
            else:
                t = crossing[label.split("_")[0]] - lead
                last_gate_time = crossing[label.split("_")[0]]
            t = float(np.clip(max(t, t_prev + search_cfg["min_dwell_s"]), tau, horizon - 2 * tau))
            schedule.append((round(t, 6), label))
            t_prev = t
        name = "-".join(f"{lab}@{t:.2f}" for t, lab in schedule)
        U0 = scheduled_guess(sc, N, tau, [(t, points[lab]) for t, lab in schedule])
        starts.append(Start(name, tuple(schedule), U0))
    # identical schedules (e.g. clipped to the same times) are solved once
    unique = {}
    for s in starts:
        unique.setdefault(s.schedule, s)
    return list(unique.values())


def _timed_solve(solve: Callable[[np.ndarray], SolverResult], U0: np.ndarray) -> SolverResult:
    t0 = time.perf_counter()
    res = solve(U0)
    res.wall_time_s = time.perf_counter() - t0
    return res


def _worker(solve, jobs, results):
    """A forked worker: solves the jobs (i, U0) until None, putting (i, result, error) back.

    `solve` reaches the worker as an argument of the forked process (inherited, never pickled:
    CasADi functions loaded from a compiled library cannot be pickled), so nothing is kept at
    module level."""
    for i, U0 in iter(jobs.get, None):
        try:
            results.put((i, _timed_solve(solve, U0), None))
        except Exception as e:  # sent back and raised in the parent
            try:
                pickle.dumps(e)
            except Exception:
                e = RuntimeError(f"{type(e).__name__}: {e}")
            results.put((i, None, e))


def _solve_forked(solve, jobs: list, workers: int, on_result: Callable[[int, SolverResult], None]) -> None:
    """Solve `jobs` on `workers` forked processes; on_result(i, result) in the order of i."""
    ctx = mp.get_context("fork")
    job_queue, result_queue = ctx.Queue(), ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(solve, job_queue, result_queue), daemon=True) for _ in range(workers)]
    for p in procs:
        p.start()
    for job in jobs:
        job_queue.put(job)
    for _ in procs:
        job_queue.put(None)
    done: dict[int, SolverResult] = {}
    next_report = 0
    try:
        while len(done) < len(jobs):
            try:
                i, res, err = result_queue.get(timeout=1.0)
            except queue.Empty:
                dead = [p.exitcode for p in procs if p.exitcode not in (None, 0)]
                if dead:
                    raise RuntimeError(f"a search worker died (exit code {dead[0]})")
                continue
            if err is not None:
                raise err
            done[i] = res
            while next_report in done:
                on_result(next_report, done[next_report])
                next_report += 1
    finally:
        for p in procs:
            if p.is_alive() and len(done) < len(jobs):
                p.terminate()
            p.join()


def run_search(starts: list[Start], solve: Callable[[np.ndarray], SolverResult], workers: int = 0,
               echo=print) -> tuple[int, list[SolverResult]]:
    """Solve every start (in parallel on `workers` processes, 0 = all cores) with `solve`, e.g. a
    solver object's bound `solve` method; index of the best: the cheapest converged start, or the
    cheapest of all when none converged."""
    n = len(starts)
    workers = min(n, workers or os.cpu_count() or 1)
    results: list[SolverResult | None] = [None] * n

    def report(i, res):
        results[i] = res
        echo(f"  start {i + 1:2d}/{n} {starts[i].name:58s} cost {res.cost:.6g}  {res.status:18s} "
             f"{res.iterations:4d} it  {res.wall_time_s:6.2f} s")

    jobs = [(i, s.U0) for i, s in enumerate(starts)]
    if workers <= 1 or "fork" not in mp.get_all_start_methods():
        for i, U0 in jobs:
            report(i, _timed_solve(solve, U0))
    else:
        _solve_forked(solve, jobs, workers, report)
    # A converged start beats an unconverged one whatever their costs: only a converged plan is a
    # (certified) local optimum; among equals, the lowest cost wins.
    best = min(range(n), key=lambda i: (not np.isfinite(results[i].cost), not results[i].converged, results[i].cost))
    return best, results


def starts_summary(starts: list[Start], results: list[SolverResult]) -> list[dict]:
    return [
        {"name": s.name, "schedule": [{"time_s": t, "element": lab} for t, lab in s.schedule],
         "cost": r.cost, "status": r.status, "iterations": r.iterations, "solve_time_s": r.wall_time_s,
         "certificate_min_eig_quu": r.info.get("certificate_min_eig_quu"),
         "certificate_margin": r.info.get("certificate_margin")}
        for s, r in zip(starts, results)
    ]

