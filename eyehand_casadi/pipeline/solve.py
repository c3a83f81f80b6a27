"""eyehand-solve's workflow: build -> solve_plan -> summarise -> figures -> the run's files."""
from __future__ import annotations

import contextlib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .. import runs
from ..analysis.metrics import analyse
from ..codegen import BuildInfo
from ..problem import EyeHandProblem
from ..search.refine import band_indices, refine
from ..solvers.result import SolverResult
from .build import WorkerSolve, build, dask_executor, local_solver
from .context import log, open_run, quiet, warn
from .plan import NEAR_OPTIMAL, Plan, lead_range, near_optimal, solution_arrays, solve_plan
from .settings import OutputSettings, RunSettings

SUMMARY_METRICS = ("fixations", "fixation_order", "gaze_lead_s", "gates_passed", "terminal_error",
                   "min_obstacle_distance", "max_hand_step", "saccades", "pursuit_fraction",
                   "hand_speed_between_obstacles")


@dataclass
class RunOutput:
    """A finished solve: its problem, result, summary.json's content, directory and arrays, and
    the config written as config.yaml (refined: at the finest level's step)."""

    problem: EyeHandProblem
    result: SolverResult
    summary: dict
    out_dir: Path
    arrays: dict | None = None
    config: dict | None = None


def base_summary(s: RunSettings, result: SolverResult, info: BuildInfo) -> dict:
    return {
        "status": result.status,
        "solver": result.solver,
        "cost": result.cost,
        "iterations": result.iterations,
        "solve_time_s": result.wall_time_s,
        "build_time_s": info.build_time_s,
        "model_time_s": info.model_time_s,
        "codegen_cached": info.cached,
        "codegen": info.as_dict(),
        "belief": s.belief,
        "N": s.N,
        "tau": s.tau,
        "horizon_s": s.horizon_s,
        "seed": s.seed,
    }


def plan_arrays(s: RunSettings, problem: EyeHandProblem, result: SolverResult) -> dict:
    """solution.npz's arrays of a plan solved here, with the drawn side of an obstacle's square."""
    arrays = solution_arrays(problem, result)
    arrays["obstacle_size"] = np.float64(2 * s.obstacle_size)
    return arrays


def level_solver(s: RunSettings, executor=None, warn=warn, certainty_equivalent: bool = False):
    """search.refine's `level_solver` for the settings `s`: (tau, N) -> the problem at that step
    (its certainty-equivalent twin when asked) and its local solver (in this process, or a
    WorkerSolve twin when the starts run on a dask `executor`)."""
    def solver_at(tau: float, N: int):
        fine_settings = s.with_horizon(tau, N)
        fine, _ = build(fine_settings, quiet, warn, certainty_equivalent=certainty_equivalent)
        return fine, (local_solver(fine_settings, fine, s.solver, 0, quiet, warn) if executor is None
                      else WorkerSolve(fine_settings, s.solver, certainty_equivalent=certainty_equivalent))

    return solver_at


def refine_plan(s: RunSettings, problem: EyeHandProblem, plan: Plan, echo=log, warn=warn,
                levels: int | None = None) -> tuple[RunSettings, EyeHandProblem, Plan]:
    """The search's best plan and near-optimal band refined to convergence in the step
    (search/refine.py, at most horizon.refine_levels halvings; exactly `levels` when given): the
    settings of the finest level (RunSettings.as_refined: the problem its plan solves, written as
    config.yaml), its problem and plan (its search: the band's plans at that level), the record in
    extra["discretisation"].  Without a search, or no halving to make, all as they are."""
    opts = s.refine if levels is None else replace(s.refine, max_levels=levels, min_levels=levels)
    if plan.search is None or opts.max_levels == 0:
        return s, problem, plan
    executor = dask_executor("search", s.search.execution)
    plans = band_indices(problem, plan.search, NEAR_OPTIMAL)
    echo(f"refinement: the best plan and {len(plans) - 1} near-optimal ones at tau/2, tau/4, ... "
         + (f"({levels} halvings)" if levels is not None else f"(at most {opts.max_levels} halvings)"))
    with executor or contextlib.nullcontext():
        ref = refine(problem, plan.search, plans, opts, level_solver(s, executor, warn, problem.certainty_equivalent),
                     s.search.execution.workers, executor, echo)
    extra = {**plan.extra, "discretisation": ref.record.as_dict()}
    fine = s.as_refined(ref.problem.params.tau, ref.problem.N)
    return fine, ref.problem, Plan(ref.search.result, extra, ref.search.start, ref.search)


def summarise(s: RunSettings, problem: EyeHandProblem, plan: Plan, info: BuildInfo, arrays: dict) -> tuple[dict, dict]:
    """summary.json's content (without the figures) and the metrics of the solution."""
    summary = base_summary(s, plan.result, info)
    summary.update(plan.extra)
    metrics = analyse(arrays)
    for key in SUMMARY_METRICS:
        summary[key] = metrics.get(key)
    if plan.search is not None:
        summary["near_optimal"] = near_optimal(problem, plan.search)
        if "discretisation" in plan.extra:
            summary["near_optimal"].update(_with_not_carried(summary["near_optimal"], plan.extra["discretisation"]))
    return summary, metrics


def _with_not_carried(near: dict, record: dict) -> dict:
    """The band's plans that the refinement did not carry to the finest level (within the band's
    window of their own level's best), and each gate's lead range over them and the finest level's
    plans: the near-optimal band's leads, each plan at the finest level it was solved at."""
    dropped = [p for p in record["not_carried"] if p["cost_rel_best"] <= near["within"]]
    leads = [p["gaze_lead_s"] for p in near["plans"]] + [p["leads_s"] for p in dropped]
    return {"not_carried": dropped, "lead_range_with_not_carried_s": lead_range(leads)}


def write_figures(out_dir: Path, output: OutputSettings, arrays: dict, metrics: dict, result: SolverResult) -> list[str]:
    """plane, time, uncertainty and convergence figures (and the animation when output.animate)."""
    from ..analysis import plots

    written = []
    for fn, name in ((plots.plot_plane, "plane"), (plots.plot_time, "time"), (plots.plot_uncertainty, "uncertainty")):
        paths, _ = fn(arrays, metrics, out_dir / f"{name}.png", formats=output.formats)
        written += [str(p) for p in paths]
    grad = [e.get("grad") for e in result.info.get("log", []) if e.get("accepted")] or None
    paths, _ = plots.plot_convergence(result.cost_history, grad, out_dir / "convergence.png", formats=output.formats)
    written += [str(p) for p in paths]
    if output.animate:
        from ..analysis.animation import animate

        path, _ = animate(arrays, out_dir / f"movie.{output.animation_format}")
        written.append(str(path))
    return written


def _report(summary: dict, result: SolverResult, echo):
    echo(f"status {result.status}, cost {result.cost:.6g}, {result.iterations} iterations, "
         f"{result.wall_time_s:.2f} s; fixation order: {' -> '.join(summary['fixation_order'] or [])}")
    if "near_optimal" in summary:
        near = summary["near_optimal"]
        echo(f"near-optimal (within {100 * near['within']:.0f}%): {len(near['plans'])} plans; leads "
             + ", ".join(f"{g} {b[0]:.2f}-{b[1]:.2f} s" for g, b in near["lead_range_s"].items() if b))


def run_solve(cfg: dict, config_path: str | None, echo=log, write_dir: Path | None = None) -> RunOutput:
    """build -> solve_plan -> refine_plan -> summarise -> figures -> runs.write_solve, into cfg's
    output.dir (a fresh runs/ directory when null); `cfg` itself is not changed.  A refined run's
    summary, solution.npz and config.yaml are all at the finest level's step.  The files go to `write_dir`
    when given (eyehand_casadi.api passes a staging directory that it publishes as a whole)."""
    run = open_run(cfg, config_path, echo, write_dir)
    s, echo = run.settings, run.echo
    echo(f"eyehand-solve: belief {s.belief}, N = {s.N}, tau = {s.tau} s, solver {s.solver}")
    problem, info = build(s, echo, run.warn)
    s, problem, plan = refine_plan(s, problem, solve_plan(s, problem, echo, run.warn), echo, run.warn)
    arrays = plan_arrays(s, problem, plan.result)
    summary, metrics = summarise(s, problem, plan, info, arrays)
    if s.output.figures:
        summary["figures"] = [str(run.out_dir / Path(p).name)
                              for p in write_figures(run.write_dir, s.output, arrays, metrics, plan.result)]
    runs.write_solve(run.write_dir, s.config, arrays, summary)
    _report(summary, plan.result, echo)
    return RunOutput(problem, plan.result, summary, run.out_dir, arrays, s.config)
