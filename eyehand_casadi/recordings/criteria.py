"""The paper's three criteria (section 5), model against data, per subject and pooled.

Inputs are trial results of `events.analyse_trial` (the data's trials and the model's plan through
the same path), each with `subject`, `t`, `hands` added.  Criteria:

1. order and location of fixations: `order` -- the fraction of trials whose fixation order (the
   initial fixation dropped: subjects are told to fixate the centre first, and the model starts
   there) equals the model's, with its Wilson interval; `locations` -- per fixated element, the
   cluster of the data's fixations (centre, 2-SD ellipse) and the distance of its centre from the
   model's fixation, with a bootstrap interval;
2. hand trajectories: `hands` -- per hand, each path's x at equally spaced heights from the start
   to the target (its shape in the plane, whatever its speed; `at_heights`), the RMS distance
   between the data's mean path and the model's, against the data's own trial-to-trial SD (RMS over
   the heights of the trials' SD), with a bootstrap interval of the distance;
3. timing: `leads` -- per gate, the data's mean lead (gaze leaves the gate before its hand
   crosses) minus the model's, with a bootstrap interval.

Bootstrap intervals are percentile intervals of the two-stage bootstrap: subjects drawn with
replacement, then trials with replacement within each drawn subject (Davison and Hinkley 1997,
sec. 3.8), `recordings.bootstrap` resamples, seeded by the config's seed.
"""
from __future__ import annotations

import math

import numpy as np

from eyehand_casadi.analysis.metrics import GATE_NAMES, HANDS, merge_consecutive
from eyehand_casadi.analysis.trial_plots import cluster_ellipse
from eyehand_casadi.simulation.outcomes import wilson_interval

from .settings import RecordingSettings

ELEMENTS = ("right_gate", "left_gate", "target")


def task_order(order) -> list[str]:
    """A fixation order without the initial fixation (repeats merged again)."""
    return merge_consecutive(label for label in order if label != "start")


def two_stage_indices(subjects, rng: np.random.Generator, draws: int) -> list[np.ndarray]:
    """`draws` bootstrap index arrays: subjects with replacement, then trials within each."""
    subjects = np.asarray(subjects)
    groups = [np.flatnonzero(subjects == s) for s in dict.fromkeys(subjects.tolist())]
    out = []
    for _ in range(draws):
        chosen = rng.integers(len(groups), size=len(groups))
        out.append(np.concatenate([g[rng.integers(g.size, size=g.size)] for g in (groups[c] for c in chosen)]))
    return out


def percentile_interval(values, confidence: float) -> list[float]:
    v = np.asarray([x for x in values if np.all(np.isfinite(x))], dtype=float)
    if v.size == 0:
        return [math.nan, math.nan]
    a = 0.5 * (1 - confidence)
    return [float(np.quantile(v, a)), float(np.quantile(v, 1 - a))]


def _boot(stat, subjects, settings: RecordingSettings, rng) -> list[float]:
    return percentile_interval([stat(i) for i in two_stage_indices(subjects, rng, settings.bootstrap)],
                               settings.confidence)


def order_criterion(trials: list[dict], model: dict, confidence: float) -> dict:
    want = task_order(model["fixation_order"])
    hits = np.array([task_order(r["fixation_order"]) == want for r in trials])
    subjects = np.array([r["subject"] for r in trials])

    def entry(mask):
        k, n = int(hits[mask].sum()), int(mask.sum())
        return {"count": k, "n": n, "p": k / n if n else math.nan, "ci": list(wilson_interval(k, n, confidence))}

    freq = {}
    for r in trials:
        key = " > ".join(task_order(r["fixation_order"])) or "(none)"
        freq[key] = freq.get(key, 0) + 1
    return {"model_order": want, "pooled": entry(np.ones(len(trials), bool)),
            "per_subject": {s: entry(subjects == s) for s in dict.fromkeys(subjects.tolist())},
            "frequencies": dict(sorted(freq.items(), key=lambda kv: -kv[1]))}


def _label_means(trials, label) -> np.ndarray:
    """(trials, 2): each trial's mean fixation position on `label` (NaN without one)."""
    out = np.full((len(trials), 2), np.nan)
    for i, r in enumerate(trials):
        xy = [(f["x"], f["y"]) for f in r["fixations"] if f["label"] == label]
        if xy:
            out[i] = np.mean(xy, axis=0)
    return out


def _model_fixation(model, label):
    xy = [(f["x"], f["y"]) for f in model["fixations"] if f["label"] == label]
    return np.mean(xy, axis=0) if xy else None


def _centre(means: np.ndarray):
    return np.nanmean(means, axis=0).tolist() if np.isfinite(means).any() else None


def location_criterion(trials, model, settings, rng) -> dict:
    subjects = np.array([r["subject"] for r in trials])
    out = {}
    for label in ELEMENTS:
        points = np.array([(f["x"], f["y"]) for r in trials for f in r["fixations"] if f["label"] == label]).reshape(-1, 2)
        means, ref = _label_means(trials, label), _model_fixation(model, label)
        entry = {"fixations": int(points.shape[0]), "model": None if ref is None else ref.tolist()}
        if points.shape[0] >= 2:
            centre, w, h, angle = cluster_ellipse(points)
            entry.update(centre=centre.tolist(), ellipse_2sd={"width": w, "height": h, "angle_deg": angle})
        if ref is not None and np.isfinite(means).any():
            def dist(idx, means=means, ref=ref):
                m = means[idx]
                return float(np.linalg.norm(np.nanmean(m, axis=0) - ref)) if np.isfinite(m).any() else math.nan
            entry["distance"] = dist(np.arange(len(trials)))
            entry["distance_ci"] = _boot(dist, subjects, settings, rng)
            entry["per_subject"] = {s: dist(np.flatnonzero(subjects == s)) for s in dict.fromkeys(subjects.tolist())}
            entry["per_subject_centre"] = {s: _centre(means[subjects == s]) for s in dict.fromkeys(subjects.tolist())}
        out[label] = entry
    return out


def hand_paths(trials: list[dict], t_grid: np.ndarray, hand: str) -> np.ndarray:
    """(trials, len(t_grid), 2): each trial's hand interpolated onto the common times."""
    out = np.empty((len(trials), t_grid.size, 2))
    for i, r in enumerate(trials):
        xy = r["hands"][hand]
        for c in range(2):
            ok = np.isfinite(xy[:, c])
            out[i, :, c] = np.interp(t_grid, r["t"][ok], xy[ok, c])
    return out


PATH_POINTS = 101  # a hand path is compared at this many equally spaced heights


def at_heights(xy: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """(len(levels),) the path's x where it first reaches each height (NaN samples dropped).

    The task's hands move up from the bottom to the target, so height orders a path: comparing x at
    equal heights compares the paths' shapes in the plane whatever their speed (criterion 2), and a
    tracker's noise at rest cannot lengthen the path as it would an arc-length parametrisation.
    The running maximum of y makes the height monotone; levels beyond the path's reach take its
    last x."""
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    reach = np.maximum.accumulate(xy[:, 1])
    first = np.concatenate([[True], np.diff(reach) > 0])
    return np.interp(levels, reach[first], xy[first, 0])


def _levels(model: dict, hand: str) -> np.ndarray:
    y = model["hands"][hand][:, 1]
    return np.linspace(y[0], y.max(), PATH_POINTS)


def hand_criterion(trials, model, settings, rng) -> dict:
    subjects = np.array([r["subject"] for r in trials])
    out = {}
    for hand in HANDS:
        levels = _levels(model, hand)
        paths = np.stack([at_heights(r["hands"][hand], levels) for r in trials])
        ref = at_heights(model["hands"][hand], levels)

        def rms(idx, paths=paths, ref=ref):
            return float(np.sqrt(np.mean((paths[idx].mean(axis=0) - ref) ** 2)))

        def spread(idx, paths=paths):
            p = paths[idx]
            return float(np.sqrt(np.mean((p - p.mean(axis=0)) ** 2) * len(idx) / (len(idx) - 1))) if len(idx) > 1 else math.nan

        everyone = np.arange(len(trials))
        out[hand] = {"rms_distance": rms(everyone), "rms_distance_ci": _boot(rms, subjects, settings, rng),
                     "trial_sd": spread(everyone), "ratio": rms(everyone) / spread(everyone),
                     "per_subject": {s: {"rms_distance": rms(np.flatnonzero(subjects == s)),
                                         "trial_sd": spread(np.flatnonzero(subjects == s))}
                                     for s in dict.fromkeys(subjects.tolist())}}
    return out


def lead_criterion(trials, model, settings, rng) -> dict:
    out = {}
    for gate in GATE_NAMES:
        ref = model["gaze_lead_s"][gate]["lead_s"]
        rows = [(r["subject"], r["gaze_lead_s"][gate]["lead_s"]) for r in trials if r["gaze_lead_s"][gate]["lead_s"] is not None]
        subjects = np.array([s for s, _ in rows])
        leads = np.array([v for _, v in rows], dtype=float)
        entry = {"model_s": ref, "trials": int(leads.size), "data_mean_s": float(leads.mean()) if leads.size else None}
        if leads.size and ref is not None:
            entry["difference_s"] = float(leads.mean() - ref)
            entry["difference_ci_s"] = _boot(lambda idx: float(leads[idx].mean() - ref), subjects, settings, rng)
            entry["per_subject"] = {s: {"mean_s": float(leads[subjects == s].mean()), "trials": int((subjects == s).sum())}
                                    for s in dict.fromkeys(subjects.tolist())}
        out[gate] = entry
    return out


def criteria(trials: list[dict], model: dict, settings: RecordingSettings, seed: int) -> dict:
    """All three criteria of one scene (see the module docstring); the same seed, the same intervals."""
    rng = np.random.default_rng(seed)
    return {"order": order_criterion(trials, model, settings.confidence),
            "locations": location_criterion(trials, model, settings, rng),
            "hands": hand_criterion(trials, model, settings, rng),
            "leads": lead_criterion(trials, model, settings, rng)}
