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
from .codegen import BuildInfo, compile_functions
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
    if cg["enabled"]:
        per_stage = {k: problem.ocp.functions[k] for k in COMPILED_FUNCTIONS}
        compiled, info = compile_functions(
            per_stage, problem.ocp.name, compiler=cg["compiler"], flags=cg["flags"],
            cache_dir=cg["cache_dir"], log=lambda m: print(m, file=sys.stderr, flush=True),
        )
        problem.ocp.use_functions(compiled)
    else:
        info = BuildInfo(False, False, 0.0, 0.0, None, None, cg["compiler"], cg["flags"], "code generation disabled")
    info.model_time_s = model_time
    if info.compiled:
        how = "cached library" if info.cached else f"fresh build, {info.build_time_s:.1f} s"
        echo(f"code generation: {how} ({Path(info.library).name}, flags {info.flags})")
    else:
        echo(f"code generation: off ({info.message})")
    return problem, info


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


def ddp_options(cfg: dict, verbose: int, echo=log):
    from .solvers.ddp import DDPOptions

    sv = cfg["solver"]
    return DDPOptions(method=sv["name"], regularization=sv["regularization"], max_iterations=sv["max_iterations"],
                      tol_cost=sv["tol_cost"], tol_grad=sv["tol_grad"], verbose=verbose, print_fn=echo)


def print_iteration_table(result: SolverResult, echo=log):
    """The iteration table of a finished DDP solve, from its log (the search runs starts silently
    in parallel, then shows the winner's table)."""
    echo(" iter        cost    expected      actual    alpha    lambda      grad  time[s]")

    def e(v, w=12, fmt="{:.5e}"):
        return ("-" if v is None else fmt.format(v)).rjust(w)

    if result.cost_history:
        echo(f"{0:5d}{e(result.cost_history[0])}{e(None)}{e(None)}{e(None, 9)}{e(None, 10)}{e(None, 10)}{e(None, 9)}")
    for row in result.info.get("log", []):
        if not row.get("accepted"):
            continue
        echo(f"{row['iter']:5d}{e(row.get('cost'))}{e(row.get('expected'))}{e(row.get('actual'))}"
             f"{e(row.get('alpha'), 9, '{:.2e}')}{e(row.get('lambda'), 10, '{:.2e}')}"
             f"{e(row.get('grad'), 10, '{:.2e}')}{e(row.get('time'), 9, '{:.3f}')}")


def print_timings(result: SolverResult, echo=log):
    t = result.info.get("timings", {})
    if t:
        echo("time: " + ", ".join(f"{k} {v:.3f} s" for k, v in t.items() if isinstance(v, float) and k != "per_iteration"))


def solve_plan(cfg: dict, problem: EyeHandProblem, echo=log) -> tuple[SolverResult, dict]:
    """Solve with the config's solver, through the gaze-schedule search when enabled.

    Returns the best result and the extra summary fields (`starts`, `best_start`, certificate).
    """
    from .guesses import plain_guess
    from .search import build_starts, run_search, starts_summary
    from .solvers.ddp import solve_ddp

    name = cfg["solver"]["name"]
    verbose = cfg["solver"]["verbose"]
    if name not in ("ddp", "ilqr"):
        raise NotImplementedError(f"solver {name}")
    sc = cfg["search"]
    extra = {}
    if sc["enabled"]:
        starts = build_starts(problem, sc)
        echo(f"search: {len(starts)} starts ({'plain + ' if sc['include_plain'] else ''}gaze orders x lead times x "
             f"target delays), solver {name}")
        opts = ddp_options(cfg, 0, echo)
        t0 = time.perf_counter()
        best, results = run_search(starts, lambda U0: solve_ddp(problem.ocp, U0=U0, options=opts), sc["workers"], echo)
        wall = time.perf_counter() - t0
        result = results[best]
        extra["starts"] = starts_summary(starts, results)
        extra["best_start"] = {"index": best, "name": starts[best].name}
        extra["search_time_s"] = wall
        echo(f"search: best start {best + 1} ({starts[best].name}), cost {result.cost:.6g}; {wall:.1f} s in all")
        if verbose >= 1:
            echo(f"iterations of the best start:")
            print_iteration_table(result, echo)
    else:
        U0 = plain_guess(problem.scene, problem.N, problem.params.tau)
        result = solve_ddp(problem.ocp, U0=U0, options=ddp_options(cfg, verbose, echo))
    if verbose >= 1:
        print_timings(result, echo)
    extra["certificate_min_eig_quu"] = result.info.get("certificate_min_eig_quu")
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
