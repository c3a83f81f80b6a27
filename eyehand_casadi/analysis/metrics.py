"""Numbers that describe a solution: fixation order, gaze-hand timing, gates, errors, tunnelling.

`analyse(solution)` takes a solution dict (the package's output contract, as loaded from
`solution.npz`): `t` (N+1,) s, `mean` (N+1, 17) in `layout.STATE_NAMES` order, `variance`
(N+1, 14) in `layout.VARIANCE_NAMES` order, `controls` (N, 6); optional `fovea_radius`.
It returns a JSON-friendly dict (plain float, int, bool, str, list, dict, None).

Scene points (from the mean at t = 0): `left_gate` / `right_gate` = midpoint of the gate's two
obstacles (gate = layout.GATES), `target`, `start` = the gaze at t = 0.
"""
from __future__ import annotations

import math

import numpy as np

from eyehand_casadi.model import layout

from .fixations import DEFAULT_MIN_DURATION, DEFAULT_VELOCITY_THRESHOLD, detect_fixations

DEFAULT_FOVEA_RADIUS = 0.035  # eta of eq. 6, scene widths
HANDS = ("hand1", "hand2")
HAND_INDEX = {"hand1": layout.HAND1, "hand2": layout.HAND2}
OBSTACLE_NAMES = tuple(f"obstacle{i + 1}" for i in range(len(layout.OBSTACLES)))
# label of a fixation -> its scene point; the order is the tie-break order.
LABELS = ("left_gate", "right_gate", "target", "start")
GATE_NAMES = tuple(g[0] for g in layout.GATES)  # ("left", "right")
HAND_OF_GATE = {name: HANDS[(layout.HAND1, layout.HAND2).index(h)] for name, h, _ in layout.GATES}


def _xy(mean: np.ndarray, i: int) -> np.ndarray:
    """(N+1, 2) trajectory of the planar element whose x is state index i."""
    return mean[:, i : i + 2]


def path_length(mean: np.ndarray, i: int) -> float:
    """The length of the path of the planar element whose x is state index i (scene widths)."""
    return float(np.linalg.norm(np.diff(_xy(np.asarray(mean), i), axis=0), axis=1).sum())


def _num(x) -> float | None:
    """A plain float, or None for None/NaN."""
    if x is None:
        return None
    x = float(x)
    return None if math.isnan(x) else x


def as_arrays(solution) -> dict:
    """t, mean, variance, controls of a solution dict (or npz) as float arrays, with checks."""
    t = np.asarray(solution["t"], dtype=float).reshape(-1)
    mean = np.asarray(solution["mean"], dtype=float)
    if mean.shape != (t.size, layout.NX_MEAN):
        raise ValueError(f"mean must be ({t.size}, {layout.NX_MEAN}), got {mean.shape}")
    out = {"t": t, "mean": mean}
    if "variance" in solution and solution["variance"] is not None:
        var = np.asarray(solution["variance"], dtype=float)
        if var.shape != (t.size, layout.N_UNCERTAIN):
            raise ValueError(f"variance must be ({t.size}, {layout.N_UNCERTAIN}), got {var.shape}")
        out["variance"] = var
    if "controls" in solution and solution["controls"] is not None:
        out["controls"] = np.asarray(solution["controls"], dtype=float)
    return out


def scene_points(mean: np.ndarray) -> dict[str, np.ndarray]:
    """The labelled scene points from the mean at t = 0 (see the module docstring)."""
    m0 = mean[0]
    pts = {}
    for name, _, (ia, ib) in layout.GATES:
        pts[f"{name}_gate"] = 0.5 * (m0[ia : ia + 2] + m0[ib : ib + 2])
    pts["target"] = m0[layout.TARGET : layout.TARGET + 2].copy()
    pts["start"] = m0[layout.GAZE : layout.GAZE + 2].copy()
    return {k: pts[k] for k in LABELS}


def gate_widths(mean: np.ndarray) -> dict[str, float]:
    """Distance between the two obstacles of each gate, at t = 0."""
    m0 = mean[0]
    return {name: float(np.linalg.norm(m0[ia : ia + 2] - m0[ib : ib + 2]))
            for name, _, (ia, ib) in layout.GATES}


def label_point(p, points: dict[str, np.ndarray]) -> tuple[str, float]:
    """Nearest scene point to p: (label, distance). Ties go to the earlier label in LABELS."""
    best, dist = None, math.inf
    for name, q in points.items():
        d = float(np.linalg.norm(np.asarray(p, dtype=float) - q))
        if d < dist:
            best, dist = name, d
    return best, dist


def merge_consecutive(labels) -> list[str]:
    """Labels with runs of equal consecutive labels merged into one."""
    out: list[str] = []
    for lab in labels:
        if not out or out[-1] != lab:
            out.append(lab)
    return out


def first_crossing(t: np.ndarray, y: np.ndarray, level: float, x: np.ndarray | None = None):
    """First time y(t) reaches `level` (either direction), linearly interpolated.

    Returns (time, index i of the interval [t_i, t_i+1], x interpolated at that time) or
    (None, None, None) when y never reaches the level.  y[0] == level counts as a crossing at t[0].
    """
    s = np.asarray(y, dtype=float) - level
    if s[0] == 0.0:
        return float(t[0]), 0, (None if x is None else float(x[0]))
    hit = np.flatnonzero(np.sign(s[1:]) != np.sign(s[:-1]))
    if hit.size == 0:
        return None, None, None
    i = int(hit[0])
    frac = s[i] / (s[i] - s[i + 1])  # in (0, 1]
    tc = t[i] + frac * (t[i + 1] - t[i])
    xc = None if x is None else float(x[i] + frac * (x[i + 1] - x[i]))
    return float(tc), i, xc


def gate_crossings(t: np.ndarray, mean: np.ndarray) -> dict:
    """Per gate: when its hand first crosses the obstacles' mean y, and whether it passes between.

    The level is the mean of the two obstacles' y at t = 0; `passed` is True when the hand's x at
    that (interpolated) crossing lies strictly between the two obstacles' x.  No crossing: time
    None and passed False.
    """
    out = {}
    for name, ih, (ia, ib) in layout.GATES:
        ya, yb = mean[0, ia + 1], mean[0, ib + 1]
        xa, xb = mean[0, ia], mean[0, ib]
        level = 0.5 * (ya + yb)
        tc, i, xc = first_crossing(t, mean[:, ih + 1], level, mean[:, ih])
        passed = bool(tc is not None and min(xa, xb) < xc < max(xa, xb))
        out[name] = {"hand": HAND_OF_GATE[name], "time_s": tc, "index": i, "x": xc,
                     "level_y": float(level), "passed": passed}
    return out


def gaze_leads(fixations: list[dict], crossings: dict) -> dict:
    """gaze_lead_s: per gate {gaze_leaves_s, hand_passes_s, lead_s}.

    hand_passes_s: the gate's hand first crosses the obstacles' mean y (`gate_crossings`).
    gaze_leaves_s: end of the last fixation labelled with this gate that starts before the hand
    passes (all such fixations if the hand never crosses); None if the gate is never fixated.
    lead_s = hand_passes_s - gaze_leaves_s: positive when the gaze leaves the gate before the hand
    gets there (the paper reports about +0.2 s), negative when the gaze stays on the gate until the
    hand has passed; None if either time is None.
    """
    out = {}
    for name in GATE_NAMES:
        tp = crossings[name]["time_s"]
        cands = [f for f in fixations if f["label"] == f"{name}_gate"
                 and (tp is None or f["start_s"] <= tp)]
        leaves = cands[-1]["end_s"] if cands else None
        lead = tp - leaves if (tp is not None and leaves is not None) else None
        out[name] = {"gaze_leaves_s": _num(leaves), "hand_passes_s": _num(tp), "lead_s": _num(lead)}
    return out


def min_obstacle_distance(t: np.ndarray, mean: np.ndarray) -> dict:
    """Smallest distance between a hand mean and an obstacle mean over all samples and pairs."""
    best = None
    for hname in HANDS:
        h = _xy(mean, HAND_INDEX[hname])
        for oname, io in zip(OBSTACLE_NAMES, layout.OBSTACLES):
            d = np.linalg.norm(h - _xy(mean, io), axis=1)
            k = int(np.argmin(d))
            if best is None or d[k] < best["value"]:
                best = {"value": float(d[k]), "hand": hname, "obstacle": oname,
                        "time_s": float(t[k]), "index": k}
    return best


def max_hand_step(mean: np.ndarray, gate_width: float | None = None,
                  flag_ratio: float = 0.5) -> dict:
    """Largest per-step displacement of a hand mean, compared with the gate width.

    The obstacle cost is evaluated at the time steps only, so a hand whose step is a sizeable
    fraction of the gap it must pass can jump through (or across) an obstacle unseen.  gate_width
    defaults to the narrower gate (distance between its two obstacles at t = 0).  `tunnelling` is
    True when ratio = value / gate_width >= flag_ratio (default 0.5: the samples on both sides of
    the gate line may then both lie a quarter gate width or more away from it).
    """
    widths = gate_widths(mean)
    gw = float(min(widths.values()) if gate_width is None else gate_width)
    best = {"value": 0.0, "hand": HANDS[0], "index": 0}
    for hname in HANDS:
        steps = np.linalg.norm(np.diff(_xy(mean, HAND_INDEX[hname]), axis=0), axis=1)
        if steps.size:
            k = int(np.argmax(steps))
            if steps[k] > best["value"]:
                best = {"value": float(steps[k]), "hand": hname, "index": k}
    ratio = best["value"] / gw if gw > 0 else math.inf
    return {**best, "gate_width": gw, "ratio": float(ratio), "flag_ratio": float(flag_ratio),
            "tunnelling": bool(ratio >= flag_ratio)}


def pursuit(t: np.ndarray, mean: np.ndarray, velocity_threshold: float, radius: float,
            speed_floor: float = 0.05, min_cos: float = math.cos(math.radians(45.0))) -> dict:
    """Fraction of the trial's time in smooth pursuit of a hand.

    An interval [t_i, t_i+1] is pursuit of a hand when all hold:
    * the gaze speed is in [speed_floor, velocity_threshold] (moving, but not a saccade; the
      default floor 0.05 scene widths/s is a sixth of the typical hand speed and above the drift of
      a fixation);
    * the gaze is within `radius` of that hand at both ends of the interval;
    * the cosine between the gaze and hand displacements is at least min_cos (default 45 deg).
    Time-weighted; an interval pursuing both hands counts once in the total.
    """
    dt = np.diff(t)
    T = float(t[-1] - t[0])
    g = _xy(mean, layout.GAZE)
    dg = np.diff(g, axis=0)
    vg = np.linalg.norm(dg, axis=1) / dt
    moving = (vg >= speed_floor) & (vg <= velocity_threshold)
    any_hand = np.zeros(dt.size, dtype=bool)
    by_hand = {}
    for hname in HANDS:
        h = _xy(mean, HAND_INDEX[hname])
        dh = np.diff(h, axis=0)
        near = np.linalg.norm(g - h, axis=1) <= radius
        near = near[:-1] & near[1:]
        denom = np.linalg.norm(dg, axis=1) * np.linalg.norm(dh, axis=1)
        safe = np.where(denom > 0, denom, 1.0)
        cos = np.where(denom > 0, np.sum(dg * dh, axis=1) / safe, -1.0)
        mask = moving & near & (cos >= min_cos)
        any_hand |= mask
        by_hand[hname] = float(dt[mask].sum() / T) if T > 0 else 0.0
    frac = float(dt[any_hand].sum() / T) if T > 0 else 0.0
    return {"fraction": frac, "by_hand": by_hand, "radius": float(radius),
            "speed_floor": float(speed_floor), "min_cos": float(min_cos)}


def hand_speed_between_obstacles(t: np.ndarray, mean: np.ndarray, crossings: dict,
                                 window_s: float = 0.2) -> dict:
    """Per gate: the hand's mean speed around its crossing vs its mean speed over the trial.

    window_mean_speed: path length of the gate's hand over the intervals whose midpoint lies within
    window_s / 2 of the crossing time, divided by their total duration (None without a crossing).
    overall_mean_speed: path length over the whole trial / its duration.  ratio = window / overall
    (the paper: a large obstacle weight makes the hands speed up between the obstacles).
    """
    dt = np.diff(t)
    mid = 0.5 * (t[1:] + t[:-1])
    out = {}
    for name in GATE_NAMES:
        hname = HAND_OF_GATE[name]
        steps = np.linalg.norm(np.diff(_xy(mean, HAND_INDEX[hname]), axis=0), axis=1)
        overall = float(steps.sum() / dt.sum())
        tc = crossings[name]["time_s"]
        win = None
        if tc is not None:
            sel = np.abs(mid - tc) <= 0.5 * window_s + 1e-12
            if not sel.any():  # window narrower than a step: the interval holding the crossing
                sel = np.zeros(dt.size, dtype=bool)
                sel[crossings[name]["index"]] = True
            win = float(steps[sel].sum() / dt[sel].sum())
        ratio = win / overall if (win is not None and overall > 0) else None
        out[name] = {"hand": hname, "window_mean_speed": win, "overall_mean_speed": overall,
                     "ratio": ratio, "window_s": float(window_s)}
    return out


def fovea_radius_of(solution) -> float:
    """solution["fovea_radius"] if it has one, else DEFAULT_FOVEA_RADIUS (eta of eq. 6)."""
    fr = solution.get("fovea_radius") if hasattr(solution, "get") else None
    return float(np.asarray(fr)) if fr is not None else DEFAULT_FOVEA_RADIUS


def _parameters(**settings) -> dict[str, float]:
    """The settings an analysis used, as floats (in the order given)."""
    return {k: float(v) for k, v in settings.items()}


def _labelled(fix, points: dict) -> list[dict]:
    """The fixations as JSON-friendly dicts, each labelled with its nearest scene point."""
    out = []
    for f in fix:
        label, dist = label_point((f.x, f.y), points)
        out.append({"start_s": f.start_s, "end_s": f.end_s, "duration_s": f.duration_s,
                    "x": f.x, "y": f.y, "label": label, "distance": dist,
                    "start_index": f.start_index, "end_index": f.end_index})
    return out


def terminal_error(mean: np.ndarray) -> dict[str, float]:
    """{hand1, hand2} -> the distance of the hand's mean from the target's mean at the end."""
    target_end = mean[-1, layout.TARGET : layout.TARGET + 2]
    return {h: float(np.linalg.norm(mean[-1, HAND_INDEX[h] : HAND_INDEX[h] + 2] - target_end)) for h in HANDS}


def analyse(
    solution,
    gate_width: float | None = None,
    velocity_threshold: float = DEFAULT_VELOCITY_THRESHOLD,
    min_duration: float = DEFAULT_MIN_DURATION,
    fovea_radius: float | None = None,
    pursuit_radius: float | None = None,
    speed_window_s: float = 0.2,
) -> dict:
    """Describe a solution; every value is JSON-friendly.  Keys:

    fixations: list of {start_s, end_s, duration_s, x, y, label, distance, start_index,
        end_index}, from `detect_fixations(t, gaze, velocity_threshold, min_duration)`; label =
        nearest of left_gate, right_gate, target, start (see the module docstring), distance =
        the distance to that point.
    fixation_order: the labels with consecutive duplicates merged.
    saccades: number of saccades; saccade_list: their {start_s, end_s, amplitude, peak_speed, ...}.
    gaze_lead_s: {left, right} -> {gaze_leaves_s, hand_passes_s, lead_s} (see `gaze_leads`).
    gate_crossings: {left, right} -> {hand, time_s, index, x, level_y, passed}.
    gates_passed: {left, right} -> bool: hand x strictly between its gate's obstacle x's at the
        crossing of their mean y (False if it never crosses).
    terminal_error: {hand1, hand2} -> distance of the hand mean to the target mean at the end.
    min_obstacle_distance: {value, hand, obstacle, time_s, index} (see `min_obstacle_distance`).
    max_hand_step: {value, hand, index, gate_width, ratio, flag_ratio, tunnelling}
        (see `max_hand_step`; gate_width defaults to the narrower gate).
    pursuit_fraction: fraction of the time in smooth pursuit of a hand (see `pursuit`); within
        pursuit_radius (default 2 * fovea radius) of the hand; pursuit: the details per hand.
    hand_speed_between_obstacles: {left, right} -> {hand, window_mean_speed, overall_mean_speed,
        ratio, window_s} (see `hand_speed_between_obstacles`).
    scene: the labelled points {label: [x, y]} and gate widths; parameters: the settings used.

    fovea_radius defaults to solution["fovea_radius"] if present, else 0.035.
    """
    arr = as_arrays(solution)
    t, mean = arr["t"], arr["mean"]
    fovea_radius = fovea_radius_of(solution) if fovea_radius is None else fovea_radius
    pursuit_radius = 2.0 * fovea_radius if pursuit_radius is None else pursuit_radius
    points = scene_points(mean)
    fix, sac = detect_fixations(t, _xy(mean, layout.GAZE), velocity_threshold, min_duration)
    fixations = _labelled(fix, points)
    crossings = gate_crossings(t, mean)
    purs = pursuit(t, mean, velocity_threshold, pursuit_radius)
    return {
        "fixations": fixations,
        "fixation_order": merge_consecutive(f["label"] for f in fixations),
        "saccades": len(sac),
        "saccade_list": [s.to_dict() for s in sac],
        "gaze_lead_s": gaze_leads(fixations, crossings),
        "gate_crossings": crossings,
        "gates_passed": {name: crossings[name]["passed"] for name in GATE_NAMES},
        "terminal_error": terminal_error(mean),
        "min_obstacle_distance": min_obstacle_distance(t, mean),
        "max_hand_step": max_hand_step(mean, gate_width),
        "pursuit_fraction": purs["fraction"],
        "pursuit": purs,
        "hand_speed_between_obstacles": hand_speed_between_obstacles(t, mean, crossings, speed_window_s),
        "scene": {"points": {k: [float(v[0]), float(v[1])] for k, v in points.items()}, "gate_widths": gate_widths(mean)},
        "parameters": _parameters(velocity_threshold=velocity_threshold, min_duration=min_duration,
                                  fovea_radius=fovea_radius, pursuit_radius=pursuit_radius, speed_window_s=speed_window_s),
    }
