"""The whole run: config -> model -> generated code -> solve -> analysis -> files.

This is the top layer: it is the only place that knows about configs, the eye-hand problem, the
solvers, the analysis and the output files together.
"""
from __future__ import annotations

import contextlib
import copy
import datetime as _dt
import functools
import sys
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import NamedTuple

import numpy as np

from . import config as config_mod
from .codegen import BuildInfo, CodegenOptions, compile_functions
from .executors import resolve_workers
from .guesses import plain_guess
from .io import write_json_atomic, write_npz_atomic, write_yaml_atomic
from .model import layout
from .ocp import COMPILED_FUNCTIONS
from .problem import EyeHandProblem, build_problem
from .search import SearchResult, Start, given_start, run_search, run_surrogate_search, starts_summary
from .solvers.callbacks import IterationTable, replay
from .solvers.common import METHODS, NLP_SOLVERS, DDPOptions
from .solvers.compare import compare_solutions, format_comparison
from .solvers.ddp import DDPSolver
from .solvers.nlp import NLPOptions, NLPSolver
from .solvers.result import SolverResult


def log(msg: str):
    print(msg, flush=True)


def warn(msg: str):
    print(msg, file=sys.stderr, flush=True)


def build(cfg: dict, echo=log, warn=warn, marginal: bool = False,
          certainty_equivalent: bool = False) -> tuple[EyeHandProblem, BuildInfo]:
    """The eye-hand problem of a config, with its derivatives compiled (or cached) when enabled;
    progress through `echo`, compiler warnings through `warn`.  `marginal`: the config's scene with
    its correlations dropped (problem.build_problem), in the config's (compact) belief;
    `certainty_equivalent`: its certainty-equivalent twin (problem.build_problem)."""
    t0 = time.perf_counter()
    params = config_mod.model_parameters(cfg)
    scene = config_mod.scene(cfg)
    problem = build_problem(params, scene, cfg["horizon"]["N"], cfg["belief"], marginal, certainty_equivalent)
    model_time = time.perf_counter() - t0
    cg = codegen_options(cfg)
    full = cfg["belief"] == "full"
    if cg.enabled and not (full and not cg.compile_full):
        per_stage = {k: problem.ocp.functions[k] for k in COMPILED_FUNCTIONS}
        flags = cg.flags_full if full else cg.flags
        if full:
            echo(f"code generation: the full belief's derivatives are large; compiling with {flags} "
                 "(minutes the first time, cached afterwards)")
        compiled, info = compile_functions(
            per_stage, problem.ocp.name, compiler=cg.compiler, flags=flags,
            cache_dir=cg.cache_dir, log=warn,
        )
        problem.ocp.use_functions(compiled)
    else:
        why = "code generation disabled" if not cg.enabled else \
            "belief full: CasADi's virtual machine (codegen.compile_full is false)"
        info = BuildInfo(False, False, 0.0, 0.0, None, None, cg.compiler, cg.flags, why)
    info.model_time_s = model_time
    if info.compiled:
        how = "cached library" if info.cached else f"fresh build, {info.build_time_s:.1f} s"
        echo(f"code generation: {how} ({Path(info.library).name}, flags {info.flags})")
    else:
        why = "see the warning above" if info.message.startswith("warning:") else info.message
        echo(f"code generation: off ({why})")
    check_initial_rollout(cfg, problem)
    return problem, info


def print_once(emit=warn):
    """`emit` that passes each distinct message once: the derivatives and the DDP iteration fall
    back for the same reason (no compiler, a bad flag), which a run says once."""
    seen = set()

    def once(msg: str):
        if msg not in seen:
            seen.add(msg)
            emit(msg)

    return once


def check_initial_rollout(cfg: dict, problem: EyeHandProblem):
    """A config that passes validation can still make the belief overflow (extreme but valid values
    together); say so before any solve, naming the numbers that differ from the defaults."""
    U0 = plain_guess(problem.scene, problem.N, problem.params.tau)
    with np.errstate(all="ignore"):
        X, cost = problem.ocp.rollout(U0)
    if np.all(np.isfinite(X)) and np.isfinite(cost):
        return
    keys = config_mod.changed_keys(cfg) or ["config"]
    raise config_mod.ConfigError(
        f"{', '.join(keys)}: expected values for which the belief stays finite; the rollout of the plain "
        "initial guess is not finite with these values (the numbers that differ from the defaults)")


def ddp_backend(cfg: dict) -> str:
    """The DDP backend a config asks for: the compiled iteration needs code generation."""
    return cfg["solver"]["backend"] if cfg["codegen"]["enabled"] else "numpy"


def codegen_options(cfg: dict) -> CodegenOptions:
    """The config's `codegen` section as the CodegenOptions every compiled part uses."""
    return CodegenOptions(**cfg["codegen"])


def default_out_dir(config_path: str | None) -> Path:
    name = Path(config_path).stem if config_path else "default"
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path("runs") / f"{name}-{stamp}"
    n = 1
    while out.exists():
        n += 1
        out = Path("runs") / f"{name}-{stamp}-{n}"
    return out


@dataclass
class RunOutput:
    problem: EyeHandProblem
    result: SolverResult
    summary: dict
    out_dir: Path
    arrays: dict | None = None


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
    gains = result.info.get("gains")
    if gains is not None:
        arrays["gains"] = np.asarray(gains)
    ff = result.info.get("feedforward")
    if ff is not None:
        arrays["feedforward"] = np.asarray(ff)
    return arrays


def base_summary(cfg: dict, problem: EyeHandProblem, result: SolverResult, info: BuildInfo) -> dict:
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
        "belief": cfg["belief"],
        "N": cfg["horizon"]["N"],
        "tau": cfg["horizon"]["tau"],
        "horizon_s": cfg["horizon"]["N"] * cfg["horizon"]["tau"],
        "seed": cfg["seed"],
    }


def write_run(out_dir: Path, cfg: dict, arrays: dict, summary: dict):
    """The three contract files, each written whole or not at all."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_yaml_atomic(out_dir / "config.yaml", cfg)
    write_npz_atomic(out_dir / "solution.npz", **arrays)
    write_json_atomic(out_dir / "summary.json", summary)


def ddp_options(cfg: dict, method: str | None = None) -> DDPOptions:
    """The config's `solver` section as DDPOptions (its keys that are DDPOptions fields)."""
    sv = cfg["solver"]
    names = {f.name for f in fields(DDPOptions)}
    return DDPOptions(method=method or sv["name"], **{k: v for k, v in sv.items() if k in names and k != "method"})


def ddp_solver(cfg: dict, problem: EyeHandProblem, method: str | None = None, echo=log, warn=warn) -> DDPSolver:
    """The DDP solver of a config, built once (its compiled iteration built or loaded here, before
    the search forks its workers, so every start uses it)."""
    solver = DDPSolver(problem.ocp, ddp_options(cfg, method), ddp_backend(cfg), codegen_options(cfg), log=warn)
    if ddp_backend(cfg) == "compiled":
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


def print_iteration_table(result: SolverResult, echo=log):
    """The iteration table of a finished DDP solve, from its log (the search runs starts silently
    in parallel, then shows the winner's table): the live table's callback, replayed."""
    replay(result.info.get("log", []), result.cost_history, (IterationTable(echo, header_every=0, summary=False),))


def print_timings(result: SolverResult, echo=log):
    t = result.info.get("timings", {})
    if t:
        echo("time: " + ", ".join(f"{k} {v:.3f} s" for k, v in t.items() if isinstance(v, float) and k != "per_iteration"))


def nlp_options(cfg: dict) -> NLPOptions:
    """The config's `nlp` section as NLPOptions (its keys that are NLPOptions fields)."""
    names = {f.name for f in fields(NLPOptions)}
    return NLPOptions(**{k: v for k, v in cfg["nlp"].items() if k in names})


def nlp_solver(cfg: dict, problem: EyeHandProblem, name: str, warm_start: bool = False) -> NLPSolver:
    """The multiple-shooting NLP solver `name` of a config, built once (JIT when nlp.codegen)."""
    codegen = codegen_options(cfg) if cfg["nlp"]["codegen"] else None
    return NLPSolver(problem.ocp, name, nlp_options(cfg), codegen, warm_start)


def load_warm_start(path: str, problem: EyeHandProblem) -> dict:
    """States, controls and costates of a saved solution.npz, checked against the problem."""
    return config_mod.read_warm_start(path, problem.N, problem.ocp.nx, problem.ocp.nu)


def local_solver(cfg: dict, problem: EyeHandProblem, name: str | None = None, verbose: int = 0, echo=log, warn=warn):
    """A function U0 -> SolverResult for the named solver (default: the config's), whose solver
    object is built here once."""
    name = name or cfg["solver"]["name"]
    if name in METHODS:
        return functools.partial(ddp_solver(cfg, problem, name, echo, warn).solve,
                                 callbacks=iteration_callbacks(verbose, echo))
    return nlp_solver(cfg, problem, name).solve


def worker_store() -> dict | None:
    """The dict this dask worker keeps for what is built once per worker (problems, solvers, trial
    engines), None outside a dask worker."""
    try:
        from distributed import get_worker

        return get_worker().__dict__.setdefault("eyehand_built", {})
    except (ImportError, ValueError):  # not on a dask worker
        return None


class BuiltPerWorker:
    """A picklable job for a dask cluster: it carries a config (and what `part` names), and builds
    what it runs on (`build()`: a problem, a solver, a trial engine) once per dask worker, kept on
    the Worker object for its later tasks; outside a dask worker, once per object.  The compiled
    libraries come from the worker's disk cache (README, Sweeps)."""

    def __init__(self, cfg: dict, part: str):
        self.cfg, self.part = copy.deepcopy(cfg), part
        self.cfg["search"].update(executor="local", workers=1)
        self.cfg["simulate"].update(executor="local", workers=1)
        self._local = None

    def __getstate__(self):
        return {**self.__dict__, "_local": None}

    def build(self):
        raise NotImplementedError

    def built(self):
        import json

        store = worker_store()
        if store is None:
            if self._local is None:
                self._local = self.build()
            return self._local
        key = json.dumps([type(self).__name__, self.cfg, self.part], sort_keys=True, default=str)
        if key not in store:
            store[key] = self.build()
        return store[key]


class WorkerSolve(BuiltPerWorker):
    """A picklable U0 -> SolverResult for the search's starts on dask workers (part: the solver's
    name; marginal: on the problem without its correlations, the surrogate's)."""

    def __init__(self, cfg: dict, name: str, marginal: bool = False):
        super().__init__(cfg, f"{name} marginal" if marginal else name)
        self.name, self.marginal = name, marginal

    def build(self):
        problem, _ = build(self.cfg, lambda m: None, print_once(), marginal=self.marginal)
        return local_solver(self.cfg, problem, self.name, 0, lambda m: None, print_once())

    def __call__(self, U0: np.ndarray) -> SolverResult:
        return self.built()(U0)


def dask_executor(cfg: dict, section: str):
    """The DaskExecutor of `section`'s scheduler (search or simulate) when its executor is dask,
    else None; an unreachable scheduler is a ConfigError naming `section`.scheduler (within 5 s)."""
    if cfg[section]["executor"] != "dask":
        return None
    from .executors import DaskExecutor, SchedulerError

    try:
        return DaskExecutor(address=cfg[section]["scheduler"])
    except SchedulerError as e:
        raise config_mod.ConfigError(f"{section}.scheduler: {e}")


class Plan(NamedTuple):
    """What `solve_plan` found: the result, the extra summary fields, the start it used, and the
    whole search (None without one)."""

    result: SolverResult
    extra: dict
    start: Start
    search: SearchResult | None = None


def search_plans(cfg: dict, problem: EyeHandProblem, echo=log, warn=warn, init_U0=None) -> SearchResult:
    """The config's search with its local solver, the starts on search.executor; for the full
    belief with `search.surrogate`, on the marginal problem in the isotropic belief first
    (search.run_surrogate_search)."""
    sc, name = cfg["search"], cfg["solver"]["name"]
    executor = dask_executor(cfg, "search")  # None: StartRunner's forked local processes

    def solver_of(c: dict, p: EyeHandProblem, marginal: bool = False):  # on a cluster: its picklable twin
        return local_solver(c, p, name, 0, echo, warn) if executor is None else WorkerSolve(c, name, marginal)

    with executor or contextlib.nullcontext():
        if not (sc["surrogate"] and cfg["belief"] == "full"):
            return run_search(problem, sc, solver_of(cfg, problem), sc["workers"], echo, init_U0, executor)
        stand_in_cfg = {**cfg, "belief": SURROGATE_BELIEF}
        echo(f"search: on the surrogate (the scene's correlations dropped, belief {SURROGATE_BELIEF}), then "
             f"its best {sc['surrogate_plans']} plans re-solved in the full belief")
        stand_in, _ = build(stand_in_cfg, echo, warn, marginal=True)
        return run_surrogate_search(problem, stand_in, sc, solver_of(cfg, problem), solver_of(stand_in_cfg, stand_in, True),
                                    sc["workers"], echo, init_U0, executor)


def solve_plan(cfg: dict, problem: EyeHandProblem, echo=log, warn=warn) -> Plan:
    """Solve with the config's solver, through the gaze-schedule search when enabled.

    Returns the best result, the extra summary fields (`starts`, `best_start`, certificate) and
    the start it came from.  An NLP solver with `nlp.warm_start` starts from that solution
    (multipliers included) instead.
    """
    name = cfg["solver"]["name"]
    verbose = cfg["solver"]["verbose"]
    sc = cfg["search"]
    extra = {}
    search = None
    init_U0 = config_mod.load_init_controls(cfg) if sc["init"] else None
    if name in NLP_SOLVERS and cfg["nlp"]["warm_start"]:
        ws = load_warm_start(cfg["nlp"]["warm_start"], problem)
        echo(f"{name}: warm start from {cfg['nlp']['warm_start']}" + (" with its costates as multipliers" if ws["costates"] is not None else ""))
        result = nlp_solver(cfg, problem, name, ws["costates"] is not None).solve(ws["U"], ws["X"], ws["costates"])
        extra["warm_start"] = cfg["nlp"]["warm_start"]
        start = given_start("warm_start", ws["U"])
    elif sc["enabled"]:
        echo(f"search: schedules, hand routes, then the timing of the best {sc['refine_plans']} plans; solver {name}")
        search = search_plans(cfg, problem, echo, warn, init_U0)
        result, start = search.result, search.start
        extra["starts"] = starts_summary(search.starts, search.results)
        extra["best_start"] = {"index": search.best, "name": start.name, "stage": start.stage}
        extra["search_time_s"] = search.wall_time_s
        if search.surrogate is not None:
            extra["surrogate"] = {"belief": SURROGATE_BELIEF, "plans": len(search.surrogate.starts),
                                  "best_cost": search.surrogate.result.cost,
                                  "time_s": search.surrogate.wall_time_s}
        echo(f"search: {len(search.starts)} plans, best {search.best + 1} ({start.name}), cost {result.cost:.6g}; "
             f"{search.wall_time_s:.1f} s in all")
        if verbose >= 1 and name in METHODS:
            echo("iterations of the best plan:")
            print_iteration_table(result, echo)
    else:
        start = given_start("init", init_U0) if init_U0 is not None else \
            given_start("plain", plain_guess(problem.scene, problem.N, problem.params.tau))
        result = local_solver(cfg, problem, name, verbose, echo, warn)(start.U0)
    if verbose >= 1:
        print_timings(result, echo)
    if name in METHODS:
        extra.update({k: result.info.get(k) for k in ("certificate_min_eig_quu", "certificate_margin",
                                                     "certificate_margin_stage")})
    else:
        extra["primal_infeasibility"] = result.info.get("primal_infeasibility")
        extra["dual_infeasibility"] = result.info.get("dual_infeasibility")
    return Plan(result, extra, start, search)


def write_figures(out_dir: Path, cfg: dict, arrays: dict, metrics: dict, result: SolverResult, echo=log) -> list[str]:
    from .analysis import plots

    formats = tuple(cfg["output"]["formats"])
    written = []
    for fn, name in ((plots.plot_plane, "plane"), (plots.plot_time, "time"), (plots.plot_uncertainty, "uncertainty")):
        paths, _ = fn(arrays, metrics, out_dir / f"{name}.png", formats=formats)
        written += [str(p) for p in paths]
    grad = [e.get("grad") for e in result.info.get("log", []) if e.get("accepted")] or None
    paths, _ = plots.plot_convergence(result.cost_history, grad, out_dir / "convergence.png", formats=formats)
    written += [str(p) for p in paths]
    if cfg["output"]["animate"]:
        from .analysis.animation import animate

        path, _ = animate(arrays, out_dir / f"movie.{cfg['output']['animation_format']}")
        written.append(str(path))
    return written


def with_output_dir(cfg: dict, config_path: str | None, suffix: str = "") -> dict:
    """A copy of `cfg` whose output.dir is set (runs/<config name>-<timestamp><suffix> if null)."""
    out = copy.deepcopy(cfg)
    if not out["output"]["dir"]:
        d = default_out_dir(config_path)
        out["output"]["dir"] = str(d.with_name(d.name + suffix))
    return out


# The surrogate search's belief: the marginal variances of a shared offset are the same for x and y
# (its blocks are identities), so the isotropic form holds the marginal problem exactly.
SURROGATE_BELIEF = "isotropic"
NEAR_OPTIMAL = 0.01  # plans within this fraction of the best cost are reported as near-optimal


def near_optimal(problem: EyeHandProblem, search: SearchResult, within: float = NEAR_OPTIMAL) -> dict:
    """The converged plans of a search within `within` of the best cost, distinct by their
    fixation order and leads (to 1 ms), each with its start, cost, order and leads; and the
    range of each gate's lead over them (the model's timing prediction is this band)."""
    from .analysis.metrics import analyse

    best = search.result.cost
    plans, seen = [], set()
    for i in sorted(range(len(search.results)), key=lambda i: search.results[i].cost):
        res = search.results[i]
        if not res.converged or res.cost > best + within * abs(best):
            continue
        m = analyse(solution_arrays(problem, res))
        leads = {g: v["lead_s"] for g, v in m["gaze_lead_s"].items()}
        key = (tuple(m["fixation_order"]), tuple(None if v is None else round(v, 3) for v in leads.values()))
        if key in seen:
            continue
        seen.add(key)
        plans.append({"start": search.starts[i].name, "stage": search.starts[i].stage, "cost": res.cost,
                      "excess": (res.cost - best) / abs(best), "fixation_order": m["fixation_order"],
                      "gaze_lead_s": leads, "gates_passed": m["gates_passed"]})
    lead_range = {}
    for g in ("left", "right"):
        vals = [p["gaze_lead_s"][g] for p in plans if p["gaze_lead_s"][g] is not None]
        lead_range[g] = [min(vals), max(vals)] if vals else None
    orders = sorted({tuple(p["fixation_order"]) for p in plans})
    return {"within": within, "plans": plans, "lead_range_s": lead_range,
            "fixation_orders": [list(o) for o in orders]}


def summarise(cfg: dict, problem: EyeHandProblem, plan: Plan, info: BuildInfo, arrays: dict) -> tuple[dict, dict]:
    """summary.json's content (without the figures) and the metrics of the solution."""
    from .analysis.metrics import analyse

    summary = base_summary(cfg, problem, plan.result, info)
    summary.update(plan.extra)
    metrics = analyse(arrays)
    for key in ("fixations", "fixation_order", "gaze_lead_s", "gates_passed", "terminal_error",
                "min_obstacle_distance", "max_hand_step", "saccades", "pursuit_fraction",
                "hand_speed_between_obstacles"):
        summary[key] = metrics.get(key)
    if plan.search is not None:
        summary["near_optimal"] = near_optimal(problem, plan.search)
    return summary, metrics


def run_solve(cfg: dict, config_path: str | None, echo=log, write_dir: Path | None = None) -> RunOutput:
    """build -> solve_plan -> summarise -> figures -> write_run, into cfg's output.dir (a fresh
    runs/ directory when null); `cfg` itself is not changed.  The files go to `write_dir` when
    given (eyehand_casadi.api passes a staging directory that it publishes as a whole)."""
    cfg = with_output_dir(cfg, config_path)
    out_dir = Path(cfg["output"]["dir"])
    write_dir = Path(write_dir) if write_dir is not None else out_dir
    warn_once = print_once()
    echo(f"eyehand-solve: belief {cfg['belief']}, N = {cfg['horizon']['N']}, tau = {cfg['horizon']['tau']} s, "
         f"solver {cfg['solver']['name']}")
    problem, info = build(cfg, echo, warn_once)
    plan = solve_plan(cfg, problem, echo, warn_once)
    result = plan.result
    arrays = solution_arrays(problem, result)
    arrays["obstacle_size"] = np.float64(2 * cfg["scene"]["obstacle_size"])  # drawn side of a square
    summary, metrics = summarise(cfg, problem, plan, info, arrays)
    if cfg["output"]["figures"]:
        summary["figures"] = [str(out_dir / Path(p).name)
                              for p in write_figures(write_dir, cfg, arrays, metrics, result, echo)]
    write_run(write_dir, cfg, arrays, summary)
    echo(f"status {result.status}, cost {result.cost:.6g}, {result.iterations} iterations, "
         f"{result.wall_time_s:.2f} s; fixation order: {' -> '.join(summary['fixation_order'] or [])}")
    if "near_optimal" in summary:
        near = summary["near_optimal"]
        echo(f"near-optimal (within {100 * near['within']:.0f}%): {len(near['plans'])} plans; leads "
             + ", ".join(f"{g} {b[0]:.2f}-{b[1]:.2f} s" for g, b in near["lead_range_s"].items() if b))
    return RunOutput(problem, result, summary, out_dir, arrays)


def check_compare_config(cfg: dict):
    """eyehand-compare starts the NLP solvers from DDP's guess and solution: a warm start is refused."""
    if cfg["nlp"]["warm_start"]:
        raise config_mod.ConfigError(
            "nlp.warm_start: expected null for eyehand-compare (it starts the NLP solvers from the DDP "
            "solution and from DDP's initial guess); the warm start is for eyehand-solve --solver ipopt|fatrop")


def run_compare(cfg: dict, config_path: str | None, solvers=("ipopt",), cold: bool = True, echo=log,
                write_dir: Path | None = None) -> dict:
    """DDP against NLP solvers on the same problem and from the same initial guess (the best DDP start).

    1. DDP through the search (or from the plain guess); 2. each NLP solver cold from the same
    guess (unless cold=False); 3. the NLP's KKT residuals at the DDP solution with the DDP costates
    as multipliers; 4. each NLP solver warm started at the DDP solution with those multipliers (the
    polish).  The verdict `agree` compares DDP with the polished solution of the first solver (and
    requires every polished solver to agree); cold solves are reported beside it, and a different
    local minimum is said plainly with both costs.  `cfg` itself is not changed.
    """
    check_compare_config(cfg)
    cfg = with_output_dir(cfg, config_path, "-compare")
    cfg["solver"]["name"] = "ddp"
    out_dir = Path(cfg["output"]["dir"])
    write_dir = Path(write_dir) if write_dir is not None else out_dir
    warn_once = print_once()
    echo(f"eyehand-compare: belief {cfg['belief']}, N = {cfg['horizon']['N']}, tau = {cfg['horizon']['tau']} s, "
         f"DDP against {', '.join(solvers)}")
    problem, info = build(cfg, echo, warn_once)
    plan = solve_plan(cfg, problem, echo, warn_once)
    ddp, U0, start_name = plan.result, plan.start.U0, plan.start.name
    tol = dict(cfg["compare"])
    reports = {}
    for solver in solvers:
        entry = {}
        nlp = nlp_solver(cfg, problem, solver, warm_start=not cold)
        if cold:
            echo(f"{solver}: cold start from the same initial guess as DDP ({start_name}) ...")
            res = nlp.solve(U0)
            echo(f"{solver}: cold {res.status}, cost {res.cost:.9g}, {res.iterations} iterations, {res.wall_time_s:.1f} s")
            rep = compare_solutions(problem.ocp, ddp, res, tol)
            entry["cold_start"] = {k: rep.get(k) for k in ("nlp", "cost_rel_diff", "max_abs_du", "max_abs_dx", "agree", "note")}
            echo(f"{solver}: cold start: {rep.get('note')}")
        echo(f"{solver}: polish, warm started at the DDP solution with its costates as multipliers ...")
        polish = nlp.solve(ddp.U, ddp.X, costates_init=ddp.costates)
        rep = compare_solutions(problem.ocp, ddp, polish, tol)
        entry.update(rep)
        reports[solver] = entry
        echo("")
        echo(format_comparison(rep))
        echo("")
    first = reports[solvers[0]]
    report = dict(first)
    report["agree"] = all(r["agree"] for r in reports.values())
    report["solvers"] = reports
    report["initial_guess"] = start_name
    report["config"] = {"belief": cfg["belief"], "N": cfg["horizon"]["N"], "tau": cfg["horizon"]["tau"]}
    write_dir.mkdir(parents=True, exist_ok=True)
    write_yaml_atomic(write_dir / "config.yaml", cfg)
    write_json_atomic(write_dir / "comparison.json", report)
    echo(f"agree: {'true' if report['agree'] else 'false'}  (DDP against the polished {', '.join(solvers)})")
    echo(f"wrote {out_dir}/comparison.json")
    return report



def gaze_travel(arrays: dict) -> float:
    """The gaze's path length in a plan (scene widths): 0 for an eye that never moves."""
    from .analysis.metrics import path_length

    return path_length(arrays["mean"], layout.GAZE)

# ------------------------------------------------------------------------------------------------
# The closed loop: eyehand-simulate
# ------------------------------------------------------------------------------------------------
PLANNERS = ("belief", "certainty_equivalent")  # the two planners, the belief-space one first
PLANNER_PREFIX = {"belief": "belief", "certainty_equivalent": "ce"}  # their files and array names
PLAN_FILES = {"belief": "solution.npz", "certainty_equivalent": "solution_ce.npz"}
# A --from run must have been solved for the same problem: these sections must agree.
SAME_PROBLEM_SECTIONS = ("horizon", "belief", "model", "cost", "scene", "prior")


class PlannedPolicy(NamedTuple):
    """One planner's plan as the trials use it: its problem, the solution.npz arrays, a summary."""

    problem: EyeHandProblem
    arrays: dict
    summary: dict


def check_from_dir(from_dir: str, cfg: dict) -> Path:
    """The run directory of --from, checked before any work: it holds config.yaml and
    solution.npz of a run solved for the same problem (SAME_PROBLEM_SECTIONS) as `cfg`."""
    d = Path(from_dir)
    if not d.is_dir():
        raise config_mod.ConfigError(f"--from: {from_dir} is not a directory (expected a run directory of eyehand-solve)")
    for name in ("solution.npz", "config.yaml"):
        if not (d / name).is_file():
            raise config_mod.ConfigError(f"--from: {from_dir} has no {name} (expected a run directory of eyehand-solve "
                                         "or eyehand-simulate)")
    try:
        theirs = config_mod.load_config(d / "config.yaml")
    except config_mod.ConfigError as e:
        raise config_mod.ConfigError(f"--from: {from_dir}/config.yaml is not a valid config ({e})")
    diff = [k for s in SAME_PROBLEM_SECTIONS for k in config_mod.differing_keys({s: cfg[s]}, {s: theirs[s]})]
    if diff:
        raise config_mod.ConfigError(f"--from: {from_dir} was solved for another config ({', '.join(diff[:4])}"
                                     f"{' ...' if len(diff) > 4 else ''} differ); pass the config it was solved with")
    return d


def read_plan(path: Path, problem: EyeHandProblem, policy: str) -> dict:
    """solution.npz's arrays, checked against the problem (and the gains the policy needs)."""
    want = {"controls": (problem.N, problem.ocp.nu), "belief": (problem.N + 1, problem.ocp.nx)}
    if policy != "open_loop":
        want["gains"] = (problem.N, problem.ocp.nu, problem.ocp.nx)
    return config_mod.read_solution(path, "--from", want, tuple(want),
                                    {"gains": " (a solve by Ipopt or fatrop has none; policy open_loop needs no gains)"})


def plan_summary(problem: EyeHandProblem, plan: Plan, arrays: dict) -> dict:
    """What simulation.json says of a plan solved here: cost, status, start, fixation order, the
    gaze's travel, and over the search's converged starts how many there were and their cost range
    (for the certainty-equivalent planner: whether every start found the same still-eye plan)."""
    from .analysis.metrics import analyse

    out = {"source": "solved", "cost": plan.result.cost, "status": plan.result.status,
           "converged": plan.result.converged, "best_start": plan.start.name,
           "fixation_order": analyse(arrays)["fixation_order"], "gaze_travel": gaze_travel(arrays)}
    if plan.search is not None:
        costs = [r.cost for r in plan.search.results if r.converged]
        plains = [r.cost for r, s in zip(plan.search.results, plan.search.starts) if s.stage == "plain"]
        out.update(starts=len(plan.search.results), starts_converged=len(costs),
                   converged_cost_range=[min(costs), max(costs)] if costs else None,
                   plain_start_cost=plains[0] if plains else None)
    return out


def plan_policy(cfg: dict, which: str, from_dir: Path | None, echo=log, warn=warn) -> PlannedPolicy:
    """One planner's problem and plan: read from --from when it holds this planner's solution
    (eyehand-solve writes the belief plan, eyehand-simulate both), else solved by solve_plan."""
    ce = which == "certainty_equivalent"
    problem, info = build(cfg, echo, warn, certainty_equivalent=ce)
    policy = cfg["simulate"]["policy"]
    if from_dir is not None and (from_dir / PLAN_FILES[which]).is_file():
        arrays = read_plan(from_dir / PLAN_FILES[which], problem, policy)
        echo(f"plan ({which.replace('_', ' ')}): read from {from_dir / PLAN_FILES[which]}")
        return PlannedPolicy(problem, arrays, {"source": str(from_dir / PLAN_FILES[which]),
                                               "gaze_travel": gaze_travel(arrays)})
    echo(f"plan ({which.replace('_', ' ')}): solving" + (" (costs at the means; belief terms dropped)" if ce else ""))
    plan = solve_plan(cfg, problem, echo, warn)
    arrays = solution_arrays(problem, plan.result)
    arrays["obstacle_size"] = np.float64(2 * cfg["scene"]["obstacle_size"])
    summary = plan_summary(problem, plan, arrays)
    echo(f"plan ({which.replace('_', ' ')}): {summary['status']}, cost {summary['cost']:.6g}, fixation order "
         f"{' -> '.join(summary['fixation_order']) or 'none'}, gaze travel {summary['gaze_travel']:.3g}")
    return PlannedPolicy(problem, arrays, summary)


def check_simulate_config(cfg: dict):
    """What eyehand-simulate needs beyond a valid config, checked before anything is built: the
    feedback and replan policies use DDP's gains, which the NLP solvers do not give."""
    policy = cfg["simulate"]["policy"]
    if policy != "open_loop" and cfg["solver"]["name"] not in METHODS:
        raise config_mod.ConfigError(f"simulate.policy: {policy} needs DDP's feedback gains; solver.name "
                                     f"{cfg['solver']['name']} gives none (use policy open_loop, or solver ddp | ilqr)")


def world_setting(cfg: dict) -> dict:
    """The `world` section as the trial engine takes it (a fixed scene as target and 4 obstacles)."""
    world = cfg["world"]
    scene = world["scene"]
    if scene is not None:
        scene = {"target": scene["target"], "obstacles": scene["gates"]["left"] + scene["gates"]["right"]}
    return {"prior_scale": world["prior_scale"], "scene": scene}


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


def trial_solver_factory(cfg: dict):
    """ocp -> the config's DDP solver (DDP if solver.name is an NLP solver), for `replan`."""
    method = cfg["solver"]["name"] if cfg["solver"]["name"] in METHODS else "ddp"
    options, backend, codegen = ddp_options(cfg, method), ddp_backend(cfg), codegen_options(cfg)
    return lambda ocp: DDPSolver(ocp, options, backend, codegen, log=lambda msg: None)


class WorkerTrials(BuiltPerWorker):
    """A picklable slice of trials -> the engine's part (TrialEngine.run_part) for the trials on
    dask workers (part: the planner, `belief` or `certainty_equivalent`).  It carries the plan's
    arrays; each worker builds the planner's problem and a one-process TrialEngine once, and draws
    its slice's worlds itself (trial i's draws depend only on (seed, i): the same worlds as the
    local run's)."""

    def __init__(self, cfg: dict, which: str, arrays: dict):
        super().__init__(cfg, which)
        self.plan = {k: arrays[k] for k in ("controls", "belief", "gains") if k in arrays}

    def build(self):
        from .simulation.engine import TrialEngine

        problem, _ = build(self.cfg, lambda m: None, print_once(),
                           certainty_equivalent=self.part == "certainty_equivalent")
        return problem, TrialEngine(problem, codegen_options(self.cfg), 1, trial_solver_factory(self.cfg))

    def __call__(self, trials: slice) -> tuple:
        from .simulation.worlds import sample_worlds

        problem, engine = self.built()
        sim = self.cfg["simulate"]
        worlds = sample_worlds(problem, trials.stop - trials.start, self.cfg["seed"], world_setting(self.cfg),
                               first=trials.start)
        return engine.run_part(self.plan, sim["policy"], worlds, sim["replan_every"])


def trials_executor(cfg: dict):
    """The executor of the trials (simulate.executor): the DaskExecutor of simulate.scheduler
    (opened before the plans are solved, so that an unreachable one is an error at once), or a
    LocalExecutor of simulate.workers."""
    from .executors import LocalExecutor

    return dask_executor(cfg, "simulate") or LocalExecutor(resolve_workers(cfg["simulate"]["workers"]))


def run_trials(cfg: dict, planned: PlannedPolicy, worlds, which: str, executor, echo=log):
    """The trials of one planner (`which`, of PLANNERS) in `worlds` with the config's policy, on
    `executor` (trials_executor), and their outcomes and aggregates; progress through `echo`.
    Local: simulation.engine.simulate_trials on this machine (threads of the generated map; forked
    processes of `executor` for replan); dask: slices of trials as tasks of the cluster
    (WorkerTrials), the same trials' results."""
    import math

    from .executors import DaskExecutor
    from .simulation.engine import join_parts, simulate_trials, trial_slices
    from .simulation.outcomes import aggregate, evaluate_trials

    sim, label = cfg["simulate"], which.replace("_", " ")
    T, t0, workers = worlds.trials, time.perf_counter(), executor.workers
    progress = ProgressMap(executor, T, label, echo)
    if isinstance(executor, DaskExecutor):
        slices = trial_slices(T, max(1, math.ceil(T / (4 * workers))))  # a few slices per worker, for balance
        batch = join_parts(progress.map(WorkerTrials(cfg, which, planned.arrays), slices), sim["policy"])
    else:
        kwargs = {"replan_every": sim["replan_every"], "workers": workers, "codegen": codegen_options(cfg)}
        if sim["policy"] == "replan":
            kwargs.update(solver_factory=trial_solver_factory(cfg), chunk=max(1, math.ceil(T / (10 * workers))),
                          executor=progress)
        batch = simulate_trials(planned.problem, planned.arrays, sim["policy"], worlds, **kwargs)
    elapsed = time.perf_counter() - t0
    outcomes = evaluate_trials(planned.problem, planned.problem.times(), batch.true_states, batch.controls,
                               cfg["scene"]["obstacle_size"])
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


def simulate_figures(out_dir: Path, cfg: dict, batches: dict, outcomes: dict, report: dict) -> list[str]:
    """figure2.png (the model's figure 2, one panel per planner) and outcomes.png."""
    from .analysis.trial_plots import plot_figure2, plot_outcomes

    formats = tuple(cfg["output"]["formats"])
    panels = []
    for which, batch in batches.items():
        rows = outcomes[which].arrays("x")
        agg = report["planners"][which]
        panels.append({"title": f"{which.replace('_', ' ')} plan, {cfg['simulate']['policy']}: {agg['trials']} trials\n"
                                f"success {agg['success']['p']:.3f}, collision {agg['collision']['p']:.3f}",
                       "states": batch.true_states, "fixation_xy": rows["x_fixation_xy"],
                       "fixation_label": rows["x_fixation_label"]})
    written, _ = plot_figure2(panels, cfg["scene"]["obstacle_size"], out_dir / "figure2.png", formats=formats)
    more, _ = plot_outcomes(report["planners"], report["paired"], out_dir / "outcomes.png", formats=formats)
    return written + more


def simulate_settings(cfg: dict, from_dir: Path | None) -> dict:
    sim = cfg["simulate"]
    return {"trials": sim["trials"], "policy": sim["policy"], "replan_every": sim["replan_every"],
            "seed": cfg["seed"], "world": cfg["world"], "workers": resolve_workers(sim["workers"]),
            "executor": sim["executor"], "scheduler": sim["scheduler"],
            "N": cfg["horizon"]["N"], "tau": cfg["horizon"]["tau"], "belief": cfg["belief"],
            "obstacle_size": cfg["scene"]["obstacle_size"], "from": None if from_dir is None else str(from_dir)}


class SimulateOutput(NamedTuple):
    report: dict  # simulation.json's content
    out_dir: Path
    converged: bool  # both plans converged (or were read from --from)


def run_simulate(cfg: dict, config_path: str | None, from_dir: str | None = None, echo=log,
                 write_dir: Path | None = None) -> SimulateOutput:
    """The closed loop: both plans (belief space, certainty equivalent; solved, or read from
    `from_dir`), the trials of each in the same sampled worlds (simulation.engine), their outcomes
    and the paired comparison (simulation.outcomes), then the files: config.yaml, solution.npz and
    solution_ce.npz (the plans, so that the directory serves as --from again), simulation.json,
    trials.npz, figure2.png, outcomes.png.  `cfg` itself is not changed."""
    from .simulation.outcomes import compare_planners
    from .simulation.worlds import sample_worlds

    check_simulate_config(cfg)
    cfg = with_output_dir(cfg, config_path, "-simulate")
    source = check_from_dir(from_dir, cfg) if from_dir is not None else None
    out_dir = Path(cfg["output"]["dir"])
    write_dir = Path(write_dir) if write_dir is not None else out_dir
    warn_once = print_once()
    sim = cfg["simulate"]
    echo(f"eyehand-simulate: belief {cfg['belief']}, N = {cfg['horizon']['N']}, tau = {cfg['horizon']['tau']} s; "
         f"{sim['trials']} trials per planner, policy {sim['policy']}, seed {cfg['seed']}")
    with trials_executor(cfg) as executor:
        planned = {which: plan_policy(cfg, which, source, echo, warn_once) for which in PLANNERS}
        worlds = sample_worlds(planned["belief"].problem, sim["trials"], cfg["seed"], world_setting(cfg))
        batches, outcomes, planners = {}, {}, {}
        for which in PLANNERS:
            batches[which], outcomes[which], planners[which] = run_trials(cfg, planned[which], worlds, which,
                                                                          executor, echo)
    report = {"settings": simulate_settings(cfg, source),
              "plans": {which: planned[which].summary for which in PLANNERS},
              "planners": planners,
              "paired": compare_planners(outcomes["belief"], outcomes["certainty_equivalent"])}
    report["paired"]["first"], report["paired"]["second"] = PLANNERS
    if cfg["output"]["figures"]:
        report["figures"] = [str(out_dir / Path(p).name)
                             for p in simulate_figures(write_dir, cfg, batches, outcomes, report)]
    write_dir.mkdir(parents=True, exist_ok=True)
    write_yaml_atomic(write_dir / "config.yaml", cfg)
    for which in PLANNERS:
        write_npz_atomic(write_dir / PLAN_FILES[which], **planned[which].arrays)
    write_npz_atomic(write_dir / "trials.npz", **trials_arrays(planned["belief"].problem, worlds, batches, outcomes))
    write_json_atomic(write_dir / "simulation.json", report)
    f = report["paired"]["failure"]
    echo(f"failure (collision or a gate missed): belief {planners['belief']['failure']['p']:.3f}, certainty "
         f"equivalent {planners['certainty_equivalent']['failure']['p']:.3f}; difference {f['difference']:+.3f} "
         f"[{f['difference_ci95'][0]:+.3f}, {f['difference_ci95'][1]:+.3f}], McNemar exact p = "
         f"{f['mcnemar']['p_two_sided']:.3g} (discordant {f['mcnemar']['b']} / {f['mcnemar']['c']})")
    converged = all(p.summary.get("converged", True) for p in planned.values())
    return SimulateOutput(report, out_dir, converged)
