"""Scenes generated at random, to check claims beyond the shipped configs.

A random scene keeps the experiment's layout (section 5, figure 1): hands at the bottom, the target
at the top, the gaze at the screen centre, two gates of two obstacles side by side, the left hand's
gate and the right hand's gate at different heights, each gate near (not necessarily on) its
hand's straight path to the target.  `random_scene` returns the `scene` section of a config; load
it through `config.load_config` (as a file or overrides), which validates it like any other.
"""
from __future__ import annotations

import numpy as np

# Ranges (scene widths) of the random scenes.
HAND_X = {"left": (0.15, 0.40), "right": (0.60, 0.85)}
TARGET_X, TARGET_Y = (0.40, 0.60), (0.85, 0.92)
GATE_Y = (0.30, 0.75)
MIN_GATE_DY = 0.15         # the two gates' heights differ by at least this, so one hand arrives first
GATE_OFFSET = 0.05         # a gate's midpoint lies within this of its hand's straight path
GATE_GAP = (0.035, 0.06)   # distance between a gate's two obstacle centres


def _r(x: float) -> float:
    return round(float(x), 4)


def random_scene(rng: np.random.Generator) -> dict:
    """The `scene` section of a config, drawn from the ranges above."""
    target = np.array([rng.uniform(*TARGET_X), rng.uniform(*TARGET_Y)])
    while True:
        y_left, y_right = rng.uniform(*GATE_Y, size=2)
        if abs(y_left - y_right) >= MIN_GATE_DY:
            break
    scene = {"target": [_r(target[0]), _r(target[1])], "gaze_start": [0.5, 0.5], "gates": {}}
    for side, y in (("left", y_left), ("right", y_right)):
        start = np.array([rng.uniform(*HAND_X[side]), 0.05])
        scene["hand1_start" if side == "left" else "hand2_start"] = [_r(start[0]), _r(start[1])]
        frac = (y - start[1]) / (target[1] - start[1])
        x_mid = start[0] + frac * (target[0] - start[0]) + rng.uniform(-GATE_OFFSET, GATE_OFFSET)
        half = 0.5 * rng.uniform(*GATE_GAP)
        scene["gates"][side] = [[_r(x_mid - half), _r(y)], [_r(x_mid + half), _r(y)]]
    return scene


def random_scenes(seed: int, count: int) -> list[dict]:
    """`count` scenes from one seeded generator (the same seed gives the same scenes)."""
    rng = np.random.default_rng(seed)
    return [random_scene(rng) for _ in range(count)]


def scene_overrides(scene: dict) -> list[str]:
    """The scene as `--set` overrides of `config.load_config`."""
    out = [f"scene.{k}={v}" for k, v in scene.items() if k != "gates"]
    return out + [f"scene.gates.{side}={pair}" for side, pair in scene["gates"].items()]
