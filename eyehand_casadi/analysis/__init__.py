"""Analysis and figures of a solution: fixations, gaze-hand timing, plots, movie.

Depends on numpy, matplotlib (Agg canvas, no pyplot) and `eyehand_casadi.model.layout` only.
The plots and the movie are imported on first use (PEP 562): a process that only measures a
solution (`analyse`, e.g. a sweep's worker) does not pay matplotlib's import (~0.3 s).
"""
from __future__ import annotations

import importlib

from .fixations import (DEFAULT_MIN_DURATION, DEFAULT_VELOCITY_THRESHOLD, Fixation, Saccade,
                        detect_fixations, gaze_speed)
from .metrics import analyse

_LAZY = {"animate": "animation", "frame_indices": "animation", "plot_convergence": "plots",
         "plot_plane": "plots", "plot_time": "plots", "plot_uncertainty": "plots"}

__all__ = [
    "DEFAULT_MIN_DURATION", "DEFAULT_VELOCITY_THRESHOLD", "Fixation", "Saccade", "analyse",
    "animate", "detect_fixations", "frame_indices", "gaze_speed", "plot_convergence",
    "plot_plane", "plot_time", "plot_uncertainty",
]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
