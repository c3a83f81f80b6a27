"""One analysis for both sides: fixations by pymovements' I-VT or I-DT, labels, order, leads.

A trial (human, synthetic, or the model's trajectory resampled at the tracker's rate by
`model_samples`) goes through the same steps:

1. positions in scene units -> pixels (the metadata's `screen.scene_px`) -> degrees of visual
   angle by pymovements' `pix2deg` (origin upper left);
2. velocities in deg/s by pymovements' `pos2vel` (`recordings.velocity_method`), fixations by its
   `ivt` (`recordings.velocity_threshold_deg_s`) or `idt` (`recordings.dispersion_threshold_deg`),
   at least `recordings.min_fixation_s` long; a missing sample (NaN, a blink) ends a fixation;
3. each fixation's position (mean of its samples, scene units) labelled with the nearest scene
   point (analysis.metrics: left gate, right gate, target, start), the order of the labels with
   repeats merged (a corrective saccade lands on the same label), each gate's crossing by its hand
   and the gaze's lead (metrics.gate_crossings and metrics.gaze_leads: the plan analysis's own
   functions, so the model's plan gives the same order and leads either way).
"""
from __future__ import annotations

import math

import numpy as np

from eyehand_casadi.analysis import metrics
from eyehand_casadi.model import layout

from .format import Screen
from .settings import RecordingSettings


def to_degrees(xy: np.ndarray, screen: Screen) -> np.ndarray:
    """(n, 2) scene units -> (n, 2) degrees of visual angle from the screen's centre (pymovements)."""
    from pymovements.transforms.numpy import pix2deg

    return pix2deg(screen.scene_to_px(xy), screen_px=screen.resolution_px, screen_cm=screen.size_cm,
                   distance_cm=screen.distance_cm, origin="upper left")


def _onsets_offsets(events) -> tuple[np.ndarray, np.ndarray]:
    frame = events.frame
    return frame["onset"].to_numpy().astype(int), frame["offset"].to_numpy().astype(int)


def detect_fixations(t: np.ndarray, gaze: np.ndarray, screen: Screen, rate_hz: float, settings: RecordingSettings) -> list[dict]:
    """Fixations of one trial's gaze (n, 2) in scene units sampled at rate_hz (see the module
    docstring): [{start_index, end_index, start_s, end_s, duration_s, x, y}] in time order."""
    from pymovements.events.detection import idt, ivt
    from pymovements.transforms.numpy import pos2vel

    deg = to_degrees(gaze, screen)
    index = np.arange(t.size, dtype=np.int64)
    # pymovements' durations are in the units of `timesteps` (here sample indices), as an int
    min_samples = int(math.ceil(settings.min_fixation_s * rate_hz - 1e-9))
    if settings.detection == "ivt":
        vel = pos2vel(deg, sampling_rate=rate_hz, method=settings.velocity_method)
        events = ivt(velocities=vel, timesteps=index, minimum_duration=min_samples,
                     velocity_threshold=settings.velocity_threshold_deg_s)
    else:
        events = idt(positions=deg, timesteps=index, minimum_duration=min_samples,
                     dispersion_threshold=settings.dispersion_threshold_deg)
    out = []
    for a, b in zip(*_onsets_offsets(events)):
        pos = np.nanmean(gaze[a:b + 1], axis=0)
        out.append({"start_index": int(a), "end_index": int(b), "start_s": float(t[a]), "end_s": float(t[b]),
                    "duration_s": float(t[b] - t[a]), "x": float(pos[0]), "y": float(pos[1])})
    return out


def _filled(t: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """xy with NaN runs linearly interpolated (a hand's gap), for the gate crossing."""
    out = np.array(xy, dtype=float)
    for c in range(out.shape[1]):
        ok = np.isfinite(out[:, c])
        if ok.any() and not ok.all():
            out[~ok, c] = np.interp(t[~ok], t[ok], out[ok, c])
    return out


def state_trace(t: np.ndarray, gaze: np.ndarray, hands: dict, initial_mean: np.ndarray) -> np.ndarray:
    """(n, 17) trace in the model's state layout: the trial's hands and gaze, the scene's target
    and obstacles (fixed at the config's means), k zero: what metrics.gate_crossings reads."""
    mean = np.tile(np.asarray(initial_mean, dtype=float), (t.size, 1))
    mean[:, layout.HAND1:layout.HAND1 + 2] = _filled(t, hands["hand1"])
    mean[:, layout.HAND2:layout.HAND2 + 2] = _filled(t, hands["hand2"])
    mean[:, layout.GAZE:layout.GAZE + 2] = gaze
    mean[:, layout.K] = 0.0
    return mean


def analyse_trial(t, gaze, hands, initial_mean, screen: Screen, rate_hz: float, settings: RecordingSettings) -> dict:
    """Fixations (labelled), order and gate leads of one trial (see the module docstring)."""
    t = np.asarray(t, dtype=float)
    points = metrics.scene_points(np.asarray(initial_mean, dtype=float)[None, :])
    fixations = []
    for f in detect_fixations(t, np.asarray(gaze, dtype=float), screen, rate_hz, settings):
        label, dist = metrics.label_point((f["x"], f["y"]), points)
        fixations.append({**f, "label": label, "distance": dist})
    crossings = metrics.gate_crossings(t, state_trace(t, gaze, hands, initial_mean))
    return {"fixations": fixations, "fixation_order": metrics.merge_consecutive(f["label"] for f in fixations),
            "gaze_lead_s": metrics.gaze_leads(fixations, crossings), "gate_crossings": crossings}


def model_samples(t_model: np.ndarray, mean: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray, dict]:
    """The model's trajectory (N+1 states at t_model) resampled at rate_hz by linear interpolation:
    (t, gaze (n, 2), hands {hand1, hand2} (n, 2)), as a tracker would have recorded it."""
    t_model = np.asarray(t_model, dtype=float)
    t = t_model[0] + np.arange(int(math.floor((t_model[-1] - t_model[0]) * rate_hz + 1e-9)) + 1) / rate_hz

    def xy(i):
        return np.stack([np.interp(t, t_model, mean[:, i]), np.interp(t, t_model, mean[:, i + 1])], axis=1)

    return t - t_model[0], xy(layout.GAZE), {"hand1": xy(layout.HAND1), "hand2": xy(layout.HAND2)}
