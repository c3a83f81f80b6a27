"""Building what a run solves with, once: the eye-hand problem with its compiled derivatives
(`build`), the solver objects (`ddp_solver`, `nlp_solver`, `local_solver`), and their picklable
twins that dask workers build once each (`BuiltPerWorker`, `WorkerSolve`)."""
from __future__ import annotations

import functools
import time
from pathlib import Path

import numpy as np

from ..choices import METHODS
from ..codegen import BuildInfo, compile_functions
from ..errors import ConfigError
from ..guesses import plain_guess
from ..ocp import COMPILED_FUNCTIONS
from ..problem import EyeHandProblem, build_problem
from ..solvers.callbacks import IterationTable
from ..solvers.ddp import DDPSolver
from ..solvers.nlp import NLPSolver
from ..solvers.result import SolverResult
from .context import log, print_once, quiet, warn
from .settings import RunSettings


def _compile(s: RunSettings, problem: EyeHandProblem, echo, warn) -> BuildInfo:
    """The problem's derivative library compiled (or loaded from the cache) and used by its OCP,
    when code generation is on (for the full belief: when codegen.compile_full)."""
    cg = s.codegen
    full = s.belief == "full"
    if not cg.enabled or (full and not cg.compile_full):
        why = "code generation disabled" if not cg.enabled else \
            "belief full: CasADi's virtual machine (codegen.compile_full is false)"
        return BuildInfo(False, False, 0.0, 0.0, None, None, cg.compiler, cg.flags, why)
    per_stage = {k: problem.ocp.functions[k] for k in COMPILED_FUNCTIONS}
    flags = cg.flags_full if full else cg.flags
    if full:
        echo(f"code generation: the full belief's derivatives are large; compiling with {flags} "
             "(minutes the first time, cached afterwards)")
    compiled, info = compile_functions(per_stage, problem.ocp.name, compiler=cg.compiler, flags=flags,
                                       cache_dir=cg.cache_dir, log=warn)
    problem.ocp.use_functions(compiled)
    return info


def build(s: RunSettings, echo=log, warn=warn, marginal: bool = False,
          certainty_equivalent: bool = False) -> tuple[EyeHandProblem, BuildInfo]:
    """The eye-hand problem of the settings, with its derivatives compiled (or cached) when enabled;
    progress through `echo`, compiler warnings through `warn`.  `marginal`: the scene with its
    correlations dropped (problem.build_problem), in the settings' (compact) belief;
    `certainty_equivalent`: its certainty-equivalent twin (problem.build_problem)."""
    t0 = time.perf_counter()
    problem = build_problem(s.params, s.scene, s.N, s.belief, marginal, certainty_equivalent)
    model_time = time.perf_counter() - t0
    info = _compile(s, problem, echo, warn)
    info.model_time_s = model_time
    if info.compiled:
        how = "cached library" if info.cached else f"fresh build, {info.build_time_s:.1f} s"
        echo(f"code generation: {how} ({Path(info.library).name}, flags {info.flags})")
    else:
        why = "see the warning above" if info.message.startswith("warning:") else info.message
        echo(f"code generation: off ({why})")
    check_initial_rollout(s, problem)
    return problem, info


def check_initial_rollout(s: RunSettings, problem: EyeHandProblem):
    """Settings that pass validation can still make the belief overflow (extreme but valid values
    together); say so before any solve, naming the numbers that differ from the defaults."""
    U0 = plain_guess(problem.scene, problem.N, problem.params.tau)
    with np.errstate(all="ignore"):
        X, cost = problem.ocp.rollout(U0)
    if np.all(np.isfinite(X)) and np.isfinite(cost):
        return
    keys = s.changed_numbers() or ["config"]
    raise ConfigError(
        f"{', '.join(keys)}: expected values for which the belief stays finite; the rollout of the plain "
        "initial guess is not finite with these values (the numbers that differ from the defaults)")


def ddp_solver(s: RunSettings, problem: EyeHandProblem, method: str | None = None, echo=log, warn=warn) -> DDPSolver:
    """The DDP solver of the settings (`method`: ddp | ilqr, default the settings'), built once (its
    compiled iteration built or loaded here, before the search forks its workers, so every start
    uses it)."""
    options = s.ddp if method is None else s.ddp_for(method)
    solver = DDPSolver(problem.ocp, options, s.backend, s.codegen, log=warn)
    if s.backend == "compiled":
        if solver.backend != "compiled":
            echo("compiled DDP iteration: not available for this problem; the numpy reference runs")
        else:
            bi = solver.build_info
            how = "cached" if bi.get("cached") else (f"built in {bi.get('build_time_s', 0.0):.1f} s "
                                                     f"({Path(bi.get('library') or '').name}, flags {bi.get('flags')})")
            echo(f"compiled DDP iteration ({solver.options.method}, {solver.options.regularization}): {how}")
    return solver


def iteration_callbacks(verbose: int, echo=log) -> tuple:
    """The callbacks of solver.verbose: 0 none, 1 the iteration table, 2 with every trial."""
    return (IterationTable(echo, details=verbose >= 2),) if verbose >= 1 else ()


def nlp_solver(s: RunSettings, problem: EyeHandProblem, name: str, warm_start: bool = False) -> NLPSolver:
    """The multiple-shooting NLP solver `name` of the settings, built once (JIT when nlp.codegen)."""
    return NLPSolver(problem.ocp, name, s.nlp, s.codegen if s.nlp_codegen else None, warm_start)


def local_solver(s: RunSettings, problem: EyeHandProblem, name: str | None = None, verbose: int = 0,
                 echo=log, warn=warn):
    """A function U0 -> SolverResult for the named solver (default: the settings'), whose solver
    object is built here once."""
    name = name or s.solver
    if name in METHODS:
        return functools.partial(ddp_solver(s, problem, name, echo, warn).solve,
                                 callbacks=iteration_callbacks(verbose, echo))
    return nlp_solver(s, problem, name).solve


def worker_store() -> dict | None:
    """The dict this dask worker keeps for what is built once per worker (problems, solvers, trial
    engines), None outside a dask worker."""
    try:
        from distributed import get_worker

        return get_worker().__dict__.setdefault("eyehand_built", {})
    except (ImportError, ValueError):  # not on a dask worker
        return None


class BuiltPerWorker:
    """A picklable job for a dask cluster: it carries settings (and what `part` names), and builds
    what it runs on (`build()`: a problem, a solver, a trial engine) once per dask worker, kept on
    the Worker object for its later tasks; outside a dask worker, once per object.  The compiled
    libraries come from the worker's disk cache (docs, Sweeps)."""

    def __init__(self, s: RunSettings, part: str):
        self.settings, self.part = s.on_one_worker(), part
        self._local = None

    def __getstate__(self):
        return {**self.__dict__, "_local": None}

    def build(self):
        raise NotImplementedError

    def built(self):
        store = worker_store()
        if store is None:
            if self._local is None:
                self._local = self.build()
            return self._local
        key = f"{type(self).__name__} {self.part} {self.settings.key()}"
        if key not in store:
            store[key] = self.build()
        return store[key]


class WorkerSolve(BuiltPerWorker):
    """A picklable U0 -> SolverResult for the search's starts on dask workers (part: the solver's
    name; marginal: on the problem without its correlations, the surrogate's; certainty_equivalent:
    on the certainty-equivalent twin, eyehand-simulate's second planner)."""

    def __init__(self, s: RunSettings, name: str, marginal: bool = False, certainty_equivalent: bool = False):
        super().__init__(s, name + " marginal" * marginal + " certainty_equivalent" * certainty_equivalent)
        self.name, self.marginal, self.certainty_equivalent = name, marginal, certainty_equivalent

    def build(self):
        problem, _ = build(self.settings, quiet, print_once(), marginal=self.marginal,
                           certainty_equivalent=self.certainty_equivalent)
        return local_solver(self.settings, problem, self.name, 0, quiet, print_once())

    def __call__(self, U0: np.ndarray) -> SolverResult:
        return self.built()(U0)


def dask_executor(section: str, execution):
    """The DaskExecutor of a section's (search or simulate) Execution when its executor is dask,
    else None.  The address comes from --scheduler or $EYEHAND_SCHEDULER, never from the config
    (docs/security.md); none, or one that does not answer within 5 s, is a one-line ConfigError."""
    if execution.executor != "dask":
        return None
    from ..executors import SchedulerError, open_dask_executor

    try:
        return open_dask_executor(execution.scheduler, f"{section}.executor dask")
    except SchedulerError as e:
        raise ConfigError(str(e))
