"""Initial guesses for the solvers: hand paths through the gates and gaze schedules.

Local solvers inherit a plan's qualitative shape from their initial guess (docs/model.md: from a
still gaze they stay in the basin where the eye never moves), so guesses are built to carry the
candidate structures: hands on straight lines through their gates, and a gaze that jumps between
scene elements at given times.
"""
from __future__ import annotations

import numpy as np

from .model import layout
from .model.parameters import Scene

# Elements a gaze schedule can name: the gate whose hand reaches it first on the guess, the other
# gate, a gate by side, the target.
ORDER_TOKENS = ("first_gate", "second_gate", "left_gate", "right_gate", "target")


def gate_midpoints(scene: Scene) -> dict[str, np.ndarray]:
    ob = np.asarray(scene.obstacles, dtype=float)
    return {"left": ob[0:2].mean(axis=0), "right": ob[2:4].mean(axis=0)}


def polyline_positions(points: np.ndarray, n: int) -> np.ndarray:
    """n+1 positions moving at constant speed along a polyline, from its first to its last point."""
    points = np.asarray(points, dtype=float)
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(0.0, cum[-1], n + 1)
    return np.column_stack([np.interp(s, cum, points[:, c]) for c in range(points.shape[1])])


def hand_paths(scene: Scene, N: int) -> tuple[np.ndarray, np.ndarray]:
    """Each hand on straight lines from its start through its gate's midpoint to the target."""
    mid = gate_midpoints(scene)
    target = np.asarray(scene.target, dtype=float)
    h1 = polyline_positions([scene.hand1_start, mid["left"], target], N)
    h2 = polyline_positions([scene.hand2_start, mid["right"], target], N)
    return h1, h2


def gaze_path(scene: Scene, N: int, tau: float, schedule: list[tuple[float, tuple[float, float]]] = ()) -> np.ndarray:
    """Gaze positions (N+1, 2): still at the start point, jumping in one step to each schedule
    point at its time (seconds, sorted)."""
    g = np.tile(np.asarray(scene.gaze_start, dtype=float), (N + 1, 1))
    for t_jump, point in sorted(schedule, key=lambda e: e[0]):
        k = int(np.clip(round(t_jump / tau), 0, N - 1))
        g[k + 1:] = np.asarray(point, dtype=float)
    return g


def controls_from_paths(h1: np.ndarray, h2: np.ndarray, gaze: np.ndarray) -> np.ndarray:
    """Displacement controls (N, 6) that follow the given position paths exactly."""
    return np.column_stack([np.diff(h1, axis=0), np.diff(h2, axis=0), np.diff(gaze, axis=0)])


def plain_guess(scene: Scene, N: int, tau: float) -> np.ndarray:
    """Hands on straight lines through their gates, gaze still at its start."""
    h1, h2 = hand_paths(scene, N)
    return controls_from_paths(h1, h2, gaze_path(scene, N, tau))


def scheduled_guess(scene: Scene, N: int, tau: float, schedule) -> np.ndarray:
    """Hands on straight lines through their gates, gaze jumping along `schedule`."""
    h1, h2 = hand_paths(scene, N)
    return controls_from_paths(h1, h2, gaze_path(scene, N, tau, schedule))


assert layout.NU == 6  # controls are [hand1 dxy, hand2 dxy, gaze dxy]
