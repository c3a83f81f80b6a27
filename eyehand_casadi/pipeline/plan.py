"""Solving a plan: the settings' local solver, through the gaze-schedule search when enabled
(`solve_plan`), and what a plan is as files: solution.npz's arrays (`solution_arrays`) and the
near-optimal band of a search (`near_optimal`)."""
from __future__ import annotations

import contextlib
from typing import NamedTuple

import numpy as np

from ..analysis.metrics import analyse, path_length
from ..choices import METHODS, NLP_SOLVERS
from ..guesses import plain_guess
from ..model import layout
from ..problem import EyeHandProblem
from ..runs import read_warm_start
from ..search import SearchResult, Start, given_start, run_search, run_surrogate_search, starts_summary
from ..solvers.callbacks import IterationTable, replay
from ..solvers.result import SolverResult
from .build import WorkerSolve, build, dask_executor, local_solver, nlp_solver
from .context import log, warn
from .settings import RunSettings

# The surrogate search's belief: the marginal variances of a shared offset are the same for x and y
# (its blocks are identities), so the isotropic form holds the marginal problem exactly.
SURROGATE_BELIEF = "isotropic"
NEAR_OPTIMAL = 0.01  # plans within this fraction of the best cost are reported as near-optimal


class Plan(NamedTuple):
    """What `solve_plan` found: the result, the extra summary fields, the start it used, and the
    whole search (None without one)."""

    result: SolverResult
    extra: dict
    start: Start
    search: SearchResult | None = None


def solution_arrays(problem: EyeHandProblem, result: SolverResult) -> dict[str, np.ndarray]:
    """The solution.npz contract: t, mean, variance, controls, names, and solver extras."""
    mean, var = problem.split(result.X)
    arrays = {
        "t": problem.times(),
        "mean": mean,
        "variance": var,
        "controls": np.asarray(result.U),
        "state_names": np.array(layout.STATE_NAMES),
        "variance_names": np.array(layout.VARIANCE_NAMES),
        "belief": np.asarray(result.X),
        "fovea_radius": np.float64(problem.params.eta),
    }
    if result.costates is not None:
        arrays["costates"] = np.asarray(result.costates)
    for key in ("gains", "feedforward"):
        if result.info.get(key) is not None:
            arrays[key] = np.asarray(result.info[key])
    return arrays


def gaze_travel(arrays: dict) -> float:
    """The gaze's path length in a plan (scene widths): 0 for an eye that never moves."""
    return path_length(arrays["mean"], layout.GAZE)


def print_iteration_table(result: SolverResult, echo=log):
    """The iteration table of a finished DDP solve, from its log (the search runs starts silently
    in parallel, then shows the winner's table): the live table's callback, replayed."""
    replay(result.info.get("log", []), result.cost_history, (IterationTable(echo, header_every=0, summary=False),))


def print_timings(result: SolverResult, echo=log):
    t = result.info.get("timings", {})
    if t:
        echo("time: " + ", ".join(f"{k} {v:.3f} s" for k, v in t.items() if isinstance(v, float) and k != "per_iteration"))


def search_plans(s: RunSettings, problem: EyeHandProblem, echo=log, warn=warn, init_U0=None) -> SearchResult:
    """The settings' search with its local solver, the starts on search.executor; for the full
    belief with `search.surrogate`, on the marginal problem in the isotropic belief first
    (search.run_surrogate_search)."""
    sc, name = s.search, s.solver
    executor = dask_executor("search", sc.execution)  # None: StartRunner's forked local processes

    def solver_of(settings: RunSettings, p: EyeHandProblem, marginal: bool = False):  # on a cluster: its picklable twin
        return local_solver(settings, p, name, 0, echo, warn) if executor is None else \
            WorkerSolve(settings, name, marginal, p.certainty_equivalent)

    workers = sc.execution.workers
    with executor or contextlib.nullcontext():
        if not (sc.surrogate and s.belief == "full"):
            return run_search(problem, sc.options, solver_of(s, problem), workers, echo, init_U0, executor)
        stand_in_settings = s.with_belief(SURROGATE_BELIEF)
        echo(f"search: on the surrogate (the scene's correlations dropped, belief {SURROGATE_BELIEF}), then "
             f"its best {sc.options.surrogate_plans} plans re-solved in the full belief")
        stand_in, _ = build(stand_in_settings, echo, warn, marginal=True)
        return run_surrogate_search(problem, stand_in, sc.options, solver_of(s, problem),
                                    solver_of(stand_in_settings, stand_in, True), workers, echo, init_U0, executor)


def _warm_started(s: RunSettings, problem: EyeHandProblem, echo) -> tuple[SolverResult, Start, dict]:
    """An NLP solve from nlp.warm_start's solution (its costates as multipliers when saved)."""
    path = s.nlp_warm_start
    ws = read_warm_start(path, problem.N, problem.ocp.nx, problem.ocp.nu)
    echo(f"{s.solver}: warm start from {path}" + (" with its costates as multipliers" if ws["costates"] is not None else ""))
    result = nlp_solver(s, problem, s.solver, ws["costates"] is not None).solve(ws["U"], ws["X"], ws["costates"])
    return result, given_start("warm_start", ws["U"]), {"warm_start": path}


def _searched(s: RunSettings, problem: EyeHandProblem, echo, warn) -> tuple[SolverResult, Start, dict, SearchResult]:
    """The search's best plan, and the summary fields of its starts (and surrogate)."""
    n = s.search.options.refine_plans
    echo(f"search: schedules, hand routes, then the timing of the best {'plan' if n == 1 else f'{n} plans'}; "
         f"solver {s.solver}")
    search = search_plans(s, problem, echo, warn, s.search.init_controls)
    result, start = search.result, search.start
    extra = {"starts": starts_summary(search.starts, search.results),
             "best_start": {"index": search.best, "name": start.name, "stage": start.stage},
             "search_time_s": search.wall_time_s}
    if search.surrogate is not None:
        extra["surrogate"] = {"belief": SURROGATE_BELIEF, "plans": len(search.surrogate.starts),
                              "best_cost": search.surrogate.result.cost, "time_s": search.surrogate.wall_time_s}
    echo(f"search: {len(search.starts)} plans, best {search.best + 1} ({start.name}), cost {result.cost:.6g}; "
         f"{search.wall_time_s:.1f} s in all")
    if s.verbose >= 1 and s.solver in METHODS:
        echo("iterations of the best plan:")
        print_iteration_table(result, echo)
    return result, start, extra, search


def solve_plan(s: RunSettings, problem: EyeHandProblem, echo=log, warn=warn) -> Plan:
    """Solve with the settings' solver, through the gaze-schedule search when enabled.

    Returns the best result, the extra summary fields (`starts`, `best_start`, certificate) and
    the start it came from.  An NLP solver with `nlp.warm_start` starts from that solution
    (multipliers included) instead.
    """
    search = None
    if s.solver in NLP_SOLVERS and s.nlp_warm_start:
        result, start, extra = _warm_started(s, problem, echo)
    elif s.search.enabled:
        result, start, extra, search = _searched(s, problem, echo, warn)
    else:
        init = s.search.init_controls
        start = given_start("init", init) if init is not None else \
            given_start("plain", plain_guess(problem.scene, problem.N, problem.params.tau))
        result, extra = local_solver(s, problem, s.solver, s.verbose, echo, warn)(start.U0), {}
    if s.verbose >= 1:
        print_timings(result, echo)
    if s.solver in METHODS:
        extra.update({k: result.info.get(k) for k in ("certificate_min_eig_quu", "certificate_margin",
                                                     "certificate_margin_stage")})
    else:
        extra["primal_infeasibility"] = result.info.get("primal_infeasibility")
        extra["dual_infeasibility"] = result.info.get("dual_infeasibility")
    return Plan(result, extra, start, search)


def _plan_record(search: SearchResult, i: int, best: float, metrics: dict, leads: dict) -> dict:
    res, start = search.results[i], search.starts[i]
    return {"start": start.name, "stage": start.stage, "cost": res.cost, "excess": (res.cost - best) / abs(best),
            "fixation_order": metrics["fixation_order"], "gaze_lead_s": leads, "gates_passed": metrics["gates_passed"]}


def near_optimal(problem: EyeHandProblem, search: SearchResult, within: float = NEAR_OPTIMAL) -> dict:
    """The converged plans of a search within `within` of the best cost, distinct by their
    fixation order and leads (to 1 ms), each with its start, cost, order and leads; and the
    range of each gate's lead over them (the model's timing prediction is this band)."""
    best = search.result.cost
    plans, seen = [], set()
    for i in sorted(range(len(search.results)), key=lambda i: search.results[i].cost):
        res = search.results[i]
        if not res.converged or res.cost > best + within * abs(best):
            continue
        m = analyse(solution_arrays(problem, res))
        leads = {g: v["lead_s"] for g, v in m["gaze_lead_s"].items()}
        key = (tuple(m["fixation_order"]), tuple(None if v is None else round(v, 3) for v in leads.values()))
        if key not in seen:
            seen.add(key)
            plans.append(_plan_record(search, i, best, m, leads))
    orders = sorted({tuple(p["fixation_order"]) for p in plans})
    return {"within": within, "plans": plans, "lead_range_s": lead_range([p["gaze_lead_s"] for p in plans]),
            "fixation_orders": [list(o) for o in orders]}


def lead_range(leads: list[dict]) -> dict:
    """Each gate's [min, max] lead over plans' leads ({"left": s, "right": s}, None where a plan
    has no lead at that gate); None for a gate without any."""
    out = {}
    for g in ("left", "right"):
        vals = [p[g] for p in leads if p[g] is not None]
        out[g] = [min(vals), max(vals)] if vals else None
    return out
