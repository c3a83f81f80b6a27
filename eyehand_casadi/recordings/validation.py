"""Checks of the comparison on synthetic data with a known truth (tests and scripts/data_coverage.py).

`lead_interval_coverage` draws synthetic data sets whose population mean lead differs from the
model's by a known amount, runs each through the data path (events.analyse_trial) and the lead
criterion (criteria.lead_criterion), and counts how often the interval covers the true difference.
"""
from __future__ import annotations

import numpy as np

from eyehand_casadi.analysis.metrics import GATE_NAMES

from .criteria import lead_criterion
from .events import analyse_trial
from .settings import RecordingSettings
from .synthetic import EXAMPLE_SCREEN, Population, _subject, synthetic_trial, with_leads


def synthetic_results(initial_mean, pop: Population, subjects: int, trials: int, rate_hz: float, settings: RecordingSettings,
                      rng: np.random.Generator) -> list[dict]:
    """Trial results (events.analyse_trial plus subject) of one synthetic data set."""
    out = []
    for s in range(subjects):
        style = _subject(pop, rng)
        for _ in range(trials):
            cols, _ = synthetic_trial(initial_mean, style, pop, EXAMPLE_SCREEN, rate_hz, rng)
            gaze = np.stack([cols["gaze_x"], cols["gaze_y"]], axis=1)
            hands = {"hand1": np.stack([cols["left_x"], cols["left_y"]], axis=1),
                     "hand2": np.stack([cols["right_x"], cols["right_y"]], axis=1)}
            out.append({"subject": f"S{s + 1}", **analyse_trial(cols["t"], gaze, hands, initial_mean, EXAMPLE_SCREEN,
                                                                 rate_hz, settings)})
    return out


def lead_interval_coverage(initial_mean, model: dict, difference_s: dict, sets: int, subjects: int, trials: int,
                           rate_hz: float, settings: RecordingSettings, seed: int) -> dict:
    """Per gate: how many of `sets` data sets' lead-difference intervals cover the true difference.

    model: a trial result of the model (its gaze_lead_s); difference_s: {gate: the population's
    mean lead minus the model's}, the truth the intervals should cover."""
    ref = {g: model["gaze_lead_s"][g]["lead_s"] for g in GATE_NAMES}
    # no swapped gate order: a swapped trial's lead is not the scripted one, and the truth would move
    pop = with_leads(Population(swap_probability=0.0), {g: ref[g] + difference_s[g] for g in GATE_NAMES})
    rng = np.random.default_rng(seed)
    covered = {g: 0 for g in GATE_NAMES}
    estimates = {g: [] for g in GATE_NAMES}
    for _ in range(sets):
        crit = lead_criterion(synthetic_results(initial_mean, pop, subjects, trials, rate_hz, settings, rng), model, settings, rng)
        for g in GATE_NAMES:
            lo, hi = crit[g]["difference_ci_s"]
            covered[g] += int(lo <= difference_s[g] <= hi)
            estimates[g].append(crit[g]["difference_s"])
    return {"sets": sets, "covered": covered,
            "mean_estimate_s": {g: float(np.mean(v)) for g, v in estimates.items()},
            "sd_estimate_s": {g: float(np.std(v, ddof=1)) for g, v in estimates.items()}}

