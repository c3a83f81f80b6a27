"""The closed loop's trials of one planner: on this machine (simulation.engine's generated map,
threads; forked processes for replan) or as slices of trials on a dask cluster (`WorkerTrials`),
with their outcomes and aggregates; and trials.npz's arrays."""
from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from ..executors import DaskExecutor, LocalExecutor
from ..model import layout
from ..problem import EyeHandProblem
from ..simulation.engine import TrialEngine, join_parts, simulate_trials, trial_slices
from ..simulation.outcomes import aggregate, evaluate_trials
from ..simulation.worlds import sample_worlds
from ..solvers.ddp import DDPSolver
from .build import BuiltPerWorker, build, dask_executor
from .context import log, print_once, quiet
from .settings import RunSettings

PLANNERS = ("belief", "certainty_equivalent")  # the two planners, the belief-space one first
PLANNER_PREFIX = {"belief": "belief", "certainty_equivalent": "ce"}  # their files and array names


class PlannedPolicy(NamedTuple):
    """One planner's plan as the trials use it: its problem, the solution.npz arrays, a summary."""

    problem: EyeHandProblem
    arrays: dict
    summary: dict


class ProgressMap:
    """An executor for the trial engine (map(fn, items) -> list, order kept) that reports how many
    of the `total` trials are done, through `echo`, as each item (a slice of trials) comes back."""

    def __init__(self, executor, total: int, label: str, echo=log):
        self.executor, self.total, self.label, self.echo = executor, total, label, echo

    def map(self, fn, items) -> list:
        items, t0, done = list(items), time.perf_counter(), [0]

        def on_done(i: int):
            done[0] += len(range(*items[i].indices(self.total)))
            self.echo(f"  trials ({self.label}): {done[0]}/{self.total}, {time.perf_counter() - t0:.1f} s")

        return self.executor.map(fn, items, on_done)


def trial_solver_factory(s: RunSettings):
    """ocp -> the settings' DDP solver (DDP if solver.name is an NLP solver), for `replan`."""
    options, backend, codegen = s.ddp, s.backend, s.codegen
    return lambda ocp: DDPSolver(ocp, options, backend, codegen, log=quiet)


class WorkerTrials(BuiltPerWorker):
    """A picklable slice of trials -> the engine's part (TrialEngine.run_part) for the trials on
    dask workers (part: the planner, `belief` or `certainty_equivalent`).  It carries the plan's
    arrays; each worker builds the planner's problem and a one-process TrialEngine once, and draws
    its slice's worlds itself (trial i's draws depend only on (seed, i): the same worlds as the
    local run's)."""

    def __init__(self, s: RunSettings, which: str, arrays: dict):
        super().__init__(s, which)
        self.plan = {k: arrays[k] for k in ("controls", "belief", "gains") if k in arrays}

    def build(self):
        s = self.settings
        problem, _ = build(s, quiet, print_once(), certainty_equivalent=self.part == "certainty_equivalent")
        return problem, TrialEngine(problem, s.codegen, 1, trial_solver_factory(s))

    def __call__(self, trials: slice) -> tuple:
        problem, engine = self.built()
        s = self.settings
        worlds = sample_worlds(problem, trials.stop - trials.start, s.seed, s.simulate.world, first=trials.start)
        return engine.run_part(self.plan, s.simulate.policy, worlds, s.simulate.replan_every)


def trials_executor(s: RunSettings):
    """The executor of the trials (simulate.executor): the DaskExecutor of --scheduler / $EYEHAND_SCHEDULER
    (opened before the plans are solved, so that an unreachable one is an error at once), or a
    LocalExecutor of simulate.workers."""
    ex = s.simulate.execution
    return dask_executor("simulate", ex) or LocalExecutor(ex.workers, what="simulate.workers")


def _batch(s: RunSettings, planned: PlannedPolicy, worlds, which: str, executor, progress):
    sim, T, workers = s.simulate, worlds.trials, executor.workers
    if isinstance(executor, DaskExecutor):
        slices = trial_slices(T, max(1, math.ceil(T / (4 * workers))))  # a few slices per worker, for balance
        return join_parts(progress.map(WorkerTrials(s, which, planned.arrays), slices), sim.policy)
    kwargs = {"replan_every": sim.replan_every, "workers": workers, "codegen": s.codegen}
    if sim.policy == "replan":
        kwargs.update(solver_factory=trial_solver_factory(s), chunk=max(1, math.ceil(T / (10 * workers))),
                      executor=progress)
    return simulate_trials(planned.problem, planned.arrays, sim.policy, worlds, **kwargs)


def run_trials(s: RunSettings, planned: PlannedPolicy, worlds, which: str, executor, echo=log):
    """The trials of one planner (`which`, of PLANNERS) in `worlds` with the settings' policy, on
    `executor` (trials_executor), and their outcomes and aggregates; progress through `echo`.
    Local: simulation.engine.simulate_trials on this machine (threads of the generated map; forked
    processes of `executor` for replan); dask: slices of trials as tasks of the cluster
    (WorkerTrials), the same trials' results."""
    label, T, t0 = which.replace("_", " "), worlds.trials, time.perf_counter()
    batch = _batch(s, planned, worlds, which, executor, ProgressMap(executor, T, label, echo))
    elapsed = time.perf_counter() - t0
    outcomes = evaluate_trials(planned.problem, planned.problem.times(), batch.true_states, batch.controls,
                               s.obstacle_size)
    summary = aggregate(outcomes, batch.nees, batch.nees_dof)
    summary["trials_time_s"] = elapsed
    if batch.info:
        summary["engine"] = batch.info
    echo(f"trials ({label}): {T} in {elapsed:.2f} s; success {summary['success']['p']:.3f}, collision "
         f"{summary['collision']['p']:.3f}, gates missed {summary['gate_missed']['left']['p']:.3f} / "
         f"{summary['gate_missed']['right']['p']:.3f}")
    return batch, outcomes, summary


def trials_arrays(problem: EyeHandProblem, worlds, batches: dict, outcomes: dict) -> dict:
    """trials.npz: the times, the worlds' initial states and seeds, and per planner (prefix
    belief_ / ce_) the true states, the EKF's beliefs, the controls, the NEES and the outcomes."""
    arrays = {"t": problem.times(), "x0_true": worlds.x0_true, "trial_index": worlds.trial_index,
              "seed": np.int64(-1 if worlds.seed is None else worlds.seed),
              "state_names": np.array(layout.STATE_NAMES)}
    for which, batch in batches.items():
        prefix = PLANNER_PREFIX[which]
        arrays.update({f"{prefix}_true_states": batch.true_states, f"{prefix}_beliefs": batch.beliefs,
                       f"{prefix}_controls": batch.controls, f"{prefix}_nees": batch.nees})
        arrays.update(outcomes[which].arrays(prefix))
    return arrays
