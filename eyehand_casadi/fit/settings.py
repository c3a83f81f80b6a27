"""What eyehand-fit runs on, typed: the config's `fit` section and the keys fitted with their
bounds (FitSettings).  Made from a config in one place, eyehand_casadi.pipeline.settings
(fit_settings); the values live in the packaged YAML only (no defaults here).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FitSettings:
    """default.yaml's `fit` section says what each number means."""

    keys: tuple[str, ...]                       # the config keys fitted (--fit)
    bounds: tuple[tuple[float, float], ...]     # each key's (LO, HI)
    start: tuple[float, ...]                    # the config's values, clipped to the bounds
    grid: int                                   # points per parameter of the first stage's grid
    trials: int                                 # the model's statistics from its plan (0) or closed-loop trials
    statistics: tuple[str, ...]                 # the groups fitted (statistics.py)
    max_evaluations: int                        # of the Nelder-Mead refinement
    step: float                                 # the Jacobian's step, a fraction of each range
    gaze_noise_deg: float                       # the tracker's noise on the model's trials: gaze (degrees)
    hand_noise: float                           # and hands (scene widths)
    search: bool                                # every evaluation by the config's search and refinement (else warm-started)
    compile: bool                               # each evaluation's functions compiled (else CasADi's virtual machine)
    executor: str                               # local | dask
    workers: int
    scheduler: str | None
