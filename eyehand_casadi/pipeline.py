"""The whole run: config -> model -> generated code -> solve -> analysis -> files.

This is the top layer: it is the only place that knows about configs, the eye-hand problem, the
solvers, the analysis and the output files together.
"""
from __future__ import annotations

import datetime as _dt
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import config as config_mod
from .codegen import BuildInfo, compile_functions, default_cache_dir
from .io import write_json_atomic, write_npz_atomic, write_yaml_atomic
from .model import layout
from .ocp import COMPILED_FUNCTIONS
from .problem import EyeHandProblem, build_problem
from .solvers.result import SolverResult


def log(msg: str):
    print(msg, flush=True)


def build(cfg: dict, echo=log) -> tuple[EyeHandProblem, BuildInfo]:
    """The eye-hand problem of a config, with its derivatives compiled (or cached) when enabled."""
    t0 = time.perf_counter()
    params = config_mod.model_parameters(cfg)
    scene = config_mod.scene(cfg)
    problem = build_problem(params, scene, cfg["horizon"]["N"], cfg["belief"])
    model_time = time.perf_counter() - t0
    cg = cfg["codegen"]
    full = cfg["belief"] == "full"
    if cg["enabled"] and not (full and not cg["compile_full"]):
        per_stage = {k: problem.ocp.functions[k] for k in COMPILED_FUNCTIONS}
        flags = cg["flags_full"] if full else cg["flags"]
        if full:
            echo(f"code generation: the full belief's derivatives are large; compiling with {flags} "
                 "(minutes the first time, cached afterwards)")
        compiled, info = compile_functions(
            per_stage, problem.ocp.name, compiler=cg["compiler"], flags=flags,
            cache_dir=cg["cache_dir"], log=lambda m: print(m, file=sys.stderr, flush=True),
        )
        problem.ocp.use_functions(compiled)
    else:
        why = "code generation disabled" if not cg["enabled"] else \
            "belief full: CasADi's virtual machine (codegen.compile_full is false)"
        info = BuildInfo(False, False, 0.0, 0.0, None, None, cg["compiler"], cg["flags"], why)
    info.model_time_s = model_time
    if info.compiled:
        how = "cached library" if info.cached else f"fresh build, {info.build_time_s:.1f} s"
        echo(f"code generation: {how} ({Path(info.library).name}, flags {info.flags})")
    else:
        echo(f"code generation: off ({info.message})")
    if ddp_backend(cfg) == "compiled":
        prepare_compiled_iteration(cfg, problem, echo)
    return problem, info


def ddp_backend(cfg: dict) -> str:
    """The DDP backend a config asks for: the compiled iteration needs code generation."""
    sv = cfg["solver"]
    return sv["backend"] if cfg["codegen"]["enabled"] and sv["name"] in ("ddp", "ilqr") else "numpy"


def prepare_compiled_iteration(cfg: dict, problem: EyeHandProblem, echo=log):
    """Build (or load) the compiled DDP iteration once, before the search forks its workers, so that
    every start uses it and it lands in the config's cache directory."""
    from .solvers.ddp_compiled import compiled_iteration

    cg, sv = cfg["codegen"], cfg["solver"]
    it = compiled_iteration(problem.ocp, sv["name"], sv["regularization"], compiler=cg["compiler"],
                            flags=cg["flags"], cache_dir=cg["cache_dir"] or str(default_cache_dir()),
                            log=lambda m: print(m, file=sys.stderr, flush=True))
    if it is None:
        echo("compiled DDP iteration: not available for this problem; the numpy reference runs")
        return
    bi = getattr(it, "build_info", {}) or {}
    how = "cached" if bi.get("cached") else f"built in {bi.get('build_time_s', 0.0):.1f} s"
    echo(f"compiled DDP iteration ({sv['name']}, {sv['regularization']}): {how}")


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


def ddp_options(cfg: dict, verbose: int, echo=log, method: str | None = None):
    from .solvers.ddp import DDPOptions

    sv = cfg["solver"]
    return DDPOptions(method=method or sv["name"], backend=ddp_backend(cfg), regularization=sv["regularization"], max_iterations=sv["max_iterations"],
                      tol=sv["tol_expected"], tol_cost=sv["tol_cost"], tol_grad=sv["tol_grad"], verbose=verbose, print_fn=echo)


def print_iteration_table(result: SolverResult, echo=log):
    """The iteration table of a finished DDP solve, from its log (the search runs starts silently
    in parallel, then shows the winner's table), in the same format as the live table."""
    from .solvers.ddp import DDPOptions, IterationTable

    table = IterationTable(DDPOptions(verbose=1, print_fn=echo, header_every=0))
    if result.cost_history:
        table.row(0, result.cost_history[0], None, None, None, None, None, 0.0)
    for row in result.info.get("log", []):
        if row.get("accepted"):
            table.row(row["iter"], row.get("cost"), row.get("expected"), row.get("actual"), row.get("alpha"),
                      row.get("lambda"), row.get("grad"), row.get("time") or 0.0)


def print_timings(result: SolverResult, echo=log):
    t = result.info.get("timings", {})
    if t:
        echo("time: " + ", ".join(f"{k} {v:.3f} s" for k, v in t.items() if isinstance(v, float) and k != "per_iteration"))


def nlp_options(cfg: dict):
    from .solvers.nlp import NLPOptions

    n = cfg["nlp"]
    return NLPOptions(tol=n["tol"], max_iter=n["max_iter"], codegen=n["codegen"], verbose=n["verbose"])


def load_warm_start(path: str, problem: EyeHandProblem) -> dict:
    """States, controls and costates of a saved solution.npz, checked against the problem."""
    try:
        data = np.load(path)
    except (OSError, ValueError) as e:
        raise config_mod.ConfigError(f"nlp.warm_start: cannot read {path} as a solution.npz ({e})")
    missing = [k for k in ("belief", "controls") if k not in data.files]
    if missing:
        raise config_mod.ConfigError(f"nlp.warm_start: {path} has no {', '.join(missing)} (not a solution.npz of eyehand-solve?)")
    X, U = data["belief"], data["controls"]
    want = (problem.N + 1, problem.ocp.nx)
    if X.shape != want:
        raise config_mod.ConfigError(
            f"nlp.warm_start: {path} has belief trajectory {X.shape}, this config needs {want} (same N and belief)")
    return {"X": X, "U": U, "costates": data["costates"] if "costates" in data.files else None}


def local_solver(cfg: dict, problem: EyeHandProblem, name: str | None = None, verbose: int = 0, echo=log):
    """A function U0 -> SolverResult for the named solver (default: the config's)."""
    from .solvers.ddp import solve_ddp
    from .solvers.nlp import solve_nlp

    name = name or cfg["solver"]["name"]
    if name in ("ddp", "ilqr"):
        opts = ddp_options(cfg, verbose, echo, method=name)
        return lambda U0: solve_ddp(problem.ocp, U0=U0, options=opts)
    opts = nlp_options(cfg)
    return lambda U0: solve_nlp(problem.ocp, None, U0, solver=name, options=opts)


def solve_plan(cfg: dict, problem: EyeHandProblem, echo=log) -> tuple[SolverResult, dict]:
    """Solve with the config's solver, through the gaze-schedule search when enabled.

    Returns the best result and the extra summary fields (`starts`, `best_start`, certificate).
    An NLP solver with `nlp.warm_start` starts from that solution (multipliers included) instead.
    """
    from .guesses import plain_guess
    from .search import build_starts, run_search, starts_summary
    from .solvers.nlp import solve_nlp

    name = cfg["solver"]["name"]
    verbose = cfg["solver"]["verbose"]
    sc = cfg["search"]
    extra = {}
    if name in ("ipopt", "fatrop") and cfg["nlp"]["warm_start"]:
        ws = load_warm_start(cfg["nlp"]["warm_start"], problem)
        echo(f"{name}: warm start from {cfg['nlp']['warm_start']}" + (" with its costates as multipliers" if ws["costates"] is not None else ""))
        result = solve_nlp(problem.ocp, ws["X"], ws["U"], solver=name, costates_init=ws["costates"], options=nlp_options(cfg))
        extra["warm_start"] = cfg["nlp"]["warm_start"]
    elif sc["enabled"]:
        starts = build_starts(problem, sc)
        echo(f"search: {len(starts)} starts ({'plain + ' if sc['include_plain'] else ''}gaze orders x lead times x "
             f"target delays), solver {name}")
        t0 = time.perf_counter()
        best, results = run_search(starts, local_solver(cfg, problem, name, 0, echo), sc["workers"], echo)
        wall = time.perf_counter() - t0
        result = results[best]
        extra["starts"] = starts_summary(starts, results)
        extra["best_start"] = {"index": best, "name": starts[best].name}
        extra["search_time_s"] = wall
        echo(f"search: best start {best + 1} ({starts[best].name}), cost {result.cost:.6g}; {wall:.1f} s in all")
        if verbose >= 1 and name in ("ddp", "ilqr"):
            echo("iterations of the best start:")
            print_iteration_table(result, echo)
    else:
        U0 = plain_guess(problem.scene, problem.N, problem.params.tau)
        result = local_solver(cfg, problem, name, verbose, echo)(U0)
    if verbose >= 1:
        print_timings(result, echo)
    if name in ("ddp", "ilqr"):
        extra["certificate_min_eig_quu"] = result.info.get("certificate_min_eig_quu")
    else:
        extra["primal_infeasibility"] = result.info.get("primal_infeasibility")
        extra["dual_infeasibility"] = result.info.get("dual_infeasibility")
    return result, extra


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


def run_solve(cfg: dict, config_path: str | None, echo=log) -> RunOutput:
    from .analysis.metrics import analyse

    out_dir = Path(cfg["output"]["dir"]) if cfg["output"]["dir"] else default_out_dir(config_path)
    cfg["output"]["dir"] = str(out_dir)
    echo(f"eyehand-solve: belief {cfg['belief']}, N = {cfg['horizon']['N']}, tau = {cfg['horizon']['tau']} s, "
         f"solver {cfg['solver']['name']}")
    problem, info = build(cfg, echo)
    result, extra = solve_plan(cfg, problem, echo)
    arrays = solution_arrays(problem, result)
    arrays["obstacle_size"] = np.float64(2 * cfg["scene"]["obstacle_size"])  # drawn side of a square
    summary = base_summary(cfg, problem, result, info)
    summary.update(extra)
    metrics = analyse(arrays)
    for key in ("fixations", "fixation_order", "gaze_lead_s", "gates_passed", "terminal_error",
                "min_obstacle_distance", "max_hand_step", "saccades", "pursuit_fraction",
                "hand_speed_between_obstacles"):
        summary[key] = metrics.get(key)
    if cfg["output"]["figures"]:
        summary["figures"] = write_figures(out_dir, cfg, arrays, metrics, result, echo)
    write_run(out_dir, cfg, arrays, summary)
    echo(f"status {result.status}, cost {result.cost:.6g}, {result.iterations} iterations, "
         f"{result.wall_time_s:.2f} s; fixation order: {' -> '.join(summary['fixation_order'] or [])}")
    return RunOutput(problem, result, summary, out_dir)


def run_compare(cfg: dict, config_path: str | None, solvers=("ipopt",), cold: bool = True, echo=log) -> dict:
    """DDP against NLP solvers on the same problem and from the same initial guess (the best DDP start).

    1. DDP through the search (or from the plain guess); 2. each NLP solver cold from the same
    guess (unless cold=False); 3. the NLP's KKT residuals at the DDP solution with the DDP costates
    as multipliers; 4. each NLP solver warm started at the DDP solution with those multipliers (the
    polish).  The verdict `agree` compares DDP with the polished solution of the first solver (and
    requires every polished solver to agree); cold solves are reported beside it, and a different
    local minimum is said plainly with both costs.
    """
    from .search import build_starts
    from .solvers.compare import compare_solutions, format_comparison
    from .solvers.nlp import solve_nlp

    if cfg["output"]["dir"]:
        out_dir = Path(cfg["output"]["dir"])
    else:
        out_dir = default_out_dir(config_path)
        out_dir = out_dir.with_name(out_dir.name + "-compare")
    cfg["output"]["dir"] = str(out_dir)
    cfg["solver"]["name"] = "ddp"
    echo(f"eyehand-compare: belief {cfg['belief']}, N = {cfg['horizon']['N']}, tau = {cfg['horizon']['tau']} s, "
         f"DDP against {', '.join(solvers)}")
    problem, info = build(cfg, echo)
    ddp, extra = solve_plan(cfg, problem, echo)
    if "best_start" in extra:
        U0 = build_starts(problem, cfg["search"])[extra["best_start"]["index"]].U0
        start_name = extra["best_start"]["name"]
    else:
        from .guesses import plain_guess

        U0, start_name = plain_guess(problem.scene, problem.N, problem.params.tau), "plain"
    opts = nlp_options(cfg)
    tol = dict(cfg["compare"])
    reports = {}
    for solver in solvers:
        entry = {}
        if cold:
            echo(f"{solver}: cold start from the same initial guess as DDP ({start_name}) ...")
            res = solve_nlp(problem.ocp, None, U0, solver=solver, options=opts)
            echo(f"{solver}: cold {res.status}, cost {res.cost:.9g}, {res.iterations} iterations, {res.wall_time_s:.1f} s")
            rep = compare_solutions(problem.ocp, ddp, res, tol)
            entry["cold_start"] = {k: rep.get(k) for k in ("nlp", "cost_rel_diff", "max_abs_du", "max_abs_dx", "agree", "note")}
            echo(f"{solver}: cold start: {rep.get('note')}")
        echo(f"{solver}: polish, warm started at the DDP solution with its costates as multipliers ...")
        polish = solve_nlp(problem.ocp, ddp.X, ddp.U, solver=solver, costates_init=ddp.costates, options=opts)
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
    out_dir.mkdir(parents=True, exist_ok=True)
    write_yaml_atomic(out_dir / "config.yaml", cfg)
    write_json_atomic(out_dir / "comparison.json", report)
    echo(f"agree: {'true' if report['agree'] else 'false'}  (DDP against the polished {', '.join(solvers)})")
    echo(f"wrote {out_dir}/comparison.json")
    return report
