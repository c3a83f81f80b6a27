"""`run_fit`: eyehand-fit end to end (fit/runner.py's stages), writing DIR whole or not at all.

The file side of the fit: the data set and the config are read here (pipeline.settings: RunSettings,
RecordingSettings, FitSettings), each evaluation builds and solves the plan at its parameters
(`Evaluator`), and the estimator (eyehand_casadi.fit) runs on the typed objects.

DIR/fit.json: estimates (null when not determined, with the reason), standard errors (sandwich),
Wald and profile 95% intervals, the correlation of the estimates, the objective at the optimum,
the evaluations and the wall time; DIR/fit.png (profiles; pair plot for two or more);
DIR/evaluations.jsonl; DIR/run/ (eyehand-solve's run for the estimates); DIR/comparison/
(eyehand-data compare's output for that run).
"""
from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np

from .. import config as config_mod
from ..choices import METHODS
from ..executors import LocalExecutor
from ..fit import estimate as est
from ..fit import statistics
from ..fit.runner import Fit, Journal, grid_points, jacobian, profile_crossings, refine
from ..fit.settings import FitSettings
from ..io import RunDirectory, write_json_atomic, write_npz_atomic
from ..recordings.check import check_data
from ..recordings.compare import match_scene, model_result, trial_result
from ..recordings.events import model_samples
from ..recordings.settings import RecordingSettings
from ..runs import read_init_controls
from ..simulation.engine import simulate_trials
from ..simulation.worlds import sample_worlds
from .build import build, dask_executor, local_solver
from .context import quiet
from .data import load_scene
from .plan import solution_arrays, solve_plan
from .settings import RunSettings, config_seed, fit_settings, recording_settings, run_settings
from .solve import refine_plan

MODEL_SEED_OFFSET = 7919  # the model's simulated worlds are not the data's (a synthetic data set uses the seed)
NOISE_SEED_OFFSET = 1_000_003  # the tracker noise's stream, apart from the worlds'
PROFILE_BISECTIONS = 3  # one parameter: bisections locating each end of the profile interval (a range/2^3 finer end)
PLAN_SETTINGS = {"solver.verbose": 0}
VM_SETTINGS = {"codegen.enabled": False}  # fit.compile false: a new value would compile a new library


def parameter_config(cfg: dict, keys, theta) -> dict:
    """The config with the fitted keys set to theta (validated as any --set)."""
    return config_mod.apply_overrides(cfg, {k: float(v) for k, v in zip(keys, theta)})


def tracker_noise(gaze: np.ndarray, hands: dict, rng: np.random.Generator, gaze_sd: float, hand_sd: float):
    """(gaze, hands) with white Gaussian tracker noise added (std gaze_sd, hand_sd in scene widths per
    sample): the measurement that makes a trial's samples, the data's and the model's alike."""
    gaze = gaze + gaze_sd * rng.standard_normal(gaze.shape)
    return gaze, {h: xy + hand_sd * rng.standard_normal(xy.shape) for h, xy in hands.items()}


def recorded_trials(t_model: np.ndarray, states, rate_hz: float, rng: np.random.Generator, gaze_sd: float,
                    hand_sd: float):
    """Each trial's (t, gaze, hands) as a tracker records it: the true states (N+1, 17) resampled at
    rate_hz (`model_samples`) with `tracker_noise`, the trials in order from one stream `rng`."""
    for st in states:
        t, gaze, hands = model_samples(t_model, st, rate_hz)
        yield (t, *tracker_noise(gaze, hands, rng, gaze_sd, hand_sd))


def model_trials(s: RunSettings, fs: FitSettings, rec: RecordingSettings, problem, arrays: dict, meta,
                 initial_mean: np.ndarray) -> list[dict]:
    """The model's trials for the statistics, through the data's event analysis: its plan
    (fit.trials 0), or fit.trials closed-loop trials of the plan (eyehand-simulate's engine, DDP's
    feedback policy) in worlds of a fixed seed, recorded with the tracker's noise (fit.gaze_noise_deg,
    fit.hand_noise) of a fixed seed: the same worlds and noise at every evaluation (common random
    numbers: the objective does not jitter from one parameter value to the next).  The one place
    that turns a solved plan into the model's trials as the data path sees them."""
    if fs.trials == 0:
        return [model_result(arrays["t"], arrays["mean"], initial_mean, meta, rec, subject="model", trial=0, scene="model")]
    worlds = sample_worlds(problem, fs.trials, s.seed + MODEL_SEED_OFFSET, s.simulate.world)
    batch = simulate_trials(problem, arrays, "feedback", worlds, workers=1, codegen=s.codegen)
    rng = np.random.default_rng(s.seed + MODEL_SEED_OFFSET + NOISE_SEED_OFFSET)
    gaze_sd = fs.gaze_noise_deg / meta.screen.degrees_per_scene_width()
    recorded = recorded_trials(arrays["t"], np.asarray(batch.true_states)[:, :, :17], meta.sampling_rate_hz, rng,
                               gaze_sd, fs.hand_noise)
    return [trial_result(t, gaze, hands, initial_mean, meta, rec, subject="model", trial=i, scene="model")
            for i, (t, gaze, hands) in enumerate(recorded)]


def trials_covariance(rows: np.ndarray) -> np.ndarray:
    """The covariance of the trials' quantities (pairwise over the trials that have both; 0 where
    fewer than 2 do), for the model's sampling variance of its means."""
    ok = np.isfinite(rows)
    k = rows.shape[1]
    C = np.zeros((k, k))
    for a in range(k):
        for b in range(a, k):
            both = ok[:, a] & ok[:, b]
            if both.sum() >= 2:
                C[a, b] = C[b, a] = np.cov(rows[both, a], rows[both, b])[0, 1]
    return C


class Evaluator:
    """item {"theta": [...], "U0": (N, 6)} -> {"theta", "statistics", "status", "cost", "U", ...}.

    Picklable (the config mapping and typed settings, no CasADi object), so the evaluations run on
    the package's executors, dask workers included.  Each evaluation builds the problem of its
    parameters (they are constants of the CasADi functions) and solves it with the config's DDP
    method warm-started from the plan it is given, or (fit.search) by the config's whole search,
    which finds a plan of another shape where the optimum changes shape with the parameter (the
    obstacles' noise at N 40: the plans warm-started from 0.001 or 0.004 never reach the searched
    plan at 0.005, docs/fit.md)."""

    def __init__(self, cfg: dict, fs: FitSettings, rec: RecordingSettings, meta, initial_mean, order: list[str],
                 overrides: dict | None = None):
        plan_settings = {**PLAN_SETTINGS, **({} if fs.compile else VM_SETTINGS), "search.enabled": fs.search}
        self.cfg = config_mod.apply_overrides(cfg, {**plan_settings, **(overrides or {})})
        self.fs, self.rec, self.keys, self.meta, self.order = fs, rec, list(fs.keys), meta, list(order)
        self.initial_mean = np.asarray(initial_mean, float)

    def __call__(self, item: dict) -> dict:
        t0 = time.perf_counter()
        s = run_settings(parameter_config(self.cfg, self.keys, item["theta"]))
        problem, _ = build(s, quiet, quiet)
        if self.fs.search:  # the search's best plan (the warm start kept), refined to convergence in the step
            plan = solve_plan(s, problem, quiet, quiet)
            U = plan.result.U
            s, problem, plan = refine_plan(s, problem, plan, quiet, quiet)
            result = plan.result
        else:
            name = s.solver if s.solver in METHODS else "ddp"
            result = local_solver(s, problem, name, 0, quiet, quiet)(np.asarray(item["U0"], float))
            U = result.U
        arrays = solution_arrays(problem, result)
        trials = model_trials(s, self.fs, self.rec, problem, arrays, self.meta, self.initial_mean)
        rows = statistics.trial_matrix(trials, self.order, self.initial_mean)
        stats = statistics.column_means(rows)
        counts = np.isfinite(rows).sum(axis=0)
        # the model's sampling covariance of its means (each statistic a mean over the trials that have it)
        covariance = trials_covariance(rows) / np.sqrt(np.outer(np.maximum(counts, 1), np.maximum(counts, 1)))
        return {"theta": [float(v) for v in item["theta"]], "statistics": [None if not np.isfinite(v) else float(v) for v in stats],
                "status": result.status, "converged": bool(result.converged), "cost": float(result.cost),
                "fixation_order": trials[0]["fixation_order"], "time_s": time.perf_counter() - t0,
                "trials": len(trials), "statistics_covariance": covariance.tolist(), "U": np.asarray(U),
                "tau": s.tau}


def data_side(data: str, s: RunSettings, rec: RecordingSettings):
    """(meta, the trial results of the config's scene, its initial mean, reference order, rows, subjects)."""
    meta, trials, scenes, _ = check_data(data, rec, load_scene)
    m0 = s.scene.initial_mean()
    name = match_scene(m0, scenes, "--config", "the config's scene")
    results = [trial_result(tr.t, tr.gaze, tr.hands, m0, meta, rec, subject=tr.subject, trial=tr.trial,
                            scene=tr.scene) for tr in trials if tr.scene == name]
    order = statistics.reference_order(results)
    rows = statistics.trial_matrix(results, order, m0)
    return meta, results, m0, order, rows, np.array([r["subject"] for r in results])


def base_plan(cfg: dict, fs: FitSettings, partial: Path, echo) -> np.ndarray:
    """The plan at the start point by the config's search (reused from the partial directory)."""
    path = partial / "start_plan.npz"
    s = run_settings(config_mod.apply_overrides(parameter_config(cfg, fs.keys, fs.start), {"solver.verbose": 0}))
    if path.exists():
        echo(f"start plan: reused {path}")
        return read_init_controls(str(path), s.N)
    problem, _ = build(s, quiet, quiet)
    echo("start plan: the config's search at the start point")
    U = np.asarray(solve_plan(s, problem, quiet, quiet).result.U)
    write_npz_atomic(path, controls=U)
    return U


def fit_executor(fs: FitSettings, echo=None):
    """fit.executor's executor.  Local evaluations run on `fit.workers` spawned processes (1: in
    this process): the event analysis uses pymovements, whose polars thread pool deadlocks in a
    forked child (forked workers sat at 0% CPU), so the workers are fresh interpreters, the
    evaluator pickled to them as to dask's workers."""
    if fs.executor == "local":
        return LocalExecutor(fs.workers, echo, "fit.workers", start_method="spawn")
    return dask_executor("fit", fs)


def summarise(fs: FitSettings, theta_hat, V, profiles, q_min, verdicts, every, data, model_row) -> dict:
    se = np.sqrt(np.maximum(np.diag(V), 0))
    se = np.where(np.isfinite(se), se, np.nan)
    corr = est.correlation(V)
    params = {}
    for j, k in enumerate(fs.keys):
        xs, q = profiles[k]
        ok = verdicts[k] is None
        params[k] = {"estimate": float(theta_hat[j]) if ok else None, "standard_error": float(se[j]) if ok else None,
                     "interval_95": est.reported_interval(xs, q, q_min, theta_hat[j], se[j], fs.bounds[j], len(fs.keys) == 1)
                     if ok else None,
                     "wald_interval_95": [float(theta_hat[j] - 1.96 * se[j]), float(theta_hat[j] + 1.96 * se[j])] if ok else None,
                     "bounds": list(fs.bounds[j]), "determined": ok, "message": verdicts[k],
                     "objective_minimum_at": float(theta_hat[j])}
    return {"parameters": params, "correlation": [[None if not np.isfinite(c) else float(c) for c in r] for r in corr],
            "objective": q_min, "statistics": {n: {"data": None if not np.isfinite(d) else float(d), "model": m}
                                               for n, d, m in zip(statistics.names(), data, model_row["statistics"])},
            "evaluations": len(every)}


def _stages(fit: Fit, fs: FitSettings, U0: np.ndarray, keep: np.ndarray):
    """Grid, refinement from its best point, the estimate's row and the Jacobian there."""
    grid = fit.run(grid_points(fs.bounds, fs.grid), U0, "grid")
    best = tuple(min(grid, key=lambda r: r["objective"])["theta"])
    theta_hat = refine(fit, best, fs.bounds, fs.max_evaluations, fs.grid, U0)
    hat_row = fit.run([theta_hat], U0, "estimate")[0]
    G = jacobian(fit, theta_hat, fs.bounds, fs.step, keep, U0)
    if len(fs.keys) == 1:
        profile_crossings(fit, theta_hat, fs.bounds, U0, PROFILE_BISECTIONS)
    return grid, theta_hat, hat_row, G


def model_covariance(row: dict, keep: np.ndarray) -> np.ndarray:
    """The sampling covariance of an evaluation's model statistics (kept ones): 0 for the plan
    alone (fit.trials 0), else the covariance of its simulated trials' means."""
    C = np.asarray(row.get("statistics_covariance") or np.zeros((keep.size, keep.size)), float)
    return np.nan_to_num(C[np.ix_(keep, keep)]) if row["trials"] > 1 else np.zeros((int(keep.sum()),) * 2)


def _estimate(fs, journal, grid, theta_hat, hat_row, G, L, cov_k, keep, s_data) -> dict:
    """The sandwich covariance (Sigma the data's bootstrap covariance plus the model's own sampling
    covariance when its statistics are means of simulated trials), profiles, verdicts."""
    V = est.sandwich(G, L, cov_k + model_covariance(hat_row, keep))
    every = list(journal.rows.values())
    source = every if len(fs.keys) == 1 else grid
    pts, qs = np.array([r["theta"] for r in source]), np.array([r["objective"] for r in source])
    profiles = {k: est.profile(pts, qs, j) for j, k in enumerate(fs.keys)}
    q_min = min(hat_row["objective"], min(r["objective"] for r in every))
    verdicts = est.identifiability(list(fs.keys), fs.bounds, theta_hat, np.sqrt(np.maximum(np.diag(V), 0)),
                                   est.correlation(V), profiles, q_min)
    report = summarise(fs, theta_hat, V, profiles, q_min, verdicts, every, s_data, hat_row)
    report["time_per_evaluation_s"] = float(np.mean([r["time_s"] for r in every]))
    return report, profiles


def run_fit(data: str, cfg: dict, specs: list[str], out: str, resume: bool = False, overwrite: bool = False, echo=print,
            run_outputs: bool = True) -> dict:
    """eyehand-fit (module docstring).  run_outputs False: DIR without run/ and comparison/ (a recovery
    study reads fit.json alone; the two cost more than the fit's evaluations at N 40)."""
    t0 = time.perf_counter()
    s, rec, fs = run_settings(cfg), recording_settings(cfg), fit_settings(cfg, specs)
    directory = RunDirectory(out, overwrite=overwrite)
    staging = directory.stage()
    partial = Path(out).with_name(Path(out).name + ".partial")
    try:
        meta, results, m0, order, rows, subjects = data_side(data, s, rec)
        s_data, cov = statistics.data_statistics(rows, subjects, rec.bootstrap, config_seed(cfg))
        keep = np.isfinite(s_data) & np.array([n.split(".")[0] in fs.statistics for n in statistics.names()])
        cov_k = cov[np.ix_(keep, keep)]
        echo(f"eyehand-fit: {len(results)} trials of {len(set(subjects))} subjects{' (synthetic)' if meta.synthetic else ''}; "
             f"{int(keep.sum())} statistics; fitting {', '.join(fs.keys)}")
        journal = Journal(partial / "evaluations.jsonl", resume)
        U0 = base_plan(cfg, fs, partial, echo)
        with fit_executor(fs, echo) as executor:
            # evaluations in parallel: each one's search on one core (the workers already use them all)
            parallel = not isinstance(executor, LocalExecutor) or executor.workers > 1
            evaluator = Evaluator(cfg, fs, rec, meta, m0, order, {"search.workers": 1} if parallel else {})
            fit = Fit(evaluator, executor, journal, s_data, keep, None, cov_k, echo)
            # W = (Sigma_data + Sigma_model)^-1, Sigma_model the model's sampling covariance at the start point: the
            # variance of r = s_data - m(theta_0) when m is a mean of simulated trials (simulated moments), so that Q
            # is ~chi-square and its profile's 3.84 rise a 95% interval
            start = fit.run([fs.start], U0, "start")[0]
            L = est.weight_factor(cov_k + model_covariance(start, keep), len(results), order_first=bool(keep[0]))
            fit.set_weight(L)
            grid, theta_hat, hat_row, G = _stages(fit, fs, U0, keep)
        report, profiles = _estimate(fs, journal, grid, theta_hat, hat_row, G, L, cov_k, keep, s_data)
        report.update(data=str(data), synthetic=bool(meta.synthetic), trials=len(results), subjects=sorted(set(subjects.tolist())),
                      reference_order=order, fitted_keys=list(fs.keys), start=list(fs.start), wall_time_s=time.perf_counter() - t0,
                      method="minimum distance on the three criteria's statistics (docs/fit.md)")
        write_outputs(staging, report, profiles, grid, cfg, fs, theta_hat, fit.plan(theta_hat), partial, data, run_outputs)
        directory.publish()
    except BaseException:
        directory.discard()
        raise
    shutil.rmtree(partial, ignore_errors=True)
    for k, p in report["parameters"].items():
        echo(f"{k}: " + (f"{p['estimate']:.5g} +- {p['standard_error']:.3g} (95% [{p['interval_95'][0]:.5g}, "
                         f"{p['interval_95'][1]:.5g}])" if p["determined"] else p["message"]))
    return report


def write_outputs(staging: Path, report, profiles, grid, cfg, fs: FitSettings, theta_hat, U_hat, partial: Path, data,
                  run_outputs: bool = True):
    """fit.json, fit.png, evaluations.jsonl, run/ (the estimates' plan), comparison/ (eyehand-data compare)."""
    from ..fit.plots import plot_fit
    from .data import run_compare
    from .solve import run_solve

    plot_fit(report, profiles, grid, list(fs.keys), staging / "fit.png")
    shutil.copy(partial / "evaluations.jsonl", staging / "evaluations.jsonl")
    if not run_outputs:
        write_json_atomic(staging / "fit.json", report)
        return
    write_npz_atomic(partial / "estimate_plan.npz", controls=U_hat)
    # the estimates' run as the evaluations made it: the search and its refinement (fit.search), else
    # one solve warm-started from the estimate's plan
    plan = {} if fs.search else {"search.enabled": False, "search.init": str(partial / "estimate_plan.npz")}
    c = config_mod.apply_overrides(parameter_config(cfg, fs.keys, theta_hat),
                                   {**plan, "solver.verbose": 0, "output.dir": str(staging / "run")})
    run_solve(c, None, echo=quiet, write_dir=staging / "run")
    run_compare(data, [str(staging / "run")], str(staging / "comparison"), cfg)
    write_json_atomic(staging / "fit.json", report)
