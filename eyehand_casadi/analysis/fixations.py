"""Fixations and saccades of a gaze trace by velocity threshold (I-VT, Salvucci and Goldberg 2000).

Units are those of the model: positions in scene widths (the scene is about the unit square),
time in seconds, so speeds are in scene widths per second.

Sampling convention.  The trace has samples 0..N at times t[0..N]; interval i joins samples i and
i+1 and carries the step (control) u_i.  The gaze speed of interval i is
|gaze[i+1] - gaze[i]| / (t[i+1] - t[i]).  An interval is *fast* (a saccade interval) when its
speed is strictly above the threshold, otherwise *slow*.

* A fixation is a maximal run of samples i..j joined by slow intervals only, lasting
  t[j] - t[i] >= min_duration.  Its position is the mean of gaze[i..j]; it starts at t[i] and
  ends at t[j] (the time the next saccade starts, i.e. when the gaze leaves).
* Runs shorter than min_duration (e.g. the single samples between the steps of a 2-3 step
  saccade) are not fixations; the motion between two consecutive fixations is one saccade.
* A saccade is the stretch between two consecutive fixations (or before the first / after the
  last one) that contains fast intervals: it runs from the start of its first fast interval to
  the end of its last one; its amplitude is the net gaze displacement over that stretch.

Slow motion (smooth pursuit, drift) is below the threshold and therefore part of a fixation in
I-VT; `metrics.analyse` measures pursuit separately.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

# Default saccade threshold, scene widths per second.  Why 0.6:
# * the scene spans about 45 degrees of visual field in the experiment, so 0.6 scene widths/s is
#   about 27 deg/s, at the low end of the usual human I-VT thresholds (30-100 deg/s);
# * the model's own saccades: with the default latency_speed 0.3 scene widths/s (config `model`),
#   an eye moving at twice that speed or more loses a factor exp(-4) of its time since the last
#   saccade per step, i.e. it is blind as after a saccade.  Solutions make such saccades at
#   0.9 scene widths/s (a threshold of 1.0 took them for part of a fixation);
# * the hands cross the scene (about 0.8 scene widths) in 3 s, i.e. 0.3 scene widths/s, and pass
#   the gates at up to ~1.5 times that; smooth pursuit follows a hand, so it stays below 0.6 too;
# * a saccade between scene elements moves the gaze by at least about a fovea radius (0.035) in
#   one or a few steps of tau = 0.02-0.04 s: 0.035 / 0.04 = 0.9 scene widths/s or more.
DEFAULT_VELOCITY_THRESHOLD = 0.6
# Default minimum fixation duration, seconds.  Why 0.05: longer than two steps at tau = 0.02 s, so
# a saccade interrupted by a slow step or two is still one saccade, and shorter than the model's
# post-saccadic delay (mu = 0.15 s), so short (e.g. corrective) fixations are still reported.
DEFAULT_MIN_DURATION = 0.05


@dataclass(frozen=True)
class _Interval:
    """Samples start_index..end_index (inclusive) of a trace, from start_s to end_s."""

    start_index: int
    end_index: int
    start_s: float
    end_s: float

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Fixation(_Interval):
    """A fixation: samples start_index..end_index (inclusive) of the trace, where the gaze rests at (x, y)."""

    duration_s: float
    x: float
    y: float


@dataclass(frozen=True)
class Saccade(_Interval):
    """A saccade: from sample start_index to sample end_index (inclusive)."""

    amplitude: float
    peak_speed: float


def gaze_speed(t, gaze) -> np.ndarray:
    """Speed of each of the N intervals of a trace: |gaze[i+1] - gaze[i]| / (t[i+1] - t[i])."""
    t = np.asarray(t, dtype=float).reshape(-1)
    gaze = np.asarray(gaze, dtype=float)
    if gaze.ndim != 2 or gaze.shape[1] != 2 or gaze.shape[0] != t.size:
        raise ValueError(f"gaze must be ({t.size}, 2), got {gaze.shape}")
    dt = np.diff(t)
    if np.any(dt <= 0):
        raise ValueError("t must be strictly increasing")
    return np.linalg.norm(np.diff(gaze, axis=0), axis=1) / dt


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) half-open index ranges of the maximal runs of True in a 1-d bool array."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist()))


def detect_fixations(
    t,
    gaze,
    velocity_threshold: float = DEFAULT_VELOCITY_THRESHOLD,
    min_duration: float = DEFAULT_MIN_DURATION,
) -> tuple[list[Fixation], list[Saccade]]:
    """Fixations and saccades of a gaze trace by velocity threshold (see the module docstring).

    t: (N+1,) strictly increasing times in seconds; gaze: (N+1, 2) positions in scene widths.
    velocity_threshold: saccade speed threshold in scene widths/s (default 0.6, about 27 deg/s for
    the experiment's 45-degree scene; twice the model's default latency speed, above hand and
    pursuit speeds, below a one-step saccade of a fovea radius); min_duration: shortest fixation in s (default 0.05 s).
    Returns (fixations, saccades), both in time order.
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    gaze = np.asarray(gaze, dtype=float)
    speed = gaze_speed(t, gaze)
    fast = speed > velocity_threshold
    n = t.size

    # Runs of samples joined by slow intervals: sample i is "joined to i+1" when interval i is slow.
    # Each maximal run of slow intervals [a, b) covers samples a..b; isolated samples (fast on both
    # sides) are runs of length zero and never reach min_duration > 0.
    fixations: list[Fixation] = []
    for a, b in _runs(~fast):
        i, j = a, b  # samples a..b (interval b-1 joins sample b-1 to b)
        if t[j] - t[i] >= min_duration:
            pos = gaze[i : j + 1].mean(axis=0)
            fixations.append(Fixation(i, j, float(t[i]), float(t[j]), float(t[j] - t[i]),
                                      float(pos[0]), float(pos[1])))
    if min_duration <= 0:  # isolated samples count as (zero-length) fixations too
        covered = np.zeros(n, dtype=bool)
        for f in fixations:
            covered[f.start_index : f.end_index + 1] = True
        for i in np.flatnonzero(~covered):
            fixations.append(Fixation(int(i), int(i), float(t[i]), float(t[i]), 0.0,
                                      float(gaze[i, 0]), float(gaze[i, 1])))
        fixations.sort(key=lambda f: f.start_index)

    # Saccades: the fast intervals in each gap between consecutive fixations (and at the ends).
    bounds = [0] + [x for f in fixations for x in (f.start_index, f.end_index)] + [n - 1]
    saccades: list[Saccade] = []
    for lo, hi in zip(bounds[0::2], bounds[1::2]):  # gap covers samples lo..hi, intervals lo..hi-1
        idx = np.flatnonzero(fast[lo:hi]) + lo
        if idx.size == 0:
            continue
        s, e = int(idx[0]), int(idx[-1]) + 1
        saccades.append(Saccade(s, e, float(t[s]), float(t[e]),
                                float(np.linalg.norm(gaze[e] - gaze[s])),
                                float(speed[idx].max())))
    return fixations, saccades
