"""What the data path runs on, typed: the config's `recordings` section (RecordingSettings) and a
scene config as the data path reads it (SceneSettings).  Both are made from a config in one
place, eyehand_casadi.pipeline.settings (recording_settings, scene_settings); their values live
in the packaged YAML only (no defaults here).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eyehand_casadi.model.parameters import Scene


@dataclass(frozen=True)
class RecordingSettings:
    """The event analysis (events.py), the check (check.py) and the intervals (criteria.py):
    default.yaml's `recordings` section says what each number means."""

    detection: str                    # ivt | idt (pymovements)
    velocity_threshold_deg_s: float   # ivt
    dispersion_threshold_deg: float   # idt
    min_fixation_s: float
    velocity_method: str              # pymovements pos2vel
    rate_tolerance: float             # check: a fraction of a sampling period
    scene_margin: float               # check: scene widths outside the unit square
    bootstrap: int                    # resamples of the two-stage bootstrap
    confidence: float                 # of every interval


@dataclass(frozen=True)
class SceneSettings:
    """A scene config (a data set's scene, a run's config.yaml) as the data path needs it: the
    model's Scene, the obstacles' half size (the figure) and the horizon's N (a run's arrays)."""

    scene: Scene
    obstacle_size: float
    N: int

    def initial_mean(self) -> np.ndarray:
        return self.scene.initial_mean()
