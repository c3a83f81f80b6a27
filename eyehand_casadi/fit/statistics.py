"""The fit's statistics: the three criteria's quantities of a set of trials, as one vector.

Every trial, the data's and the model's, has gone through the same event analysis
(recordings/events.py, via recordings/compare.trial_result and model_result); this module reads
the quantities the criteria report (recordings/criteria.py) from those results, per trial:

- criterion 1, order: 1 if the trial's task order (criteria.task_order) is the reference order
  (the data's most frequent one), else 0 -- the mean is the order's frequency;
- criterion 1, location: the trial's mean fixation position on each element (x, y), as
  criteria._label_means;
- criterion 2, hand paths: each hand's x where it first reaches three heights, a quarter, half and
  three quarters of the way from its start to the target (criteria.at_heights);
- criterion 3, timing: each gate's lead (gaze leaves the gate before its hand crosses).

The statistic is the vector of the means over trials (NaN entries skipped); its covariance comes
from the recordings' two-stage bootstrap over subjects and trials (criteria.two_stage_indices).
"""
from __future__ import annotations

import numpy as np

from eyehand_casadi.analysis.metrics import GATE_NAMES, HANDS
from eyehand_casadi.recordings.criteria import ELEMENTS, _label_means, at_heights, task_order, two_stage_indices

HEIGHT_FRACTIONS = (0.25, 0.5, 0.75)  # criterion 2: where on its way up each hand's x is read


def names() -> list[str]:
    out = ["order"]
    out += [f"{e}.{c}" for e in ELEMENTS for c in ("x", "y")]
    out += [f"{h}.x@{f:g}" for h in HANDS for f in HEIGHT_FRACTIONS]
    out += [f"lead.{g}" for g in GATE_NAMES]
    return out


def levels(initial_mean: np.ndarray, hand: str) -> np.ndarray:
    """The heights of criterion 2 for a hand: fractions of the way from its start to the target."""
    from eyehand_casadi.analysis.metrics import HAND_INDEX
    from eyehand_casadi.model import layout

    y0, y1 = initial_mean[HAND_INDEX[hand] + 1], initial_mean[layout.TARGET + 1]
    return y0 + np.asarray(HEIGHT_FRACTIONS) * (y1 - y0)


def trial_matrix(results: list[dict], reference_order: list[str], initial_mean: np.ndarray) -> np.ndarray:
    """(trials, len(names())): each trial's quantities (see the module docstring), NaN where a
    trial has none (no fixation on an element, a gate its gaze never left)."""
    cols = [np.array([float(task_order(r["fixation_order"]) == reference_order) for r in results])]
    for e in ELEMENTS:
        m = _label_means(results, e)
        cols += [m[:, 0], m[:, 1]]
    for h in HANDS:
        lv = levels(initial_mean, h)
        paths = np.stack([at_heights(r["hands"][h], lv) for r in results])
        cols += [paths[:, k] for k in range(lv.size)]
    for g in GATE_NAMES:
        cols.append(np.array([np.nan if r["gaze_lead_s"][g]["lead_s"] is None else r["gaze_lead_s"][g]["lead_s"]
                              for r in results], dtype=float))
    return np.stack(cols, axis=1)


def reference_order(results: list[dict]) -> list[str]:
    """The data's most frequent task order (ties: the first seen)."""
    counts: dict[tuple, int] = {}
    for r in results:
        key = tuple(task_order(r["fixation_order"]))
        counts[key] = counts.get(key, 0) + 1
    return list(max(counts, key=counts.get)) if counts else []


def column_means(rows: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.array([np.nanmean(c) if np.isfinite(c).any() else np.nan for c in rows.T])


def data_statistics(rows: np.ndarray, subjects, draws: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(means, covariance of the means): the covariance over `draws` two-stage bootstrap resamples
    (subjects, then trials within each; recordings.criteria.two_stage_indices), seeded."""
    rng = np.random.default_rng(seed)
    boots = np.stack([column_means(rows[idx]) for idx in two_stage_indices(subjects, rng, draws)])
    ok = np.all(np.isfinite(boots), axis=1)
    return column_means(rows), np.cov(boots[ok], rowvar=False)
