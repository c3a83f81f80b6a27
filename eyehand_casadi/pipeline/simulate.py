"""eyehand-simulate's workflow, the closed loop: both plans (belief space, certainty equivalent;
solved, or read from --from), the trials of each in the same sampled worlds, their outcomes and
the paired comparison, then the files."""
from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from .. import config as config_mod
from .. import runs
from ..analysis.metrics import GATE_NAMES, analyse
from ..errors import ConfigError
from ..problem import EyeHandProblem
from ..simulation.outcomes import compare_planners
from ..simulation.worlds import sample_worlds
from .build import build
from .context import log, open_run, warn
from .plan import Plan, gaze_travel, solve_plan
from .settings import RunSettings, check_simulate_config, problem_differences, simulate_record
from .solve import plan_arrays, refine_plan
from .trials import PLANNERS, PlannedPolicy, run_trials, trials_arrays, trials_executor

PLAN_FILES = {"belief": runs.SOLUTION, "certainty_equivalent": runs.SOLUTION_CE}


def check_from_dir(from_dir: str, cfg: dict) -> Path:
    """The run directory of --from, checked before any work: it holds config.yaml and
    solution.npz of a run solved for the same problem (settings.SAME_PROBLEM_SECTIONS) as `cfg`."""
    d = Path(from_dir)
    if not d.is_dir():
        raise ConfigError(f"--from: {from_dir} is not a directory (expected a run directory of eyehand-solve)")
    for name in runs.missing_files(d, (runs.SOLUTION, runs.CONFIG)):
        raise ConfigError(f"--from: {from_dir} has no {name} (expected a run directory of eyehand-solve "
                          "or eyehand-simulate)")
    try:
        theirs = config_mod.load_config(d / runs.CONFIG, run_directory=True)
    except ConfigError as e:
        raise ConfigError(f"--from: {from_dir}/{runs.CONFIG} is not a valid config ({e})")
    diff = problem_differences(cfg, theirs)
    summary = runs.read_summary(d).data if (d / runs.SUMMARY).is_file() else {}
    if diff and "discretisation" in summary:  # eyehand-solve refined its plan: config.yaml states the finer step
        raise ConfigError(f"--from: {from_dir} holds a plan refined to tau {summary['tau']:g} s (N {summary['N']}); "
                          f"pass the config it states (--config {d / runs.CONFIG})")
    if diff:
        raise ConfigError(f"--from: {from_dir} was solved for another config ({', '.join(diff[:4])}"
                          f"{' ...' if len(diff) > 4 else ''} differ); pass the config it was solved with")
    return d


def plan_summary(plan: Plan, arrays: dict) -> dict:
    """What simulation.json says of a plan solved here: cost, status, start, fixation order, the
    gaze's travel, its leads, the refinement's record when it was refined, and over the search's
    converged starts how many there were and their cost range (for the certainty-equivalent
    planner: whether every start found the same still-eye plan)."""
    metrics = analyse(arrays)
    out = {"source": "solved", "cost": plan.result.cost, "status": plan.result.status,
           "converged": plan.result.converged, "best_start": plan.start.name,
           "fixation_order": metrics["fixation_order"], "gaze_travel": gaze_travel(arrays),
           "gaze_lead_s": {g: v["lead_s"] for g, v in metrics["gaze_lead_s"].items()}}
    if "discretisation" in plan.extra:
        out["discretisation"] = plan.extra["discretisation"]
    if plan.search is not None:
        costs = [r.cost for r in plan.search.results if r.converged]
        plains = [r.cost for r, s in zip(plan.search.results, plan.search.starts) if s.stage == "plain"]
        out.update(starts=len(plan.search.results), starts_converged=len(costs),
                   converged_cost_range=[min(costs), max(costs)] if costs else None,
                   plain_start_cost=plains[0] if plains else None)
    return out


def _read_policy(s: RunSettings, problem: EyeHandProblem, path: Path, which: str, echo) -> PlannedPolicy:
    arrays = runs.read_plan(path, problem.N, problem.ocp.nx, problem.ocp.nu, s.simulate.policy != "open_loop")
    echo(f"plan ({which.replace('_', ' ')}): read from {path}")
    return PlannedPolicy(problem, arrays, {"source": str(path), "gaze_travel": gaze_travel(arrays)})


def _solved_policy(s: RunSettings, which: str, levels: int | None, echo, warn) -> tuple[RunSettings, PlannedPolicy]:
    """One planner's plan solved here by solve_plan at the step of `s`, then refined (refine_plan:
    to convergence, or by exactly `levels` halvings); the settings at its finest step with it."""
    ce, label = which == "certainty_equivalent", which.replace("_", " ")
    problem, _ = build(s, echo, warn, certainty_equivalent=ce)
    echo(f"plan ({label}): solving" + (" (costs at the means; belief terms dropped)" if ce else ""))
    plan = solve_plan(s, problem, echo, warn)
    s, problem, plan = refine_plan(s, problem, plan, echo, warn, levels)
    arrays = plan_arrays(s, problem, plan.result)
    summary = plan_summary(plan, arrays)
    echo(f"plan ({label}): {summary['status']}, cost {summary['cost']:.6g} at tau {s.tau:g} s, fixation order "
         f"{' -> '.join(summary['fixation_order']) or 'none'}, gaze travel {summary['gaze_travel']:.3g}")
    return s, PlannedPolicy(problem, arrays, summary)


def _halvings(record: dict | None) -> int:
    """How many halvings of the step a discretisation record made (0: none, or no record)."""
    return 0 if record is None else len(record["levels"]) - 1


def _source_search_step(source: Path) -> tuple[float, int, int] | None:
    """(tau, N, halvings) of the search behind a refined --from run (its summary's discretisation
    record), None for a run at its search's step."""
    record = runs.read_summary(source).data.get("discretisation") if (source / runs.SUMMARY).is_file() else None
    return None if record is None else (record["search_tau"], record["search_N"], _halvings(record))


def plan_policies(s: RunSettings, source: Path | None, echo=log, warn=warn) -> tuple[RunSettings, dict]:
    """Both planners' plans at one step, and the settings of that step (the trials'): each read
    from --from when it holds that planner's solution (eyehand-solve writes the belief plan,
    eyehand-simulate both), else solved.  A solved belief plan is refined to convergence in the
    step like eyehand-solve's (issue 22); the certainty-equivalent plan is searched at the same
    step as the belief plan's search and refined by as many halvings, so both run at one step
    (its own convergence is in its discretisation record)."""
    planned, fine, levels = {}, s, 0
    for which in PLANNERS:
        if source is not None and (source / PLAN_FILES[which]).is_file():
            problem, _ = build(s, echo, warn, certainty_equivalent=which == "certainty_equivalent")
            planned[which] = _read_policy(s, problem, source / PLAN_FILES[which], which, echo)
            if which == "belief" and (step := _source_search_step(source)) is not None:
                tau, N, levels = step
                fine, s = s, s.with_horizon(tau, N)  # the CE plan: searched at the belief plan's search step
            continue
        step_s, planned[which] = _solved_policy(s, which, None if which == "belief" else levels, echo, warn)
        if which == "belief":
            fine, levels = step_s, _halvings(planned[which].summary.get("discretisation"))
    if any(p.problem.N != fine.N for p in planned.values()):
        raise ConfigError(f"--from: {source} holds the two plans at different steps (N "
                          f"{', '.join(str(p.problem.N) for p in planned.values())}); solve them again without --from")
    return fine, planned


def simulate_figures(out_dir: Path, s: RunSettings, batches: dict, outcomes: dict, report: dict,
                     planned_means: dict) -> list[str]:
    """figure2.png (the model's figure 2, one panel per planner: the successful trials, the nominal
    plan `planned_means[which]` (N+1, 17) overlaid; and a panel of the leads of all trials against
    the paper's ~0.2 s) and outcomes.png."""
    from ..analysis.trial_plots import plot_figure2, plot_outcomes

    formats = s.output.formats
    panels = []
    for which, batch in batches.items():
        rows = outcomes[which].arrays("x")
        agg = report["planners"][which]
        ok = np.asarray(outcomes[which].success, bool)
        if not ok.any():  # nothing succeeded: draw all trials rather than none
            ok = np.ones_like(ok)
        kept = ok[np.asarray(rows["x_fixation_trial"], int)]  # the successful trials' fixations
        panels.append({"title": f"{which.replace('_', ' ')} plan, {s.simulate.policy}\n{int(ok.sum())} successful "
                                f"of {agg['trials']} trials drawn (failed left out)\n"
                                f"success {agg['success']['p']:.3f}, collision {agg['collision']['p']:.3f}",
                       "states": batch.true_states[ok], "fixation_xy": rows["x_fixation_xy"][kept],
                       "fixation_label": rows["x_fixation_label"][kept], "plan": planned_means[which],
                       "leads": {name: outcomes[which].lead_s[:, g] for g, name in enumerate(GATE_NAMES)},
                       "lead_label": f"{which.replace('_', ' ')} (all {agg['trials']} trials)"})
    written, _ = plot_figure2(panels, s.obstacle_size, out_dir / "figure2.png", formats=formats)
    more, _ = plot_outcomes(report["planners"], report["paired"], out_dir / "outcomes.png", formats=formats)
    return written + more


class SimulateOutput(NamedTuple):
    report: dict  # simulation.json's content
    out_dir: Path
    converged: bool  # both plans converged (or were read from --from)


def _say_failure(planners: dict, paired: dict, echo):
    f = paired["failure"]
    echo(f"failure (collision or a gate missed): belief {planners['belief']['failure']['p']:.3f}, certainty "
         f"equivalent {planners['certainty_equivalent']['failure']['p']:.3f}; difference {f['difference']:+.3f} "
         f"[{f['difference_ci95'][0]:+.3f}, {f['difference_ci95'][1]:+.3f}], McNemar exact p = "
         f"{f['mcnemar']['p_two_sided']:.3g} (discordant {f['mcnemar']['b']} / {f['mcnemar']['c']})")


def run_simulate(cfg: dict, config_path: str | None, from_dir: str | None = None, echo=log,
                 write_dir: Path | None = None) -> SimulateOutput:
    """The closed loop: both plans (belief space, certainty equivalent; solved, or read from
    `from_dir`), the trials of each in the same sampled worlds (simulation.engine), their outcomes
    and the paired comparison (simulation.outcomes), then the files: config.yaml, solution.npz and
    solution_ce.npz (the plans, so that the directory serves as --from again), simulation.json,
    trials.npz, figure2.png, outcomes.png.  `cfg` itself is not changed."""
    check_simulate_config(cfg)
    run = open_run(cfg, config_path, echo, write_dir, "-simulate")
    s, echo, sim = run.settings, run.echo, run.settings.simulate
    source = check_from_dir(from_dir, s.config) if from_dir is not None else None
    echo(f"eyehand-simulate: belief {s.belief}, N = {s.N}, tau = {s.tau} s; "
         f"{sim.trials} trials per planner, policy {sim.policy}, seed {s.seed}")
    with trials_executor(s) as executor:
        s, planned = plan_policies(s, source, echo, run.warn)
        worlds = sample_worlds(planned["belief"].problem, sim.trials, s.seed, sim.world)
        batches, outcomes, planners = {}, {}, {}
        for which in PLANNERS:
            batches[which], outcomes[which], planners[which] = run_trials(s, planned[which], worlds, which,
                                                                          executor, echo)
    report = {"settings": simulate_record(s, source), "plans": {which: planned[which].summary for which in PLANNERS},
              "planners": planners, "paired": compare_planners(outcomes["belief"], outcomes["certainty_equivalent"])}
    report["paired"]["first"], report["paired"]["second"] = PLANNERS
    if s.output.figures:
        report["figures"] = [str(run.out_dir / Path(p).name)
                             for p in simulate_figures(run.write_dir, s, batches, outcomes, report,
                                                       {w: planned[w].arrays["belief"] for w in PLANNERS})]
    plans = {PLAN_FILES[which]: planned[which].arrays for which in PLANNERS}
    runs.write_simulate(run.write_dir, s.config, plans, trials_arrays(planned["belief"].problem, worlds, batches, outcomes),
                        report)
    _say_failure(planners, report["paired"], echo)
    converged = all(p.summary.get("converged", True) for p in planned.values())
    return SimulateOutput(report, run.out_dir, converged)
