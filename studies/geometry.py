"""What the studies read off a scene's config and a plan: the expected fixation order from the
geometry alone (paper section 5), the gates' half widths, how far each gate's fixations lie from
its midpoint, and the hands' path length."""
from __future__ import annotations

import math

import numpy as np

from eyehand_casadi.analysis.metrics import path_length
from eyehand_casadi.guesses import gate_midpoints, hand_paths
from eyehand_casadi.model import layout
from eyehand_casadi.pipeline.settings import scene


def expected_order(cfg: dict) -> list[str]:
    """The gate whose hand reaches it first on the straight-line guess, the other gate, the target."""
    sc = scene(cfg)
    h1, h2 = hand_paths(sc, cfg["horizon"]["N"])
    mid = gate_midpoints(sc)
    reach = {gate: int(np.argmax(path[:, 1] >= mid[gate][1])) for gate, path in (("left", h1), ("right", h2))}
    first, second = sorted(reach, key=reach.get)
    return [f"{first}_gate", f"{second}_gate", "target"]


def gate_half_widths(cfg: dict) -> dict[str, float]:
    out = {}
    for gate in ("left", "right"):
        (x1, y1), (x2, y2) = cfg["scene"]["gates"][gate]
        out[gate] = 0.5 * math.hypot(x2 - x1, y2 - y1)
    return out


def gate_fixation_distances(summary: dict) -> dict[str, float | None]:
    """Per gate: the largest distance of a fixation labelled with that gate from its midpoint."""
    out = {}
    for gate in ("left", "right"):
        ds = [f["distance"] for f in summary["fixations"] if f["label"] == f"{gate}_gate"]
        out[gate] = max(ds) if ds else None
    return out


def hand_path_length(arrays: dict) -> float:
    """Mean path length of the two hands."""
    return float(np.mean([path_length(arrays["mean"], i) for i in (layout.HAND1, layout.HAND2)]))
