"""Synthetic human-like recordings, to develop and test on: a scripted agent, NOT the model.

No human data set of this task is reachable, so this generator stands in for one, with the
properties the paper and the eye-movement literature describe, each with a known truth:

* hands: a minimum-jerk reach from the start to the target (`movement_s` per subject, trial to
  trial variation), bent inwards by `curvature` (scene widths at mid-path; the paper's subjects
  "move the hands in an inward-curved trajectory"), hand-tracker noise;
* gaze: fixates the start, saccades at `first_saccade_s` to the gate its hand reaches first, leaves
  it `lead_s` before that hand crosses the gate's line, then the other gate (left `lead_s` before
  its hand crosses), then the target; with probability `swap_probability` the gates are visited the
  other way round;
* saccades on the human main sequence: duration 2.2 ms/deg * amplitude + 21 ms, a minimum-jerk
  (bell-shaped velocity) profile; primary saccades undershoot by `undershoot` of their amplitude
  (per subject), a corrective saccade follows with `corrective_probability`;
* fixations: landing jitter (`jitter_deg`), drift as a random walk (`drift_deg_per_sqrt_s`), tracker
  noise (`tracker_noise_deg`), blinks as NaN runs inside fixations (`blinks_per_s`);
* subjects differ in lead, latency, undershoot, curvature and speed (the `*_sd` between subjects).

`synthesize` returns the samples table (format.py) and the truth of every trial: its fixations
(onset, offset, noise-free mean position, label), order and gaze leads.  Every value is drawn from
one seeded generator: the same arguments give the same data.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from eyehand_casadi.analysis import metrics
from eyehand_casadi.model import layout

from .events import to_degrees
from .format import COLUMNS, Screen

# The example's display: a 1920 x 1080 screen 100 cm wide, the scene a 1080-px square in its middle,
# viewed from 67.9 cm so that the scene spans 45 degrees (the paper's field of view).
EXAMPLE_SCREEN = Screen(resolution_px=(1920.0, 1080.0), size_cm=(100.0, 56.25), distance_cm=67.9,
                        scene_px=(420.0, 1080.0, 1080.0))


@dataclass(frozen=True)
class Population:
    """The synthetic subjects' population: means and SDs (between subjects; within a subject, trial to trial)."""

    lead_s: dict = field(default_factory=lambda: {"left": 0.2, "right": 0.2})
    lead_subject_sd: float = 0.03
    lead_trial_sd: float = 0.04
    first_saccade_s: float = 0.25
    first_saccade_sd: float = 0.05
    min_fixation_s: float = 0.15       # a scripted fixation lasts at least this long
    undershoot: float = 0.08           # fraction of a primary saccade's amplitude
    undershoot_subject_sd: float = 0.04
    corrective_probability: float = 0.6
    corrective_after_s: tuple = (0.12, 0.2)
    corrective_min_deg: float = 0.75   # no correction of a smaller error (humans leave small ones, Carpenter 1988)
    jitter_deg: float = 0.3
    drift_deg_per_sqrt_s: float = 0.15
    tracker_noise_deg: float = 0.02
    hand_noise: float = 0.0005         # scene widths
    blinks_per_s: float = 0.1
    blink_s: tuple = (0.08, 0.2)
    curvature: float = 0.015           # scene widths, inwards at mid-path
    curvature_subject_sd: float = 0.008
    curvature_trial_sd: float = 0.004
    movement_s: float = 2.7
    movement_subject_sd: float = 0.1
    movement_trial_sd: float = 0.05
    trial_s: float = 3.0
    swap_probability: float = 0.05


def minimum_jerk(s: np.ndarray) -> np.ndarray:
    """The minimum-jerk profile 10 s^3 - 15 s^4 + 6 s^5 on s clipped to [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    return s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)


def saccade_duration_s(amplitude_deg: float) -> float:
    """The human main sequence: 2.2 ms per degree + 21 ms (Carpenter 1988; Baloh et al. 1975)."""
    return 0.0022 * amplitude_deg + 0.021


def _subject(pop: Population, rng: np.random.Generator) -> dict:
    return {"lead": {g: pop.lead_s[g] + pop.lead_subject_sd * rng.standard_normal() for g in metrics.GATE_NAMES},
            "first_saccade_s": max(0.1, pop.first_saccade_s + pop.first_saccade_sd * rng.standard_normal()),
            "undershoot": float(np.clip(pop.undershoot + pop.undershoot_subject_sd * rng.standard_normal(), 0.0, 0.3)),
            "curvature": pop.curvature + pop.curvature_subject_sd * rng.standard_normal(),
            "movement_s": pop.movement_s + pop.movement_subject_sd * rng.standard_normal()}


def _hand_path(t, start, target, duration, curvature) -> np.ndarray:
    start, target = np.asarray(start, float), np.asarray(target, float)
    d = target - start
    normal = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    if normal[0] * (0.5 - start[0]) < 0:  # inwards: towards the midline
        normal = -normal
    s = minimum_jerk(t / duration)
    return start + s[:, None] * d + (curvature * np.sin(np.pi * s))[:, None] * normal


def _schedule(t_cross: dict, subject: dict, pop: Population, rng) -> list[tuple[float, str]]:
    """[(saccade start s, goal label)] of one trial: the gates in order of their hands' crossings."""
    first, second = sorted(metrics.GATE_NAMES, key=lambda g: t_cross[g])
    if rng.random() < pop.swap_probability:
        first, second = second, first
    t1 = max(0.1, subject["first_saccade_s"] + 0.03 * rng.standard_normal())
    leave = {g: t_cross[g] - subject["lead"][g] - pop.lead_trial_sd * rng.standard_normal() for g in (first, second)}
    t_first = max(t1 + pop.min_fixation_s, min(leave[first], leave[second] - pop.min_fixation_s))
    t_second = max(t_first + pop.min_fixation_s, leave[second])
    t_second = min(t_second, pop.trial_s - pop.min_fixation_s)
    return [(t1, f"{first}_gate"), (t_first, f"{second}_gate"), (t_second, "target")]


def _add_corrections(plan, subject, pop, rng) -> list[tuple[float, str, bool]]:
    """The schedule with corrective saccades: (start s, goal label, primary?)."""
    out = []
    ends = [s for s, _ in plan[1:]] + [pop.trial_s]
    for (start, goal), end in zip(plan, ends):
        out.append((start, goal, True))
        if subject["undershoot"] > 0 and rng.random() < pop.corrective_probability:
            tc = start + rng.uniform(*pop.corrective_after_s)
            if tc + pop.min_fixation_s < end:
                out.append((tc, goal, False))
    return out


def _saccade(pos, goal_label, primary, points, subject, pop, screen, rng):
    """(landing, duration s) of the next saccade from pos, or None for a correction too small to make."""
    deg_per_sw = screen.degrees_per_scene_width()
    goal = np.asarray(points[goal_label], float)
    if not primary and _degrees_between(pos, goal, screen) < pop.corrective_min_deg:
        return None
    aim = pos + (1.0 - subject["undershoot"]) * (goal - pos) if primary else goal
    landing = aim + pop.jitter_deg / deg_per_sw * rng.standard_normal(2)
    return landing, saccade_duration_s(_degrees_between(pos, landing, screen))


def _degrees_between(a, b, screen) -> float:
    return float(np.linalg.norm(np.diff(to_degrees(np.stack([a, b]), screen), axis=0)))


def _gaze(t, plan, points, subject, pop, screen, rng) -> tuple[np.ndarray, list[dict]]:
    """The noise-free gaze (drift included) and the true fixations of a schedule: each fixation
    from the end of a saccade to the start of the next, its position the mean of its samples."""
    step = pop.drift_deg_per_sqrt_s / screen.degrees_per_scene_width() * math.sqrt(t[1] - t[0])
    gaze = np.empty((t.size, 2))
    pos = np.asarray(points["start"], float) + pop.jitter_deg / screen.degrees_per_scene_width() * rng.standard_normal(2)
    bounds = [0.0] + [s for s, _, _ in plan] + [t[-1] + 1.0]
    spans = []  # [first sample, last sample, label] of each fixation
    for k in range(len(bounds) - 1):
        sel = np.flatnonzero((t >= bounds[k]) & (t < bounds[k + 1]))
        move = None if k == 0 else _saccade(pos, plan[k - 1][1], plan[k - 1][2], points, subject, pop, screen, rng)
        if move is None:
            landing, dur = pos, 0.0
        else:
            landing, dur = move
        tk = t[sel]
        moving = tk < bounds[k] + dur
        drift = np.cumsum(np.where(moving[:, None], 0.0, step * rng.standard_normal((tk.size, 2))), axis=0)
        path = pos + minimum_jerk((tk - bounds[k]) / dur)[:, None] * (landing - pos) if dur > 0 else np.tile(pos, (tk.size, 1))
        gaze[sel] = path + drift
        still = sel[~moving]
        if still.size and move is None and spans:  # no saccade: the fixation goes on
            spans[-1][1] = int(still[-1])
        elif still.size:
            spans.append([int(still[0]), int(still[-1]), "start" if k == 0 else plan[k - 1][1]])
        pos = gaze[sel[-1]] if sel.size else pos
    fixations = [{"start_s": float(t[a]), "end_s": float(t[b]), "label": label,
                  "x": float(gaze[a:b + 1, 0].mean()), "y": float(gaze[a:b + 1, 1].mean())} for a, b, label in spans]
    return gaze, fixations


def _blinks(t, fixations, pop, rng) -> np.ndarray:
    """A mask of blink samples: NaN runs inside fixations, at least 0.1 s from their ends."""
    mask = np.zeros(t.size, dtype=bool)
    for _ in range(rng.poisson(pop.blinks_per_s * pop.trial_s)):
        f = fixations[rng.integers(len(fixations))]
        dur = rng.uniform(*pop.blink_s)
        lo, hi = f["start_s"] + 0.1, f["end_s"] - 0.1 - dur
        if hi > lo:
            b = rng.uniform(lo, hi)
            mask |= (t >= b) & (t < b + dur)
    return mask


def synthetic_trial(initial_mean, subject: dict, pop: Population, screen: Screen, rate_hz: float, rng) -> tuple[dict, dict]:
    """One trial's columns (t, gaze_x, ..., right_y) and its truth (fixations, order, leads)."""
    m0 = np.asarray(initial_mean, float)
    t = np.arange(int(round(pop.trial_s * rate_hz)) + 1) / rate_hz
    move = max(0.5, subject["movement_s"] + pop.movement_trial_sd * rng.standard_normal())
    target = m0[layout.TARGET:layout.TARGET + 2]
    hands = {h: _hand_path(t, m0[i:i + 2], target, move, subject["curvature"] + pop.curvature_trial_sd * rng.standard_normal())
             for h, i in metrics.HAND_INDEX.items()}
    trace = np.tile(m0, (t.size, 1))
    for h, i in metrics.HAND_INDEX.items():
        trace[:, i:i + 2] = hands[h]
    crossings = metrics.gate_crossings(t, trace)
    points = metrics.scene_points(m0[None, :])
    plan = _add_corrections(_schedule({g: crossings[g]["time_s"] for g in metrics.GATE_NAMES}, subject, pop, rng), subject, pop, rng)
    gaze, fixations = _gaze(t, plan, points, subject, pop, screen, rng)
    truth = {"fixations": fixations, "fixation_order": metrics.merge_consecutive(f["label"] for f in fixations),
             "gaze_lead_s": metrics.gaze_leads(fixations, crossings), "movement_s": move}
    noisy = gaze + pop.tracker_noise_deg / screen.degrees_per_scene_width() * rng.standard_normal(gaze.shape)
    noisy[_blinks(t, fixations, pop, rng)] = np.nan
    cols = {"t": t, "gaze_x": noisy[:, 0], "gaze_y": noisy[:, 1]}
    for h, side in (("hand1", "left"), ("hand2", "right")):
        xy = hands[h] + pop.hand_noise * rng.standard_normal(hands[h].shape)
        cols[f"{side}_x"], cols[f"{side}_y"] = xy[:, 0], xy[:, 1]
    return cols, truth


def synthesize(scenes: dict, subjects: int, trials: int, rate_hz: float = 500.0, seed: int = 0,
               population: Population | None = None, screen: Screen = EXAMPLE_SCREEN) -> tuple[pd.DataFrame, list[dict]]:
    """Synthetic recordings: `subjects` subjects (S1, S2, ...) x `trials` trials per scene.

    scenes: {name: initial mean (17,)} (config.scene(cfg).initial_mean()).  Returns the samples
    table (format.COLUMNS) and the truth of each trial, {subject, trial, scene, subject_style, ...}."""
    pop = population or Population()
    rng = np.random.default_rng(seed)
    frames, truths = [], []
    for s in range(subjects):
        style = _subject(pop, rng)
        for trial, (name, m0) in enumerate((n, m) for n, m in scenes.items() for _ in range(trials)):
            cols, truth = synthetic_trial(m0, style, pop, screen, rate_hz, rng)
            ids = {"subject": f"S{s + 1}", "trial": trial + 1, "scene": name}
            frames.append(pd.DataFrame({**ids, **cols}))
            truths.append({**ids, "subject_style": style, **truth})
    return pd.concat(frames, ignore_index=True)[list(COLUMNS)], truths


def with_leads(pop: Population, lead_s: dict) -> Population:
    """The population with other mean leads per gate."""
    return replace(pop, lead_s=dict(lead_s))
