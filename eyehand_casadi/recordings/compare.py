"""`eyehand-data compare`'s analysis: the model beside a data set on the paper's three criteria.

For each run of eyehand-solve given (`--run`, repeatable): the data's scene with the same
geometry (hands' starts, target, obstacles), the model's plan resampled at the data's rate and
analysed by the data's own event code (events.py), and the criteria (criteria.py); with
`--simulate`, an eyehand-simulate run of the same scene, its closed-loop trials through the same
path too.  The workflow (eyehand_casadi.pipeline.data) reads the runs (runs.read_solution), draws
figure 2 of the paper for the data beside the model (plots.py) and writes the files.
"""
from __future__ import annotations

import numpy as np

from eyehand_casadi.model import layout

from . import events
from .criteria import criteria, task_order
from .format import DataError
from .settings import RecordingSettings, SceneSettings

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


def match_scene(initial_mean, scenes: dict[str, SceneSettings], key: str, where: str) -> str:
    """The name of the data's scene with the geometry of `initial_mean` (hands' starts, target, obstacles)."""
    for name, sc in scenes.items():
        if np.max(np.abs(_geometry(sc.initial_mean()) - _geometry(initial_mean))) <= SCENE_TOLERANCE:
            return name
    raise DataError(f"{key}: {where}: its scene matches none of the data's scenes ({', '.join(scenes)})")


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


def trial_results(meta, trials, scenes: dict[str, SceneSettings], settings: RecordingSettings) -> list[dict]:
    """The data's checked trials (check.check_data) through the event analysis, each in its scene."""
    return [trial_result(tr.t, tr.gaze, tr.hands, scenes[tr.scene].initial_mean(), meta, settings,
                         subject=tr.subject, trial=tr.trial, scene=tr.scene) for tr in trials]


def compare_scene(run: str, plan: tuple[SceneSettings, dict], meta, data_results: list[dict],
                  scenes: dict[str, SceneSettings], settings: RecordingSettings, seed: int, simulate=None) -> dict:
    """One run's comparison: `plan` its scene and solution arrays (t, mean), matched to the data's
    scene of the same geometry; `simulate` (its scene, times, true states (T, N+1, 17)) or None."""
    run_scene, sol = plan
    m0 = run_scene.initial_mean()
    name = match_scene(m0, scenes, "--run", run)
    trials = [r for r in data_results if r["scene"] == name]
    model = model_result(sol["t"], sol["mean"], m0, meta, settings, subject="model", trial=0, scene=name)
    out = {"scene": name, "run": str(run), "trials": len(trials), "subjects": sorted({r["subject"] for r in trials}),
           "model": _summary(model), "criteria": criteria(trials, model, settings, seed),
           "_model": model, "_trials": trials}
    if simulate is not None:
        sim_scene, t_sim, states = simulate
        if match_scene(sim_scene.initial_mean(), scenes, "--simulate", "the simulate run") == name:
            loop = [model_result(t_sim, s, m0, meta, settings, subject="model", trial=i, scene=name) for i, s in enumerate(states)]
            out["closed_loop"], out["_closed_loop"] = closed_loop_summary(loop), loop
    return out
