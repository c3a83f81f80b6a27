#!/usr/bin/env python3
"""Benchmarks side by side: DDP, iLQR, Ipopt and fatrop on one problem from one initial guess; the
derivative floor; the whole search; DDP's scaling in N for each belief representation.

    python scripts/bench.py [--config FILE] [--set KEY=VALUE ...] [--json FILE] [--quick]
                            [--repeats 5] [--nlp-repeats 1] [--search-repeats 3]
                            [--scaling-N 75 150 300 600] [--scaling-beliefs isotropic diagonal full]
                            [--full-iterations 10] [--full-codegen] [--measure-full-compile]
                            [--fresh-cache] [--cache-dir DIR] [--start best|INDEX] [--skip-nlp]
                            [--closed-loop-trials 1000] [--closed-loop-workers 2] [--replan-trials 100]
                            [--replan-every 15] [--closed-loop-full-trials 100] [--skip-closed-loop]
                            [--closed-loop-from RUN_DIR]
    python scripts/bench.py --refine [--check-tau 0.0025] [--variant NAME SETS]   (scripts/bench_refine.py)
    python scripts/bench.py --observation-noise [--N 150] [--iterations 10]   (scripts/bench_observation_noise.py)

What is measured (all wall times; medians over repeats, the samples are in the JSON):

* one-off costs, apart from any solve: building the symbolic model, generating and compiling the
  problem's derivative library (pipeline.build), the compiled DDP / iLQR iterations
  (built by ddp.DDPSolver), and constructing the Ipopt / fatrop solvers.  With a warm
  cache the compile times are 0 (`cached`); --fresh-cache compiles everything in a new temporary
  cache so that they are measured.
* the search: all starts of the config's `search` section solved by DDP on `search.workers`
  processes (0: all cores), as eyehand-solve does; its best start is "the best start".
* from the best start (or --start INDEX; the same U0 for every solver): DDP (compiled), DDP with
  the numpy reference backend, iLQR (compiled), and cold Ipopt and fatrop on the multiple-shooting
  NLP (pipeline.nlp_solver of the config): wall time, iterations, final cost, status, time per
  iteration, and the time as a ratio to DDP's.
* the floor: one batched evaluation of all generated derivatives along the trajectory
  (stage_derivatives_map + lagrangian_hessian_map + terminal_derivatives of the problem's
  library, evaluated through Function.buffer(), i.e. C only), and DDP's time per iteration as a
  multiple of it, with the compiled iteration's own kernels (linearisation, one backward sweep,
  one rollout) for the breakdown.
* scaling: DDP from the first saccadic start for N in --scaling-N with tau = horizon / N (the
  config's N * tau, 3 s by default), per belief representation: time per iteration, total,
  iterations, and the fitted exponent of time per iteration ~ N^p.  The full representation runs
  the compiled iteration too (closed-form derivatives of eq. 4, the second-order term inside the
  sweep), but only --full-iterations iterations (its total is that truncated run's); its time per
  iteration is reported as a ratio to the diagonal form's at the same N in the same run
  (`full_over_diagonal`).  --full-codegen also compiles the problem's own derivative library
  (codegen.compile_full, which only the numpy reference and the floor use).
  --measure-full-compile builds the full belief's compiled DDP iteration once (N = 150) in a fresh
  cache and reports the time and the size of the generated C.
* closed loop (issue 10; `eyehand_casadi.simulation`): the DDP plan from the best start executed in
  --closed-loop-trials sampled worlds (seed = the config's) by the `feedback` policy, in generated
  code on --closed-loop-workers threads and on one, against the plain numpy loop of the same trials
  (`reference_trials`) in the same run: wall times (engine built beforehand: its one-off compile /
  load is reported apart), time per trial step, the ratio numpy / generated, and the largest
  difference of their beliefs; --replan-trials trials of `replan` every --replan-every steps
  (DDP with the config's solver options, forked workers; solvers per horizon built beforehand):
  wall time, solves, iterations and time per solve; --closed-loop-full-trials trials of the
  feedback loop in the full belief representation (the same controls rolled out in it, the
  gains on the mean), generated and numpy.
* --closed-loop-from RUN_DIR: only the closed-loop section, the plan read from RUN_DIR/solution.npz
  (e.g. `eyehand-solve --set horizon.refine_levels=0` at the config's N), no search; the feedback
  rows run the config's `simulate.policy` (gate_feedback by default: the generated code of
  `feedback`, other gains) in the config's `world`.
* peak memory (max RSS) of this process and of its children (the search's workers).

--quick (for CI): N = 20 at the config's tau (so the compiled code is shared with the tests),
one repeat, scaling over N = 10, 20 at fixed tau for the isotropic belief only, NLP max_iter 100,
closed loop 40 trials, replan 2 trials every 5 steps, no full-belief trials.

Prints a table and writes every figure to --json FILE.  The machine's load matters: the numbers
are medians of repeats and the JSON records the load average.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from eyehand_casadi.pipeline.settings import run_settings, search_options  # noqa: E402
from eyehand_casadi import config as config_mod  # noqa: E402
from eyehand_casadi.executors import resolve_workers  # noqa: E402
from eyehand_casadi.pipeline import build, codegen_options, ddp_options, nlp_solver  # noqa: E402
from eyehand_casadi.problem import build_problem  # noqa: E402
from eyehand_casadi.search import build_starts, run_search  # noqa: E402
from eyehand_casadi.simulation import (as_plan, default_solver_factory, mean_plan, reference_trials,  # noqa: E402
                                       sample_worlds)
from eyehand_casadi.simulation.engine import TrialEngine  # noqa: E402
from eyehand_casadi.solvers.ddp import DDPSolver  # noqa: E402

TARGETS = {
    "ddp_per_iteration_over_floor": ("<=", 3.0),
    "ipopt_over_ddp": (">=", 10.0),
    "fatrop_over_ddp": (">=", 2.0),
    "search_total_s": ("<=", 5.0),
    "full_per_iteration_s": ("<=", 1.0),        # belief full, N = 150 (from the scaling rows)
    "full_iteration_compile_s": ("<=", 60.0),   # --measure-full-compile
    "closed_loop_feedback_s": ("<=", 1.0),      # --closed-loop-trials (1000) x N steps, feedback policy
    "closed_loop_replan_s": ("<=", 60.0),       # --replan-trials (100), replan every --replan-every (15) steps
}


def quiet(*_a, **_k):
    pass


def median(xs):
    return float(statistics.median(xs)) if xs else None


def peak_memory_mb() -> dict:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return {"self_mb": own, "children_mb": kids}


def time_calls(fn, repeats: int, min_time: float = 0.2) -> float:
    """Median seconds per call of fn() over `repeats` samples, each of enough calls to last
    ~min_time / repeats."""
    fn()
    t0 = time.perf_counter()
    fn()
    one = max(time.perf_counter() - t0, 1e-7)
    inner = max(1, int(min_time / repeats / one))
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        samples.append((time.perf_counter() - t0) / inner)
    return median(samples)


def source_state() -> dict:
    """The commit measured and whether the working tree differs from it (the figures depend on the
    model's parameters in the default config)."""
    import subprocess

    root = Path(__file__).resolve().parents[1]

    def git(*a):
        try:
            r = subprocess.run(["git", *a], cwd=root, capture_output=True, text=True, timeout=10)
            return r.stdout if r.returncode == 0 else None
        except (OSError, subprocess.SubprocessError):
            return None

    status = git("status", "--porcelain")
    commit = git("rev-parse", "HEAD")
    return {"commit": commit.strip() if commit else None,
            "modified": [ln[3:] for ln in status.splitlines() if "M" in ln[:2]] if status else []}


def fit_exponent(Ns, ts) -> float | None:
    pts = [(n, t) for n, t in zip(Ns, ts) if t and t > 0]
    if len(pts) < 2:
        return None
    x = np.log([p[0] for p in pts])
    y = np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


# ------------------------------------------------------------------------------------------------
def make_cfg(args, extra: list[str]) -> dict:
    sets = list(args.set) + extra
    if args.cache_dir:  # the code cache is the environment's (a config cannot name it: docs/security.md)
        os.environ["EYEHAND_CACHE_DIR"] = str(args.cache_dir)
    return config_mod.load_config(args.config, sets)


def prepare(cfg: dict, methods=("ddp", "ilqr")) -> tuple:
    """Problem (pipeline.build), its build info, the DDP and iLQR solvers of the config (their
    compiled iterations built with the config's codegen settings, before any fork, so the
    search's workers inherit them) and those compiled iterations (None where none is built)."""
    problem, info = build(run_settings(cfg), quiet)
    ddp_solvers, iters = {}, {}
    for method in methods:
        ddp_solvers[method] = DDPSolver(problem.ocp, ddp_options(cfg, method), run_settings(cfg).backend, codegen_options(cfg),
                                        log=quiet)
        iters[method] = ddp_solvers[method].engine.compiled if ddp_solvers[method].backend == "compiled" else None
    return problem, info, ddp_solvers, iters


def summary(res, wall_samples) -> dict:
    wall = median(wall_samples)
    its = int(res.iterations)
    return {"wall_time_s": wall, "wall_time_samples_s": wall_samples, "iterations": its, "cost": float(res.cost),
            "status": res.status, "time_per_iteration_s": wall / its if its > 0 else None}


def run_ddp(solver, U0, repeats, floor=None):
    """DDP solves from U0 by a DDPSolver; with `floor` (a function measuring the floor), the floor is measured
    right after every solve so that each solve's ratio is taken under the same load."""
    samples, floors, res = [], [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = solver.solve(U0)
        samples.append(time.perf_counter() - t0)
        if floor is not None:
            floors.append(floor())
    out = summary(res, samples)
    if floor is not None:
        its = max(1, int(res.iterations))
        out["floor_samples_s"] = floors
        out["per_iteration_over_floor_samples"] = [w / its / fl for w, fl in zip(samples, floors)]
    t = res.info["timings"]
    log = res.info["log"]
    out.update(backend=res.info["backend"], method=res.info["method"],
               n_backward=int(sum(e.get("n_backward", 0) for e in log)),
               n_forward=int(sum(e.get("n_forward", 0) for e in log)),
               timings={k: float(v) for k, v in t.items()},
               certificate_min_eig_quu=res.info["certificate_min_eig_quu"])
    return out, res


def run_nlp(cfg, problem, U0, solver, repeats):
    t0 = time.perf_counter()
    nlp = nlp_solver(run_settings(cfg), problem, solver)
    build_s = time.perf_counter() - t0
    samples, res = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = nlp.solve(U0)
        samples.append(time.perf_counter() - t0)
    out = summary(res, samples)
    out["build_s"] = build_s
    out["primal_infeasibility"] = res.info.get("primal_infeasibility")
    return out, res


def floor_function(problem, X, U):
    """One batched evaluation of all generated derivatives along (X, U): stage_derivatives_map,
    lagrangian_hessian_map and terminal_derivatives of the problem's functions, each one call
    through Function.buffer() (C only, no DM conversion)."""
    from eyehand_casadi.ocp import _BufferedCall

    ocp = problem.ocp
    N = ocp.N
    fs = ocp.functions
    Xs = np.ascontiguousarray(X[:N])
    Lam = np.ascontiguousarray(X[1:])  # any costate-sized input: the cost does not depend on it
    U = np.ascontiguousarray(U)
    sd = _BufferedCall(fs["stage_derivatives_map"])
    lh = _BufferedCall(fs["lagrangian_hessian_map"])
    td = _BufferedCall(fs["terminal_derivatives"])
    xN = X[-1].copy()

    def floor():
        sd(Xs, U)
        lh(Xs, U, Lam)
        td(xN)

    return floor


def floor_and_kernels(problem, iters, X, U, repeats) -> dict:
    """The floor and its parts, and the compiled iteration's kernels along the same trajectory."""
    from eyehand_casadi.ocp import _BufferedCall

    ocp = problem.ocp
    N = ocp.N
    fs = ocp.functions
    Xs = np.ascontiguousarray(X[:N])
    Lam = np.ascontiguousarray(X[1:])  # any costate-sized input: the cost does not depend on it
    sd = _BufferedCall(fs["stage_derivatives_map"])
    lh = _BufferedCall(fs["lagrangian_hessian_map"])

    floor = floor_function(problem, X, U)
    out = {"floor_s": time_calls(floor, repeats),
           "stage_derivatives_s": time_calls(lambda: sd(Xs, U), repeats),
           "lagrangian_hessians_s": time_calls(lambda: lh(Xs, U, Lam), repeats),
           "floor_definition": "stage_derivatives_map + lagrangian_hessian_map + terminal_derivatives, "
                               "one batched call each through Function.buffer() (no DM conversion)",
           "library_compiled": not fs["stage_derivatives"].is_a("SXFunction") and not fs["stage_derivatives"].is_a("MXFunction")}
    it = iters.get("ddp")
    if it is not None:
        it.linearize(X, U)
        mu_ok = None
        for mu in (0.0, 1e-6, 1e-3, 1.0, 1e3, 1e6, 1e9):
            if it.backward(mu).ok:
                mu_ok = mu
                break
        out["kernel_linearize_s"] = time_calls(lambda: it.linearize(X, U), repeats)
        it.linearize(X, U)
        if mu_ok is not None:
            out["kernel_sweep_s"] = time_calls(lambda: it.backward(mu_ok), repeats)
            bp = it.backward(mu_ok)
            out["kernel_rollout_s"] = time_calls(lambda: it.rollout(X, U, bp.k, bp.K, 0.5), repeats)
        out["kernel_sweep_mu"] = mu_ok
    return out


def scaling(args, base_sets, beliefs, Ns, scale_tau, horizon_s, max_iter_full, full_codegen) -> dict:
    rows = []
    for belief in beliefs:
        for N in Ns:
            sets = base_sets + [f"belief={belief}", f"horizon.N={N}"]
            if scale_tau:
                sets.append(f"horizon.tau={horizon_s / N!r}")
            full = belief == "full"
            if full and full_codegen:
                sets.append("codegen.compile_full=true")
            cfg = make_cfg(args, sets)
            t0 = time.perf_counter()
            problem, info, ddp_solvers, iters = prepare(cfg, ("ddp",))
            one_off = time.perf_counter() - t0
            starts = build_starts(problem, search_options(cfg))
            start = starts[1] if len(starts) > 1 else starts[0]
            solver = ddp_solvers["ddp"]
            if full:
                solver.options = dataclasses.replace(solver.options, max_iterations=max_iter_full)
            out, res = run_ddp(solver, start.U0, 1)
            rows.append({"belief": belief, "N": N, "tau": cfg["horizon"]["tau"], "nx": problem.ocp.nx,
                         "start": start.name, "backend": out["backend"], "iterations": out["iterations"],
                         "status": out["status"], "cost": out["cost"], "total_s": out["wall_time_s"],
                         "per_iteration_s": out["time_per_iteration_s"], "truncated": full,
                         "n_backward": out["n_backward"], "n_forward": out["n_forward"],
                         "per_sweep_s": out["timings"]["backward_pass"] / max(1, out["n_backward"]),
                         "per_linearization_s": out["timings"]["derivatives"] / max(1, out["iterations"] + 1),
                         "derivatives_compiled": bool(info.compiled),
                         "codegen_flags": info.flags if info.compiled else None,
                         "one_off_s": one_off, "codegen_build_s": info.build_time_s,
                         "iteration_build_s": (iters["ddp"].build_info["build_time_s"] if iters.get("ddp") else None)})
            r = rows[-1]
            print(f"  scaling {belief:9s} N={N:4d} tau={r['tau']:.4g}: {r['backend']:8s} {r['iterations']:4d} it "
                  f"{r['total_s']:8.3f} s, {1e3 * (r['per_iteration_s'] or 0):9.3f} ms/it  ({r['status']})", flush=True)
    by_key = {(r["belief"], r["N"]): r for r in rows}
    for r in rows:
        d = by_key.get(("diagonal", r["N"]))
        r["over_diagonal"] = (r["per_iteration_s"] / d["per_iteration_s"]
                              if d and r["per_iteration_s"] and d["per_iteration_s"] else None)
    exps = {}
    for belief in beliefs:
        sel = [r for r in rows if r["belief"] == belief]
        Ns_ = [r["N"] for r in sel]
        exps[belief] = {key: fit_exponent(Ns_, [r[f"{key}_s"] for r in sel])
                        for key in ("per_iteration", "total", "per_sweep", "per_linearization")}
    return {"rows": rows, "exponents": exps, "tau_scaled": scale_tau, "horizon_s": horizon_s}


def measure_full_compile(args) -> dict:
    """The full belief's compiled DDP iteration (the config's method and regularization) built once
    in a fresh cache: generation + compilation time and the generated C's size."""
    before = os.environ.get("EYEHAND_CACHE_DIR")
    with tempfile.TemporaryDirectory(prefix="bench-full-") as tmp:
        os.environ["EYEHAND_CACHE_DIR"] = tmp
        try:
            return _full_compile(args)
        finally:
            os.environ.pop("EYEHAND_CACHE_DIR") if before is None else os.environ.update(EYEHAND_CACHE_DIR=before)


def _full_compile(args) -> dict:
    """measure_full_compile in the cache the environment names now."""
    cfg = config_mod.load_config(args.config, list(args.set) + ["belief=full", "horizon.N=150"])
    t0 = time.perf_counter()
    _, _, _, iters = prepare(cfg, (cfg["solver"]["name"] if cfg["solver"]["name"] in ("ddp", "ilqr") else "ddp",))
    it = next(iter(iters.values()))
    if it is None:
        return {"compiled": False, "flags": codegen_options(cfg).flags, "build_s": None, "wall_s": None, "c_bytes": None}
    meta = json.loads(Path(it.build_info["library"]).with_suffix(".json").read_text())
    return {"compiled": True, "flags": it.build_info["flags"], "build_s": it.build_info["kernel_build_time_s"],
            "wall_s": time.perf_counter() - t0, "c_bytes": meta.get("c_bytes"),
            "library_bytes": Path(it.build_info["library"]).stat().st_size}


def timed(fn, repeats: int) -> tuple[float, list, object]:
    """(median seconds, samples, last result) of fn() over `repeats` calls."""
    samples, out = [], None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        out = fn()
        samples.append(time.perf_counter() - t0)
    return median(samples), samples, out


def closed_loop_feedback(problem, codegen, plan, trials: int, workers: int, seed: int, repeats: int,
                         policy: str = "feedback", world=None) -> dict:
    """A feedback policy in generated code (workers threads and one) and in numpy, same worlds."""
    worlds = sample_worlds(problem, trials, seed, world)
    steps = trials * problem.N
    out = {"trials": trials, "N": problem.N, "workers": workers, "nx": problem.ocp.nx, "policy": policy}
    for name, w in (("generated", workers), ("generated_1", 1)):
        t0 = time.perf_counter()
        engine = TrialEngine(problem, codegen, workers=w)
        engine.prepare("feedback")
        out[f"{name}_build_s"] = time.perf_counter() - t0
        out[f"{name}_s"], out[f"{name}_samples_s"], batch = timed(lambda: engine.run(plan, policy, worlds), repeats)
        out[f"{name}_per_trial_step_us"] = 1e6 * out[f"{name}_s"] / steps
    out["numpy_s"], out["numpy_samples_s"], ref = timed(
        lambda: reference_trials(problem, plan, policy, worlds), max(1, min(repeats, 3)))
    out["numpy_per_trial_step_us"] = 1e6 * out["numpy_s"] / steps
    out["numpy_over_generated"] = out["numpy_s"] / out["generated_s"]
    out["numpy_over_generated_1"] = out["numpy_s"] / out["generated_1_s"]
    out["max_abs_difference"] = float(np.max(np.abs(batch.beliefs - ref.beliefs)))
    out["mean_nees"] = float(np.mean(batch.nees))
    return out


def closed_loop(args, cfg: dict, problem, result, policy: str = "feedback", world=None) -> dict:
    """The closed-loop section (module docstring): feedback (or `policy`), replan, the full belief."""
    codegen = codegen_options(cfg)
    plan = as_plan(result)
    seed, workers = cfg["seed"], args.closed_loop_workers
    out = {"feedback": closed_loop_feedback(problem, codegen, plan, args.closed_loop_trials, workers, seed,
                                            args.repeats, policy, world)}
    fb = out["feedback"]
    print(f"closed loop, {policy}: {fb['trials']} trials x {fb['N']} steps: generated {fb['generated_s']:.3f} s "
          f"({workers} threads), {fb['generated_1_s']:.3f} s (1), numpy {fb['numpy_s']:.3f} s", flush=True)
    if args.replan_trials:
        worlds = sample_worlds(problem, args.replan_trials, seed, world)
        factory = default_solver_factory(codegen, ddp_options(cfg))
        t0 = time.perf_counter()
        engine = TrialEngine(problem, codegen, workers=workers, solver_factory=factory)
        engine.prepare("replan", args.replan_every)
        build_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        batch = engine.run(plan, "replan", worlds, replan_every=args.replan_every)
        wall = time.perf_counter() - t0
        info = batch.info
        solves = max(1, info["replan_solves"])
        out["replan"] = {"trials": args.replan_trials, "every": args.replan_every, "workers": workers,
                         "build_s": build_s, "wall_s": wall, "solves": info["replan_solves"],
                         "status": info["replan_status"], "iterations_per_solve": info["replan_iterations"] / solves,
                         "per_solve_s": info["replan_solve_time_s"] / solves}
        r = out["replan"]
        print(f"closed loop, replan every {r['every']}: {r['trials']} trials {wall:.2f} s on {workers} workers "
              f"({r['solves']} solves, {r['iterations_per_solve']:.1f} iterations and "
              f"{1e3 * r['per_solve_s']:.1f} ms each)", flush=True)
    if args.closed_loop_full_trials:
        full = build_problem(problem.params, problem.scene, problem.N, "full")
        out["full"] = closed_loop_feedback(full, codegen, mean_plan(full, plan.U, plan.K[:, :, :17]),
                                           args.closed_loop_full_trials, workers, seed, 1)
        f = out["full"]
        print(f"closed loop, full belief: {f['trials']} trials: generated {f['generated_s']:.3f} s, numpy "
              f"{f['numpy_s']:.3f} s (build {f['generated_build_s']:.1f} s)", flush=True)
    return out


# ------------------------------------------------------------------------------------------------
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", default=None)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--nlp-repeats", type=int, default=1)
    ap.add_argument("--search-repeats", type=int, default=3)
    ap.add_argument("--scaling-N", type=int, nargs="*", default=[75, 150, 300, 600])
    ap.add_argument("--scaling-beliefs", nargs="*", default=["isotropic", "diagonal", "full"])
    ap.add_argument("--full-iterations", type=int, default=10)
    ap.add_argument("--full-codegen", action="store_true")
    ap.add_argument("--measure-full-compile", action="store_true")
    ap.add_argument("--fresh-cache", action="store_true")
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--start", default="best")
    ap.add_argument("--skip-nlp", action="store_true")
    ap.add_argument("--closed-loop-trials", type=int, default=1000)
    ap.add_argument("--closed-loop-workers", type=int, default=2)
    ap.add_argument("--replan-trials", type=int, default=100)
    ap.add_argument("--replan-every", type=int, default=15)
    ap.add_argument("--closed-loop-full-trials", type=int, default=100)
    ap.add_argument("--skip-closed-loop", action="store_true")
    ap.add_argument("--closed-loop-from", default=None, metavar="RUN_DIR")
    ap.add_argument("--refine", action="store_true", help="only the whole default (search and refinement to "
                    "convergence) beside the single-step search, in one run: scripts/bench_refine.py")
    ap.add_argument("--observation-noise", action="store_true", help="only the DDP iteration with E_b[W] "
                    "(model.observation_noise: expected) against W(mean), in one run: scripts/bench_observation_noise.py")
    args, rest = ap.parse_known_args(argv)
    if args.observation_noise:  # its own options (--N, --iterations, --repeats) pass through
        from bench_observation_noise import main as observation_noise_main

        return observation_noise_main((["--json", args.json] if args.json else []) + rest)
    if args.refine:  # its own options (--variant, --check-tau) pass through
        from bench_refine import main as refine_main

        return refine_main((["--config", args.config] if args.config else []) + [a for s in args.set for a in ("--set", s)]
                           + (["--json", args.json] if args.json else []) + rest)
    if rest:
        ap.error(f"unrecognized arguments: {' '.join(rest)}")

    t_all = time.perf_counter()
    tmp = None
    if args.fresh_cache:
        tmp = tempfile.TemporaryDirectory(prefix="bench-cache-")
        args.cache_dir = tmp.name
    extra = []
    if args.quick:
        extra = ["horizon.N=20"]
        args.repeats = 1
        args.nlp_repeats = 1
        args.search_repeats = 1
        args.scaling_N = [10, 20]
        args.scaling_beliefs = ["isotropic"]
        args.closed_loop_trials = 40
        args.replan_trials = 2
        args.replan_every = 5  # N = 20: replans at steps 5, 10, 15
        args.closed_loop_full_trials = 0
    report: dict = {"settings": {k: v for k, v in vars(args).items()}, "machine": {
        "cpu_count": os.cpu_count(), "load_average_start": list(os.getloadavg())}, "source": source_state()}

    # --- one-off costs ----------------------------------------------------------------------------
    cfg = make_cfg(args, extra)
    if args.closed_loop_from:
        return closed_loop_only(args, cfg, report)
    if args.quick:
        cfg["nlp"]["max_iter"] = 100
    cfg["solver"]["verbose"] = 0
    t0 = time.perf_counter()
    problem, info, ddp_solvers, iters = prepare(cfg)
    one_off = {"total_s": time.perf_counter() - t0, "model_build_s": info.model_time_s,
               "codegen_build_s": info.build_time_s, "codegen_cached": info.cached, "codegen_compiled": info.compiled,
               "codegen_flags": info.flags, "codegen_load_s": info.load_time_s}
    for method, it in iters.items():
        one_off[f"{method}_iteration"] = dict(it.build_info) if it is not None else None
    ocp = problem.ocp
    N = ocp.N
    report["problem"] = {"belief": cfg["belief"], "N": N, "tau": cfg["horizon"]["tau"], "nx": ocp.nx, "nu": ocp.nu}
    print(f"problem: belief {cfg['belief']}, N = {N}, tau = {cfg['horizon']['tau']} s, nx = {ocp.nx}, nu = {ocp.nu}")
    def built(it):
        if it is None:
            return "n/a"
        return "cached" if it.build_info["cached"] else f"{it.build_info['build_time_s']:.1f} s"

    print(f"one-off: model {info.model_time_s:.2f} s, derivative library "
          f"{'cached' if info.cached else f'{info.build_time_s:.1f} s'} ({info.flags}), "
          + ", ".join(f"{m} iteration {built(it)}" for m, it in iters.items()), flush=True)

    # --- the search -----------------------------------------------------------------------------------
    workers = run_settings(cfg).search.execution.workers
    search_samples, search = [], None
    for _ in range(args.search_repeats):
        t0 = time.perf_counter()
        search = run_search(problem, search_options(cfg), ddp_solvers["ddp"].solve, workers, quiet)
        search_samples.append(time.perf_counter() - t0)
    starts, results, best = search.starts, search.results, search.best
    report["search"] = {"total_s": median(search_samples), "samples_s": search_samples, "n_starts": len(starts),
                        "workers": min(len(starts), resolve_workers(workers)),
                        "best_start": {"index": best, "name": starts[best].name, "cost": results[best].cost},
                        "starts": [{"name": s.name, "cost": r.cost, "status": r.status, "iterations": r.iterations,
                                    "solve_time_s": r.wall_time_s} for s, r in zip(starts, results)]}
    print(f"search: {len(starts)} plans solved on {report['search']['workers']} workers: "
          f"{report['search']['total_s']:.2f} s (median of {len(search_samples)}); best start {best + 1} "
          f"({starts[best].name}), cost {results[best].cost:.6g}", flush=True)

    # --- the solvers from one start -------------------------------------------------------------------
    si = best if args.start == "best" else int(args.start)
    U0 = starts[si].U0
    report["start"] = {"index": si, "name": starts[si].name}
    solvers = {}
    rows = [("ddp", dict(method="ddp")), ("ddp-numpy", dict(method="ddp", backend="numpy")),
            ("ilqr", dict(method="ilqr"))]
    ddp_res = None
    X0, _ = ocp.rollout(U0)
    floor_fn = floor_function(problem, X0, U0)
    floor_reps = max(5, 3 * args.repeats)
    for name, kw in rows:
        solver = ddp_solvers[kw["method"]] if "backend" not in kw else \
            DDPSolver(ocp, ddp_options(cfg, kw["method"]), kw["backend"])
        reps = args.repeats if name != "ddp-numpy" else max(1, min(args.repeats, 3))
        out, res = run_ddp(solver, U0, reps, lambda: time_calls(floor_fn, floor_reps))
        solvers[name] = out
        if name == "ddp":
            ddp_res = res
        print(f"  {name:10s} done: {out['wall_time_s']:.3f} s", flush=True)
    if not args.skip_nlp:
        for name in ("ipopt", "fatrop"):
            try:
                out, _ = run_nlp(cfg, problem, U0, name, args.nlp_repeats)
            except Exception as e:  # a missing plugin must not lose the other figures
                out = {"wall_time_s": None, "wall_time_samples_s": [], "iterations": None, "cost": None,
                       "status": f"error: {e}", "time_per_iteration_s": None, "build_s": None}
            solvers[name] = out
            one_off[f"{name}_build_s"] = out.get("build_s")
            print(f"  {name:10s} done: {out['wall_time_s'] if out['wall_time_s'] is None else round(out['wall_time_s'], 3)} s",
                  flush=True)
    t_ddp = solvers["ddp"]["wall_time_s"]
    for out in solvers.values():
        out["ratio_to_ddp"] = out["wall_time_s"] / t_ddp if out["wall_time_s"] and t_ddp else None
    report["solvers"] = solvers
    report["one_off"] = one_off

    # --- the floor ----------------------------------------------------------------------------------------
    fl = floor_and_kernels(problem, iters, ddp_res.X, ddp_res.U, max(5, 3 * args.repeats))
    # the ratios: median over the solves of (solve time / iterations) / (floor measured right after)
    fl["floor_samples_s"] = solvers["ddp"]["floor_samples_s"]
    fl["floor_s"] = median(solvers["ddp"]["floor_samples_s"])
    fl["ddp_per_iteration_s"] = solvers["ddp"]["time_per_iteration_s"]
    fl["ddp_per_iteration_over_floor"] = median(solvers["ddp"]["per_iteration_over_floor_samples"])
    fl["ddp_per_iteration_over_floor_samples"] = solvers["ddp"]["per_iteration_over_floor_samples"]
    fl["numpy_per_iteration_over_floor"] = median(solvers["ddp-numpy"]["per_iteration_over_floor_samples"])
    its = max(1, solvers["ddp"]["iterations"])
    fl["ddp_sweeps_per_iteration"] = solvers["ddp"]["n_backward"] / its
    fl["ddp_rollouts_per_iteration"] = solvers["ddp"]["n_forward"] / its
    tm = solvers["ddp"]["timings"]
    fl["ddp_breakdown_per_iteration_s"] = {k: tm[k] / its for k in ("derivatives", "backward_pass", "forward_pass", "other")}
    report["floor"] = fl

    # --- scaling ------------------------------------------------------------------------------------------
    if args.scaling_N and args.scaling_beliefs:
        horizon = cfg["horizon"]["N"] * cfg["horizon"]["tau"] if not args.quick else None
        report["scaling"] = scaling(args, list(args.set), args.scaling_beliefs, args.scaling_N, not args.quick,
                                    horizon or 0.0, args.full_iterations, args.full_codegen)
    else:
        report["scaling"] = {"rows": [], "exponents": {}, "tau_scaled": True, "horizon_s": None}
    if args.measure_full_compile:
        report["full_compile"] = measure_full_compile(args)
    if not args.skip_closed_loop:
        report["closed_loop"] = closed_loop(args, cfg, problem, ddp_res)

    # --- targets, memory ----------------------------------------------------------------------------------
    values = {"ddp_per_iteration_over_floor": fl["ddp_per_iteration_over_floor"],
              "ipopt_over_ddp": solvers.get("ipopt", {}).get("ratio_to_ddp"),
              "fatrop_over_ddp": solvers.get("fatrop", {}).get("ratio_to_ddp"),
              "search_total_s": report["search"]["total_s"],
              "full_per_iteration_s": next((r["per_iteration_s"] for r in report["scaling"]["rows"]
                                            if r["belief"] == "full" and r["N"] == 150), None),
              "full_iteration_compile_s": report.get("full_compile", {}).get("build_s"),
              "closed_loop_feedback_s": report.get("closed_loop", {}).get("feedback", {}).get("generated_s"),
              "closed_loop_replan_s": report.get("closed_loop", {}).get("replan", {}).get("wall_s")}
    report["targets"] = {}
    for key, (op, target) in TARGETS.items():
        v = values[key]
        if v is None and key.startswith(("full_", "closed_loop_")):
            continue  # not in this run (scaling without full, no --measure-full-compile, --skip-closed-loop)
        met = None if v is None else (v <= target if op == "<=" else v >= target)
        report["targets"][key] = {"value": v, "target": f"{op} {target:g}", "met": met}
    report["peak_memory"] = peak_memory_mb()
    report["machine"]["load_average_end"] = list(os.getloadavg())
    report["bench_wall_s"] = time.perf_counter() - t_all

    print_report(report)
    if args.json:
        Path(args.json).write_text(json.dumps(_jsonable(report), indent=1, allow_nan=False))
    if tmp is not None:
        tmp.cleanup()
    return 0


def closed_loop_only(args, cfg: dict, report: dict) -> int:
    """--closed-loop-from: the closed-loop section alone, the plan of RUN_DIR/solution.npz."""
    from eyehand_casadi import runs

    cfg["solver"]["verbose"] = 0
    s = run_settings(cfg)
    problem, _ = build(s, quiet)
    plan = runs.read_plan(Path(args.closed_loop_from) / runs.SOLUTION, problem.N, problem.ocp.nx, problem.ocp.nu, True)
    report["problem"] = {"belief": cfg["belief"], "N": problem.N, "tau": cfg["horizon"]["tau"], "nx": problem.ocp.nx}
    report["closed_loop"] = closed_loop(args, cfg, problem, plan, s.simulate.policy, s.simulate.world)
    cl = report["closed_loop"]
    report["targets"] = {"closed_loop_feedback_s": {"value": cl["feedback"]["generated_s"], "target": "<= 1"},
                         "closed_loop_replan_s": {"value": cl.get("replan", {}).get("wall_s"), "target": "<= 60"}}
    report["machine"]["load_average_end"] = list(os.getloadavg())
    print_closed_loop(cl, sys.stdout)
    print(f"load average {report['machine']['load_average_start']} -> {report['machine']['load_average_end']}")
    if args.json:
        Path(args.json).write_text(json.dumps(_jsonable(report), indent=1, allow_nan=False))
    return 0


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, (np.floating, float)):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, (str, int, bool)) or o is None:
        return o
    return str(o)


def print_closed_loop(cl: dict, f):
    print(f"closed loop ({cl['feedback'].get('policy', 'feedback')} policy; engine built beforehand):")
    print(f"{'belief':>10} {'trials':>6} {'N':>4} {'generated [s]':>14} {'1 thread [s]':>13} {'numpy [s]':>10} "
          f"{'us/step':>8} {'numpy/gen':>10} {'numpy/1 thr':>11} {'max diff':>9} {'build [s]':>10}")
    for name, fb in (("isotropic" if cl["feedback"]["nx"] == 24 else "plan", cl["feedback"]), ("full", cl.get("full"))):
        if fb is None:
            continue
        print(f"{name:>10} {fb['trials']:6d} {fb['N']:4d} {fb['generated_s']:14.3f} {fb['generated_1_s']:13.3f} "
              f"{fb['numpy_s']:10.3f} {fb['generated_per_trial_step_us']:8.2f} {fb['numpy_over_generated']:10.1f} "
              f"{fb['numpy_over_generated_1']:11.1f} {fb['max_abs_difference']:9.1e} {fb['generated_build_s']:10.2f}")
    rp = cl.get("replan")
    if rp:
        print(f"replan every {rp['every']} steps: {rp['trials']} trials in {rp['wall_s']:.2f} s on {rp['workers']} "
              f"workers ({rp['solves']} DDP solves, {rp['iterations_per_solve']:.1f} iterations and "
              f"{1e3 * rp['per_solve_s']:.1f} ms per solve; statuses {rp['status']}; solvers built in "
              f"{rp['build_s']:.1f} s beforehand)")


def print_report(r: dict):
    def f(v, fmt="{:.3f}"):
        return "-" if v is None else fmt.format(v)

    p = r["problem"]
    print()
    print(f"== solvers from start {r['start']['index'] + 1} ({r['start']['name']}); belief {p['belief']}, N = {p['N']}")
    print(f"{'solver':>10} {'wall [s]':>9} {'iters':>6} {'cost':>12} {'status':>22} {'ms/iter':>9} {'x DDP':>7}")
    for name, s in r["solvers"].items():
        print(f"{name:>10} {f(s['wall_time_s']):>9} {f(s['iterations'], '{:d}'):>6} {f(s['cost'], '{:.6g}'):>12} "
              f"{str(s['status'])[:22]:>22} {f(s['time_per_iteration_s'] and 1e3 * s['time_per_iteration_s']):>9} "
              f"{f(s.get('ratio_to_ddp'), '{:.1f}'):>7}")
    o = r["one_off"]
    print(f"one-off [s]: model {f(o['model_build_s'])}, derivative library {f(o['codegen_build_s'])} "
          f"({'cached' if o['codegen_cached'] else 'built'}, {o['codegen_flags']}), "
          + ", ".join(f"{m} iteration {f(o[m + '_iteration'] and o[m + '_iteration']['build_time_s'])}"
                      for m in ("ddp", "ilqr"))
          + "".join(f", {n} build {f(o.get(n + '_build_s'))}" for n in ("ipopt", "fatrop") if n + "_build_s" in o))
    fl = r["floor"]
    print(f"floor: {1e3 * fl['floor_s']:.3f} ms per batched evaluation of all derivatives "
          f"(stage derivatives {1e3 * fl['stage_derivatives_s']:.3f}, Lagrangian Hessians {1e3 * fl['lagrangian_hessians_s']:.3f})")
    print(f"  DDP per iteration {f(fl['ddp_per_iteration_s'] and 1e3 * fl['ddp_per_iteration_s'])} ms = "
          f"{f(fl['ddp_per_iteration_over_floor'], '{:.2f}')} x floor (numpy reference: "
          f"{f(fl['numpy_per_iteration_over_floor'], '{:.1f}')} x); per iteration "
          f"{fl['ddp_sweeps_per_iteration']:.2f} sweeps, {fl['ddp_rollouts_per_iteration']:.2f} rollouts")
    if "kernel_linearize_s" in fl:
        print(f"  compiled kernels: linearisation {1e3 * fl['kernel_linearize_s']:.3f} ms, sweep "
              f"{f(fl.get('kernel_sweep_s') and 1e3 * fl['kernel_sweep_s'])} ms, rollout "
              f"{f(fl.get('kernel_rollout_s') and 1e3 * fl['kernel_rollout_s'])} ms")
    s = r["search"]
    print(f"search: {s['n_starts']} starts, {s['workers']} workers, {s['total_s']:.2f} s "
          f"(samples {', '.join(f'{x:.2f}' for x in s['samples_s'])})")
    sc = r["scaling"]
    if sc["rows"]:
        print("scaling (DDP; tau = horizon / N):" if sc["tau_scaled"] else "scaling (DDP; tau fixed):")
        print(f"{'belief':>10} {'N':>5} {'backend':>9} {'iters':>6} {'sweeps':>7} {'total [s]':>10} {'ms/iter':>10} "
              f"{'ms/sweep':>10} {'x diagonal':>10}")
        for row in sc["rows"]:
            print(f"{row['belief']:>10} {row['N']:5d} {row['backend']:>9} {row['iterations']:6d} {row['n_backward']:7d} "
                  f"{row['total_s']:10.3f} {1e3 * (row['per_iteration_s'] or 0):10.3f} {1e3 * row['per_sweep_s']:10.3f} "
                  f"{f(row.get('over_diagonal'), '{:.1f}'):>10}" + ("  (truncated)" if row["truncated"] else ""))
        for b, e in sc["exponents"].items():
            print(f"  {b}: time per iteration ~ N^{f(e['per_iteration'], '{:.2f}')}, per backward sweep ~ "
                  f"N^{f(e['per_sweep'], '{:.2f}')}, per linearisation ~ N^{f(e['per_linearization'], '{:.2f}')}, "
                  f"total ~ N^{f(e['total'], '{:.2f}')}")
    if "full_compile" in r:
        fc = r["full_compile"]
        print(f"full belief compiled DDP iteration: {f(fc['build_s'], '{:.1f}')} s to generate and compile at "
              f"{fc['flags']} ({f(fc.get('c_bytes') and fc['c_bytes'] / 1e6, '{:.1f}')} MB of C)")
    if "closed_loop" in r:
        print_closed_loop(r["closed_loop"], f)
    print("targets:")
    for k, t in r["targets"].items():
        print(f"  {k:30s} {f(t['value'], '{:.3g}'):>10} (target {t['target']}): "
              f"{'met' if t['met'] else ('n/a' if t['met'] is None else 'NOT met')}")
    m = r["peak_memory"]
    print(f"peak memory: {m['self_mb']:.0f} MB (this process), {m['children_mb']:.0f} MB (largest child process: "
          "search workers, compilers)")
    print(f"load average {r['machine']['load_average_start']} -> {r['machine']['load_average_end']}, "
          f"{r['machine']['cpu_count']} CPUs; bench {r['bench_wall_s']:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
