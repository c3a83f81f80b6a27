"""Synthetic data made by the model itself, for eyehand-fit's recovery studies (docs/fit.md).

The model's plan at the true parameters (the config's search), executed closed loop (DDP's
feedback policy on the EKF's belief, eyehand-simulate's engine) in true worlds drawn from the
prior scaled by `world.prior_scale`; each trial's true states resampled at the tracker's rate
(recordings.events.model_samples) plus Gaussian tracker noise on the gaze (in degrees) and the
hands.  Written as a data set of the recordings' format, `synthetic: true`, samples in
`synthetic_model_samples.parquet`; the true parameters go to `synthetic_truth.json` only (the
scene's config beside the data holds the geometry, not them).
"""
from __future__ import annotations

import numpy as np
import pandas as pd
import yaml

from .. import config as config_mod
from ..io import write_json_atomic
from ..recordings.format import COLUMNS, METADATA_NAME, metadata_tree
from ..recordings.read import write_samples
from ..recordings.synthetic import EXAMPLE_SCREEN
from ..simulation.engine import simulate_trials
from ..simulation.worlds import sample_worlds
from .build import build
from .context import quiet
from .data import SYNTHETIC_TRUTH, _published
from .fit import NOISE_SEED_OFFSET, PLAN_SETTINGS, VM_SETTINGS, parameter_config, recorded_trials
from .plan import solution_arrays, solve_plan
from .settings import RunSettings, run_settings, scene_section

SAMPLES = "synthetic_model_samples.parquet"


def closed_loop_states(s: RunSettings, trials: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(t (N+1,), true states (trials, N+1, 17)) of the settings' plan run closed loop (feedback)."""
    problem, _ = build(s, quiet, quiet)
    arrays = solution_arrays(problem, solve_plan(s, problem, quiet, quiet).result)
    worlds = sample_worlds(problem, trials, seed, s.simulate.world)
    batch = simulate_trials(problem, arrays, "feedback", worlds, workers=1, codegen=s.codegen)
    return problem.times(), np.asarray(batch.true_states)[:, :, :17]


def _samples(t_model, states, trials: int, rate_hz: float, seed: int, gaze_noise_deg: float, hand_noise: float):
    """The trials' samples as a tracker records them (gaze and hand noise), one frame."""
    rng = np.random.default_rng(seed + NOISE_SEED_OFFSET)
    gaze_sd = gaze_noise_deg / EXAMPLE_SCREEN.degrees_per_scene_width()
    frames = []
    for i, (t, gaze, hands) in enumerate(recorded_trials(t_model, states, rate_hz, rng, gaze_sd, hand_noise)):
        cols = {"subject": f"S{i // trials + 1}", "trial": i % trials + 1, "scene": "default", "t": t,
                "gaze_x": gaze[:, 0], "gaze_y": gaze[:, 1]}
        for h, side in (("hand1", "left"), ("hand2", "right")):
            cols[f"{side}_x"], cols[f"{side}_y"] = hands[h][:, 0], hands[h][:, 1]
        frames.append(pd.DataFrame(cols))
    return pd.concat(frames, ignore_index=True)[list(COLUMNS)]


def model_dataset(cfg: dict, truth: dict, out: str, subjects: int = 6, trials: int = 10, rate_hz: float = 250.0,
                  seed: int = 0, gaze_noise_deg: float = 0.1, hand_noise: float = 0.001, overwrite: bool = False) -> dict:
    """Write the data set (see the module docstring); returns its truth."""
    s = run_settings(config_mod.apply_overrides(parameter_config(cfg, list(truth), list(truth.values())),
                                                 {**PLAN_SETTINGS, **VM_SETTINGS}))
    t_model, states = closed_loop_states(s, subjects * trials, seed)
    df = _samples(t_model, states, trials, rate_hz, seed, gaze_noise_deg, hand_noise)
    info = {"truth": truth, "subjects": subjects, "trials": trials, "rate_hz": rate_hz, "seed": seed,
            "gaze_noise_deg": gaze_noise_deg, "hand_noise": hand_noise, "prior_scale": s.simulate.world["prior_scale"]}

    def write(staging):
        write_samples(df, staging / SAMPLES)
        (staging / "scene.yaml").write_text(yaml.safe_dump(scene_section(cfg), sort_keys=False))
        meta = metadata_tree(rate_hz, SAMPLES, EXAMPLE_SCREEN, {"default": "scene.yaml"}, synthetic=True,
                             description="SYNTHETIC: the model's closed-loop trials plus tracker noise "
                                         "(eyehand_casadi/pipeline/fit_synthetic.py), not human subjects")
        (staging / METADATA_NAME).write_text(yaml.safe_dump(meta, sort_keys=False))
        write_json_atomic(staging / SYNTHETIC_TRUTH, info)
        return info

    return _published(out, overwrite, write)
