"""Closed-loop trials of a plan in generated code (issue 10): the true world, real observations, the
EKF, and a policy, for thousands of trials.

One trial step is a CasADi SX function (`trial_step`): the true state moves by eq. 2 and 5 plus
process noise, the 14 uncertain coordinates are observed after the step with noise W (eq. 6-8) at
the TRUE state, and the EKF predicts (eq. 2, 5) and updates with the innovation, W at the ESTIMATED
mean (eq. 3, 4), the covariance in the problem's belief representation.  The control is
u = U_k + K_k (b - B_k) with b = [estimated mean, covariance parameters].  The step is `mapaccum`ed
over n steps and mapped over a block of trials (`trial_block`), compiled once (codegen's cache);
`SegmentRunner` calls it block by block, the blocks split over `workers` threads (the evaluation
releases the GIL).  NEES is computed in the same generated code.

Policies:
- `open_loop`: U replayed (K = 0);
- `feedback`: DDP's local policy about the plan, u = U + K (b - B);
- `mean_feedback`: the same with the gains on the covariance parameters not applied, u = U +
  K_mean (s - S): the covariance gains act on P - P_plan, which the trials' P departs from for
  reasons the mean does not share (with W(mean) the nominal variances are ~10x too small), and
  pushed both hands outward at the gates (issue 21);
- `gate_feedback` (the default): `mean_feedback` with each hand's reference moved with its gate's
  estimated centre (then the target's): u = U + G (s - S), G = `plans.gate_feedback_gains` (the
  gate costs depend on the hand relative to its gate, so the plan's path moved with the believed
  gate keeps them; DDP's tangent gains on the obstacle means do not carry a hand to a gate moved
  by the prior's 0.03);
- `replan`: every `replan_every` steps, re-solve from the current belief over the remaining
  horizon (the task ends at the fixed time N tau), warm-started by the rollout from that belief of
  the policy being executed (`replan.policy_rollout`: a feasible start, so DDP's first step cannot
  raise the cost); between replans the `gate_feedback` policy of the newest plan.  The solves are a Python
  loop (one per trial and replan), the segments between them generated code; trials are split
  over `workers` forked processes.

Signatures:

    TrialPlan(U (N, 6), X (N+1, nx), K (N, 6, nx) | None);  as_plan(obj) for a TrialPlan, a
        solution.npz mapping (controls, belief, gains) or a SolverResult (U, X, info["gains"])
    TrialBatch(true_states (T, N+1, 17), beliefs (T, N+1, nx), controls (T, N, 6), nees (T, N+1),
               policy, nees_dof = 14, info = {})
    simulate_trials(problem, plan, policy, worlds, *, replan_every=5, solver_factory=None, workers=1,
                    chunk=None, executor=None, codegen=CodegenOptions()) -> TrialBatch
    reference_trials(problem, plan, policy, worlds, *, replan_every=5, solver_factory=None,
                     observation_noise_at="true") -> TrialBatch
    mean_plan(problem, U (N, 6), K_mean (N, 6, 17) | None) -> TrialPlan   # e.g. a certainty-equivalent plan
    TrialEngine(problem, codegen=CodegenOptions(), workers=1, solver_factory=None, block=50, log=None,
                replanner=None)
        .run(plan, policy, worlds, *, replan_every=5, chunk=None, executor=None) -> TrialBatch
        .run_part(plan, policy, worlds, replan_every=5) -> part;  join_parts([part, ...], policy) -> TrialBatch
    nees_band(trials, dof=14, level=0.95) -> (lo, hi) of the trial-average NEES at one time
    default_solver_factory(codegen=CodegenOptions(), options=None) -> (OptimalControlProblem -> DDPSolver)
    horizon_problem(problem, N_remaining, x0) -> OptimalControlProblem

A TrialEngine is built once per problem (its compiled blocks and replanning solvers) and run many
times; `simulate_trials` builds one per call.
`solver_factory(ocp)` returns an object whose `solve(U0, X0)` gives a SolverResult (U, X, status,
info["gains"]); one is built per remaining horizon and reused for every trial (its ocp.x0 is set to
the trial's belief before each solve).  `executor`: an object with `map(fn, items) -> list` (order
kept); None: threads in the generated map (open_loop, feedback) or forked local processes
(replan, `executors.LocalExecutor`); `chunk`: trials per executor item.  The functions `run` hands
to `map` are closures over the engine (inherited by forked processes, not picklable); on a dask
cluster a picklable job builds the engine once per worker and calls `run_part` on its chunk, and
`join_parts` joins the chunks (pipeline.WorkerTrials).  The results do not depend on workers,
chunk, block or executor (tested).
"""
from __future__ import annotations

import math

import numpy as np

from ..choices import POLICIES
from ..codegen import CodegenOptions
from ..executors import LocalExecutor
from ..problem import EyeHandProblem
from .plans import (BLOCK_TRIALS, NEES_DOF, TrialBatch, TrialPlan, _check_int, _check_worlds, as_plan,  # noqa: F401
                    checked_plan, mean_plan, nees_band)  # (re-exported: the engine's names of its docstring)
from .replan import Replanner, _full_horizon, _replan, default_solver_factory, horizon_problem  # noqa: F401
from .segments import SegmentRunner, numpy_runner, trial_step  # noqa: F401
from .worlds import TrialWorlds


# ------------------------------------------------------------------------------------------------
# Workers
# ------------------------------------------------------------------------------------------------
def trial_slices(T: int, size: int) -> list[slice]:
    """Trials 0..T-1 as consecutive slices of `size` (the last one shorter)."""
    return [slice(a, min(a + size, T)) for a in range(0, T, size)]


def join_parts(parts: list, policy: str) -> TrialBatch:
    """One TrialBatch of the chunks' parts (X, Bel, U, NEES, info; `TrialEngine.run_part`), in trial order."""
    X, Bel, U, nees = (parts[0][j] if len(parts) == 1 else np.concatenate([p[j] for p in parts]) for j in range(4))
    info: dict = {}
    for p in parts:
        for key, value in p[4].items():
            if isinstance(value, dict):
                counts = info.setdefault(key, {})
                for k, v in value.items():
                    counts[k] = counts.get(k, 0) + v
            else:
                info[key] = info.get(key, 0) + value
    return TrialBatch(X, Bel, U, nees, policy, NEES_DOF, info)


def _checked(problem, plan, policy, worlds, replan_every):
    if policy not in POLICIES:
        raise ValueError(f"policy: expected one of {', '.join(POLICIES)}, got {policy!r}")
    _check_int("replan_every", replan_every)
    _check_worlds(problem, worlds)
    return checked_plan(problem, plan, policy)


class TrialEngine:
    """The closed-loop trials of one problem, built once (compiled segments, replanning solvers),
    run many times (plans, policies, worlds).

    workers: threads of the generated map (open_loop, feedback) or forked processes (replan);
    solver_factory: ocp -> solver for `replan` (default `default_solver_factory(codegen)`);
    replanner: a `Replanner` to use instead (then solver_factory is not used);
    block: trials per generated call."""

    def __init__(self, problem: EyeHandProblem, codegen: CodegenOptions = CodegenOptions(), workers: int = 1,
                 solver_factory=None, block: int = BLOCK_TRIALS, log=None, replanner: Replanner | None = None):
        self.problem, self.codegen = problem, codegen
        self.workers = _check_int("workers", workers)
        self.runner = SegmentRunner(problem, codegen, self.workers, _check_int("block", block), log)
        self.serial_runner = self.runner if self.workers == 1 else SegmentRunner(problem, codegen, 1, block, log)
        self.replanner = replanner or Replanner(problem, solver_factory or default_solver_factory(codegen))

    def prepare(self, policy: str, replan_every: int = 5):
        """Build (or load) what `policy` needs: done by `run` on first use, and before forking."""
        N = self.problem.N
        if policy != "replan":
            self.runner.compiled(N, True)
            return
        for n in {min(replan_every, N), N % replan_every}:
            if n:
                self.serial_runner.compiled(n, False)
        for t0 in range(replan_every, N, replan_every):  # one solver per remaining horizon, inherited by forks
            self.replanner.solver(N - t0)

    def run_part(self, plan, policy: str, worlds: TrialWorlds, replan_every: int = 5) -> tuple:
        """The trials of `worlds` (e.g. one chunk) in this process: (X, Bel, U, NEES, info), which
        `join_parts` makes a TrialBatch.  A picklable job that builds the engine once per worker
        and calls this is how the trials run on a cluster (pipeline.WorkerTrials)."""
        plan = _checked(self.problem, plan, policy, worlds, replan_every)
        self.prepare(policy, replan_every)
        return self._part(plan, policy, worlds, replan_every)

    def _part(self, plan: TrialPlan, policy: str, worlds: TrialWorlds, replan_every: int) -> tuple:
        """run_part of a plan and worlds already checked, the engine prepared."""
        if policy != "replan":
            return _full_horizon(self.problem, plan, worlds, self.runner)
        return _replan(self.problem, plan, worlds, self.serial_runner, self.replanner, replan_every)

    def run(self, plan, policy: str, worlds: TrialWorlds, *, replan_every: int = 5, chunk: int | None = None,
            executor=None) -> TrialBatch:
        """The trials of `worlds` under `policy` (module docstring); chunk: trials per job."""
        plan = _checked(self.problem, plan, policy, worlds, replan_every)
        chunk = _check_int("chunk", chunk, allow_none=True)
        T = worlds.trials
        self.prepare(policy, replan_every)  # before forking: the workers inherit what it builds
        run = lambda sl: self._part(plan, policy, worlds.subset(sl), replan_every)  # noqa: E731
        if policy != "replan":
            chunks = trial_slices(T, chunk or T)
            return join_parts(executor.map(run, chunks) if executor is not None else [run(sl) for sl in chunks], policy)
        chunks = trial_slices(T, chunk or math.ceil(T / (self.workers if executor is None else 1)))
        if executor is not None:
            return join_parts(executor.map(run, chunks), policy)
        with LocalExecutor(self.workers) as pool:
            return join_parts(pool.map(run, chunks), policy)


def simulate_trials(problem: EyeHandProblem, plan, policy: str, worlds: TrialWorlds, *, replan_every: int = 5,
                    solver_factory=None, workers: int = 1, chunk: int | None = None, executor=None,
                    codegen: CodegenOptions = CodegenOptions()) -> TrialBatch:
    """`TrialEngine(problem, codegen, workers, solver_factory).run(plan, policy, worlds, ...)` (builds the
    engine every call: hold a TrialEngine to run many batches)."""
    _checked(problem, plan, policy, worlds, replan_every)
    return TrialEngine(problem, codegen, workers, solver_factory).run(plan, policy, worlds, replan_every=replan_every,
                                                                     chunk=chunk, executor=executor)


def reference_trials(problem: EyeHandProblem, plan, policy: str, worlds: TrialWorlds, *, replan_every: int = 5,
                     solver_factory=None, observation_noise_at: str = "true") -> TrialBatch:
    """The same trials with the plain numpy loop (`reference.numpy_segment`): the oracle.
    observation_noise_at="estimate": the diagnostic world of `reference` (W at the estimated mean)."""
    plan = _checked(problem, plan, policy, worlds, replan_every)
    runner = numpy_runner(problem, observation_noise_at)
    if policy != "replan":
        return join_parts([_full_horizon(problem, plan, worlds, runner)], policy)
    replanner = Replanner(problem, solver_factory or default_solver_factory())
    return join_parts([_replan(problem, plan, worlds, runner, replanner, replan_every)], policy)
