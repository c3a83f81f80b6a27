"""Initial guesses for the solvers: hand routes past the gates and gaze schedules.

Local solvers inherit a plan's qualitative shape from their initial guess (docs/model.md: from a
still gaze they stay in the basin where the eye never moves; a hand that starts around a gate
stays around it), so guesses are built to carry the candidate structures: each hand on straight
segments along a route (through its gate, straight to the target, or around the gate on either
side), and a gaze that moves between scene elements at given times.
"""
from __future__ import annotations

import numpy as np

from .model import layout
from .model.parameters import Scene

# Elements a gaze schedule can name: the gate whose hand reaches it first on the guess, the other
# gate, a gate by side, the target.
ORDER_TOKENS = ("first_gate", "second_gate", "left_gate", "right_gate", "target")
# How a hand's guess passes its gate: between the obstacles (through the midpoint), on the straight
# line from its start to the target, or around the gate, left or right of both obstacles.
HAND_ROUTES = ("through", "straight", "left", "right")
# Distance (scene widths) beyond the outer obstacle at which a route around a gate passes.
AROUND_MARGIN = 0.05


def gate_obstacles(scene: Scene) -> dict[str, np.ndarray]:
    """The two obstacle centres (2, 2) of each gate, by gate name."""
    ob = np.asarray(scene.obstacles, dtype=float)
    return {"left": ob[0:2], "right": ob[2:4]}


def gate_midpoints(scene: Scene) -> dict[str, np.ndarray]:
    return {g: pair.mean(axis=0) for g, pair in gate_obstacles(scene).items()}


def polyline_positions(points: np.ndarray, n: int) -> np.ndarray:
    """n+1 positions moving at constant speed along a polyline, from its first to its last point."""
    points = np.asarray(points, dtype=float)
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(0.0, cum[-1], n + 1)
    return np.column_stack([np.interp(s, cum, points[:, c]) for c in range(points.shape[1])])


def route_waypoint(scene: Scene, gate: str, route: str) -> np.ndarray | None:
    """The point a hand's guess passes at its gate's level, or None for the straight route."""
    pair = gate_obstacles(scene)[gate]
    if route == "through":
        return pair.mean(axis=0)
    if route == "straight":
        return None
    xs = pair[:, 0]
    x = xs.min() - AROUND_MARGIN if route == "left" else xs.max() + AROUND_MARGIN
    return np.array([x, pair[:, 1].mean()])


def hand_paths(scene: Scene, N: int, routes: tuple[str, str] = ("through", "through")) -> tuple[np.ndarray, np.ndarray]:
    """Each hand (left: left gate, right: right gate) on straight segments from its start, past its
    gate along its route, to the target, at constant speed."""
    target = np.asarray(scene.target, dtype=float)
    paths = []
    for start, gate, route in ((scene.hand1_start, "left", routes[0]), (scene.hand2_start, "right", routes[1])):
        via = route_waypoint(scene, gate, route)
        pts = [start, target] if via is None else [start, via, target]
        paths.append(polyline_positions(pts, N))
    return paths[0], paths[1]


def minimum_jerk(s: np.ndarray) -> np.ndarray:
    """10 s^3 - 15 s^4 + 6 s^5 on [0, 1]: the smooth 0 -> 1 profile of a point-to-point movement."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def gaze_path(scene: Scene, N: int, tau: float, schedule=(), saccade_s: float = 0.0) -> np.ndarray:
    """Gaze positions (N+1, 2): still at the start point, moving to each schedule point from its
    time on (seconds), along a minimum-jerk profile lasting saccade_s (at least one step), so that
    a guess describes the same movement whatever tau is."""
    t = np.arange(N + 1) * tau
    g = np.tile(np.asarray(scene.gaze_start, dtype=float), (N + 1, 1))
    steps = max(1, int(round(saccade_s / tau)))
    for t_jump, point in sorted(schedule, key=lambda e: e[0]):
        k = int(np.clip(round(t_jump / tau), 0, N - 1))
        frac = minimum_jerk((t - k * tau) / (steps * tau))[:, None]
        g = g + frac * (np.asarray(point, dtype=float) - g[k])[None, :] * (t >= k * tau)[:, None]
    return g


def controls_from_paths(h1: np.ndarray, h2: np.ndarray, gaze: np.ndarray) -> np.ndarray:
    """Displacement controls (N, 6) that follow the given position paths exactly."""
    return np.column_stack([np.diff(h1, axis=0), np.diff(h2, axis=0), np.diff(gaze, axis=0)])


def initial_guess(scene: Scene, N: int, tau: float, schedule=(), routes: tuple[str, str] = ("through", "through"),
                  saccade_s: float = 0.0) -> np.ndarray:
    """Controls (N, 6): hands along `routes`, gaze along `schedule` [(time s, point), ...]."""
    h1, h2 = hand_paths(scene, N, routes)
    return controls_from_paths(h1, h2, gaze_path(scene, N, tau, schedule, saccade_s))


def plain_guess(scene: Scene, N: int, tau: float) -> np.ndarray:
    """Hands on straight lines through their gates, gaze still at its start."""
    return initial_guess(scene, N, tau)


assert layout.NU == 6  # controls are [hand1 dxy, hand2 dxy, gaze dxy]
