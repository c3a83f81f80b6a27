"""Figures of closed-loop trials: figure 2 of Erez et al. (2011) for the model, and the outcomes.

Figure 2 of the paper shows the subjects' trial averages for one scene: each hand's mean path
(solid) with a shaded band of one SD, and the clusters of gaze fixations as coloured ellipses of
two SD.  `plot_figure2` draws the same for the model's trials, one panel per planner; `plot_outcomes`
draws the failure, collision and gate-miss probabilities of the planners with their 95% intervals.

Both draw on their own Figure (Agg canvas, no pyplot), write each format atomically
(`plots.save_figure`) and return (paths, info), info counting what was drawn.
"""
from __future__ import annotations

import math

import numpy as np
from matplotlib.patches import Ellipse, Polygon, Rectangle

from eyehand_casadi.model import layout

from .plots import HAND_COLOURS, LABEL_COLOURS, new_figure, save_figure

MIN_CLUSTER = 3  # fixations needed for a cluster's ellipse (a covariance of fewer is degenerate) ...
MIN_CLUSTER_FRACTION = 0.05  # ... and at least this fraction of the trials (a stray stop mid-saccade is no cluster)
CLUSTER_SDS = 2.0  # the paper's fixation ellipses span two SD
MIN_ELLIPSE = 0.015  # smallest drawn ellipse axis: the initial fixation is the same point in every trial
BAND_SDS = 1.0  # the paper's hand bands span one SD
PAPER_LEAD_S = 0.2  # section 5: gaze leaves each obstacle pair about 200 ms before the hand reaches it


def hand_band(paths: np.ndarray, sds: float = BAND_SDS) -> tuple[np.ndarray, np.ndarray]:
    """The mean path (N+1, 2) of one hand's trial paths (T, N+1, 2) and its band polygon (2N+2, 2):
    the mean moved by `sds` SD of the trials' positions along the path's normal, on both sides."""
    mean = paths.mean(axis=0)
    tangent = np.gradient(mean, axis=0)
    norm = np.linalg.norm(tangent, axis=1, keepdims=True)
    tangent = np.where(norm > 0, tangent / np.where(norm > 0, norm, 1.0), [[0.0, 1.0]])
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    dev = paths - mean
    spread = np.sqrt(np.mean(np.sum(dev * normal, axis=2) ** 2, axis=0) * paths.shape[0] / max(1, paths.shape[0] - 1))
    left, right = mean + sds * spread[:, None] * normal, mean - sds * spread[:, None] * normal
    return mean, np.concatenate([left, right[::-1]])


def cluster_ellipse(points: np.ndarray, sds: float = CLUSTER_SDS) -> tuple[np.ndarray, float, float, float]:
    """(centre, width, height, angle in degrees) of the `sds`-SD ellipse of points (M, 2)."""
    centre = points.mean(axis=0)
    cov = np.cov(points.T) if points.shape[0] > 1 else np.zeros((2, 2))
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    w = np.clip(w, 0.0, None)
    angle = float(np.degrees(np.arctan2(V[1, 1], V[0, 1])))
    return centre, 2 * sds * float(np.sqrt(w[1])), 2 * sds * float(np.sqrt(w[0])), angle


def _draw_scene(ax, states: np.ndarray, half_width: float):
    """The obstacles (squares at their mean true positions at t = 0) and the target."""
    x0 = states[:, 0].mean(axis=0)
    for i, io in enumerate(layout.OBSTACLES):
        ax.add_patch(Rectangle((x0[io] - half_width, x0[io + 1] - half_width), 2 * half_width, 2 * half_width,
                               facecolor="black", zorder=3, label="obstacles" if i == 0 else None))
    ax.plot([x0[layout.TARGET]], [x0[layout.TARGET + 1]], marker="*", markersize=14, color="tab:green",
            linestyle="none", zorder=4, label="target")


def _draw_panel(ax, panel: dict, half_width: float) -> dict:
    states = np.asarray(panel["states"], dtype=float)
    _draw_scene(ax, states, half_width)
    bands = 0
    for hname, ih, side in (("hand1", layout.HAND1, "left"), ("hand2", layout.HAND2, "right")):
        mean, band = hand_band(states[:, :, ih:ih + 2])
        ax.add_patch(Polygon(band, closed=True, facecolor=HAND_COLOURS[hname], alpha=0.3, edgecolor="none"))
        ax.plot(mean[:, 0], mean[:, 1], color=HAND_COLOURS[hname], lw=2, label=f"{side} hand, mean and 1 SD")
        bands += 1
    xy = np.asarray(panel["fixation_xy"], dtype=float).reshape(-1, 2)
    labels = np.asarray(panel["fixation_label"]).astype(str)
    ellipses = 0
    least = max(MIN_CLUSTER, math.ceil(MIN_CLUSTER_FRACTION * states.shape[0]))
    for label, colour in LABEL_COLOURS.items():
        pts = xy[labels == label]
        if pts.shape[0] < least:
            continue
        centre, width, height, angle = cluster_ellipse(pts)
        ax.add_patch(Ellipse(centre, max(width, MIN_ELLIPSE), max(height, MIN_ELLIPSE), angle=angle, facecolor=colour,
                             alpha=0.45, edgecolor=colour, lw=1.5, zorder=5,
                             label=f"fixations at {label.replace('_', ' ')} ({pts.shape[0]}), 2 SD"))
        ellipses += 1
    plan = panel.get("plan")
    if plan is not None:  # the nominal plan overlaid, as the paper's figure 1(b) overlays the model
        plan = np.asarray(plan, dtype=float)
        for ih in (layout.HAND1, layout.HAND2):
            ax.plot(plan[:, ih], plan[:, ih + 1], color="0.3", lw=1, zorder=6,
                    label="nominal plan, hands" if ih == layout.HAND1 else None)
        ax.plot(plan[:, layout.GAZE], plan[:, layout.GAZE + 1], color="black", lw=1, ls="--", zorder=6,
                label="nominal plan, gaze")
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 1.0)
    ax.set_aspect("equal")
    ax.set_xlabel("x (scene widths)")
    ax.set_title(panel["title"], fontsize=9)
    ax.legend(loc="upper left", fontsize=6, framealpha=0.8)
    return {"bands": bands, "ellipses": ellipses, "trials": int(states.shape[0])}


draw_figure2_panel = _draw_panel  # one figure-2 panel on given axes (recordings.plots: data beside model)


def plot_figure2(panels: list[dict], half_width: float, path="figure2", formats=None) -> tuple[list[str], dict]:
    """Figure 2 of the paper for the model's trials, one panel per planner.

    panels: [{title, states (T, N+1, 17) true states, fixation_xy (M, 2), fixation_label (M,), and
    optionally plan (N+1, >= 17) the nominal plan's means, drawn thin (hands) and dashed (gaze)}];
    half_width: the obstacle squares' half-width.  Each panel: the obstacles at their mean true
    position, each hand's trial-mean path with its one-SD band (the SD across trials along the
    path's normal), and per fixation label (left gate, right gate, target, start) with at least
    MIN_CLUSTER fixations and MIN_CLUSTER_FRACTION of the trials the two-SD ellipse of their positions.
    A panel may carry leads {gate name: (T,) s, NaN undefined} (the gaze leaves the gate this long
    before its hand crosses): then a last panel draws each planner's leads per gate (median, 5-95%
    range, every trial as a dot) against the paper's ~0.2 s.
    info: panels [{bands, ellipses, trials}], leads (the number of leads drawn).
    """
    with_leads = [p for p in panels if p.get("leads") is not None]
    columns = len(panels) + (1 if with_leads else 0)
    fig = new_figure((5.5 * columns, 5.8))
    info = []
    for i, panel in enumerate(panels):
        ax = fig.add_subplot(1, columns, i + 1)
        info.append(_draw_panel(ax, panel, half_width))
        if i == 0:
            ax.set_ylabel("y (scene widths)")
    drawn = _draw_leads(fig.add_subplot(1, columns, columns), with_leads) if with_leads else 0
    return save_figure(fig, path, formats), {"panels": info, "leads": drawn}


def _draw_leads(ax, panels: list[dict]) -> int:
    """Each panel's leads per gate: the trials as dots, the median and the 5-95% range; the
    paper's ~0.2 s as a line.  Returns the number of leads drawn."""
    drawn, rng = 0, np.random.default_rng(0)  # the dots' horizontal jitter only
    names = sorted({g for p in panels for g in p["leads"]})
    for j, panel in enumerate(panels):
        for g, name in enumerate(names):
            v = np.asarray(panel["leads"].get(name, []), float)
            v = v[np.isfinite(v)]
            x = g + (j - 0.5 * (len(panels) - 1)) * 0.3
            if v.size:
                ax.plot(x + rng.uniform(-0.06, 0.06, v.size), v, ".", ms=2, alpha=0.3, color=f"C{j}")
                lo, med, hi = np.quantile(v, [0.05, 0.5, 0.95])
                ax.errorbar([x], [med], yerr=[[med - lo], [hi - med]], fmt="o", color=f"C{j}", capsize=4,
                            label=panel.get("lead_label", panel["title"].splitlines()[0]) if g == 0 else None)
                drawn += v.size
    ax.axhline(PAPER_LEAD_S, color="k", ls="--", lw=1, label="paper (~0.2 s)")
    ax.axhline(0.0, color="0.6", lw=0.5)
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels([f"{n} gate" for n in names])
    ax.set_ylabel("lead (s): the gaze leaves the gate before the hand crosses")
    ax.set_title("leads (median, 5-95%, each trial a dot)", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    return drawn


OUTCOME_ROWS = (("failure", "collision or miss"), ("collision", "collision"),
                ("gate_missed.left", "left gate missed"), ("gate_missed.right", "right gate missed"))


def _entry(aggregates: dict, key: str) -> dict:
    node = aggregates
    for part in key.split("."):
        node = node[part]
    return node


def plot_outcomes(planners: dict, paired: dict | None = None, path="outcomes", formats=None) -> tuple[list[str], dict]:
    """The probabilities of failure, collision and each gate's miss per planner, with 95% Wilson
    intervals as error bars; the paired failure difference and McNemar's p in the title.

    planners: {name: aggregates of simulation.outcomes.aggregate}; paired: compare_planners of the
    first two (optional).  info: bars (number of bars drawn), planners.
    """
    fig = new_figure((7.0, 4.2))
    ax = fig.add_subplot(1, 1, 1)
    names = list(planners)
    width = 0.8 / max(1, len(names))
    x = np.arange(len(OUTCOME_ROWS))
    colours = ("tab:purple", "tab:gray", "tab:olive", "tab:cyan")
    bars = 0
    for j, name in enumerate(names):
        rows = [_entry(planners[name], key) for key, _ in OUTCOME_ROWS]
        p = np.array([r["p"] for r in rows])
        ci = np.array([r["ci95"] for r in rows])
        err = np.clip(np.vstack([p - ci[:, 0], ci[:, 1] - p]), 0.0, None)  # bars never negative
        drawn = ax.bar(x + (j - 0.5 * (len(names) - 1)) * width, p, width, yerr=err, capsize=3,
                       color=colours[j % len(colours)], label=name.replace("_", " "))
        bars += len(drawn)
    ax.set_xticks(x)
    ax.set_xticklabels([label for _, label in OUTCOME_ROWS], fontsize=8)
    ax.set_ylabel("probability over trials (95% Wilson interval)")
    ax.set_ylim(0.0, 1.0)
    title = "closed-loop outcomes in the same sampled worlds"
    if paired is not None:
        f = paired["failure"]
        title += (f"\nfailure difference {f['difference']:+.3f} [{f['difference_ci95'][0]:+.3f}, "
                  f"{f['difference_ci95'][1]:+.3f}], McNemar exact p = {f['mcnemar']['p_two_sided']:.2g}")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    return save_figure(fig, path, formats), {"bars": bars, "planners": names}
