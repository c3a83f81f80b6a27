"""Analysis and figures of a solution: fixations, gaze-hand timing, plots, movie.

Depends on numpy, matplotlib (Agg canvas, no pyplot) and `eyehand_casadi.model.layout` only.
"""
from __future__ import annotations

from .animation import animate, frame_indices
from .fixations import (DEFAULT_MIN_DURATION, DEFAULT_VELOCITY_THRESHOLD, Fixation, Saccade,
                        detect_fixations, gaze_speed)
from .metrics import analyse
from .plots import plot_convergence, plot_plane, plot_time, plot_uncertainty

__all__ = [
    "DEFAULT_MIN_DURATION", "DEFAULT_VELOCITY_THRESHOLD", "Fixation", "Saccade", "analyse",
    "animate", "detect_fixations", "frame_indices", "gaze_speed", "plot_convergence",
    "plot_plane", "plot_time", "plot_uncertainty",
]
