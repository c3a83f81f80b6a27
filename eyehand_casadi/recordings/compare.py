"""`eyehand-data compare`: the model beside a data set on the paper's three criteria.

For each run of eyehand-solve given (`--run`, repeatable): the data's scene with the same
geometry (hands' starts, target, obstacles), the model's plan resampled at the data's rate and
analysed by the data's own event code (events.py), the criteria (criteria.py), and figure 2 of
the paper for the data beside the model (plots.py); with `--simulate`, an eyehand-simulate run of
the same scene, its closed-loop trials through the same path too.  Writes, into a fresh directory
published whole (io.RunDirectory): data_comparison.json, data_comparison.md (the table) and
figure_<scene>.png.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from eyehand_casadi.config import load_config, read_solution, scene
from eyehand_casadi.io import RunDirectory, write_bytes_atomic, write_json_atomic
from eyehand_casadi.model import layout

from . import events
from .check import check_data
from .criteria import criteria, task_order
from .format import DataError

SCENE_TOLERANCE = 1e-6  # scene units: a run's scene is the data's when every element agrees to this


def trial_result(t, gaze, hands, initial_mean, meta, settings, **ids) -> dict:
    r = events.analyse_trial(t, gaze, hands, initial_mean, meta.screen, meta.sampling_rate_hz, settings)
    return {**ids, **r, "t": np.asarray(t, float), "hands": hands, "gaze": np.asarray(gaze, float)}


def model_result(t_model, mean, initial_mean, meta, settings, **ids) -> dict:
    """The model's trajectory as a tracker would record it, through the data's analysis."""
    t, gaze, hands = events.model_samples(t_model, mean, meta.sampling_rate_hz)
    return trial_result(t, gaze, hands, initial_mean, meta, settings, **ids)


def _geometry(initial_mean: np.ndarray) -> np.ndarray:
    keep = [layout.HAND1, layout.HAND1 + 1, layout.HAND2, layout.HAND2 + 1, layout.TARGET, layout.TARGET + 1]
    keep += [i + c for i in layout.OBSTACLES for c in (0, 1)]
    return np.asarray(initial_mean)[keep]


def match_scene(initial_mean, configs: dict, key: str, where: str) -> str:
    for name, cfg in configs.items():
        if np.max(np.abs(_geometry(scene(cfg).initial_mean()) - _geometry(initial_mean))) <= SCENE_TOLERANCE:
            return name
    raise DataError(f"{key}: {where}: its scene matches none of the data's scenes ({', '.join(configs)})")


def read_run(run_dir: str) -> tuple[dict, dict]:
    """The config and solution of an eyehand-solve run directory (config.read_solution's checks)."""
    d = Path(run_dir)
    if not (d / "config.yaml").is_file():
        raise DataError(f"--run: {d}: not a run directory of eyehand-solve (no config.yaml)")
    cfg = load_config(d / "config.yaml")
    n = cfg["horizon"]["N"]
    sol = read_solution(d / "solution.npz", "--run", {"t": (n + 1,), "mean": (n + 1, layout.NX_MEAN)}, ("t", "mean"))
    return cfg, sol


def read_simulation(sim_dir: str) -> tuple[dict, np.ndarray, np.ndarray]:
    """The config, times and belief planner's true states (T, N+1, 17) of an eyehand-simulate run."""
    d = Path(sim_dir)
    if not (d / "config.yaml").is_file():
        raise DataError(f"--simulate: {d}: not a run directory of eyehand-simulate (no config.yaml)")
    cfg = load_config(d / "config.yaml")
    n = cfg["horizon"]["N"]
    arr = read_solution(d / "trials.npz", "--simulate", {"t": (n + 1,)}, ("t", "belief_true_states"))
    states = np.asarray(arr["belief_true_states"], dtype=float)
    if states.ndim != 3 or states.shape[1:] != (n + 1, layout.NX_MEAN) or not np.all(np.isfinite(states)):
        raise DataError(f"--simulate: {d / 'trials.npz'}: expected finite belief_true_states of shape (T, {n + 1}, {layout.NX_MEAN})")
    return cfg, arr["t"], states


def _summary(r: dict) -> dict:
    """A trial result without its arrays, for the JSON."""
    return {k: v for k, v in r.items() if k not in ("t", "hands", "gaze")}


def closed_loop_summary(results: list[dict]) -> dict:
    orders = {}
    for r in results:
        key = " > ".join(task_order(r["fixation_order"])) or "(none)"
        orders[key] = orders.get(key, 0) + 1
    leads = {g: [r["gaze_lead_s"][g]["lead_s"] for r in results if r["gaze_lead_s"][g]["lead_s"] is not None]
             for g in ("left", "right")}
    return {"trials": len(results), "orders": dict(sorted(orders.items(), key=lambda kv: -kv[1])),
            "lead_mean_s": {g: float(np.mean(v)) if v else None for g, v in leads.items()}}


def compare_scene(run: str, cfg: dict, meta, data_results, configs, settings, simulate=None) -> dict:
    run_cfg, sol = read_run(run)
    m0 = scene(run_cfg).initial_mean()
    name = match_scene(m0, configs, "--run", run)
    trials = [r for r in data_results if r["scene"] == name]
    model = model_result(sol["t"], sol["mean"], m0, meta, settings, subject="model", trial=0, scene=name)
    out = {"scene": name, "run": str(run), "trials": len(trials), "subjects": sorted({r["subject"] for r in trials}),
           "model": _summary(model), "criteria": criteria(trials, model, settings, cfg["seed"]),
           "_model": model, "_trials": trials}
    if simulate is not None:
        sim_cfg, t_sim, states = simulate
        if match_scene(scene(sim_cfg).initial_mean(), configs, "--simulate", "the simulate run") == name:
            loop = [model_result(t_sim, s, m0, meta, settings, subject="model", trial=i, scene=name) for i, s in enumerate(states)]
            out["closed_loop"], out["_closed_loop"] = closed_loop_summary(loop), loop
    return out


def run_compare(data: str, runs: list[str], out: str, cfg: dict, simulate: str | None = None,
                overwrite: bool = False, formats=("png",)) -> dict:
    """The comparison (see the module docstring); returns the JSON written."""
    from .plots import plot_comparison
    from .table import comparison_table

    settings = cfg["recordings"]
    meta, trials, configs, summary = check_data(data, settings)
    sim = read_simulation(simulate) if simulate else None
    results = [trial_result(tr.t, tr.gaze, tr.hands, scene(configs[tr.scene]).initial_mean(), meta, settings,
                            subject=tr.subject, trial=tr.trial, scene=tr.scene) for tr in trials]
    scenes = [compare_scene(run, cfg, meta, results, configs, settings, sim) for run in runs]
    directory = RunDirectory(out, overwrite=overwrite)
    staging = directory.stage()
    try:
        figures = {}
        for s in scenes:
            figures[s["scene"]] = plot_comparison(s, meta, configs[s["scene"]], staging / f"figure_{s['scene']}", formats)
        report = {"data": {k: summary[k] for k in ("data", "synthetic", "samples", "subjects", "trials", "scenes",
                                                     "sampling_rate_hz", "gaps")},
                  "settings": dict(settings), "seed": cfg["seed"],
                  "scenes": {s["scene"]: {k: v for k, v in s.items() if not k.startswith("_")} for s in scenes},
                  "figures": {k: [Path(p).name for p in v] for k, v in figures.items()}}
        write_json_atomic(staging / "data_comparison.json", report)
        write_bytes_atomic(staging / "data_comparison.md", comparison_table(report).encode())
        directory.publish()
    except BaseException:
        directory.discard()
        raise
    return report
