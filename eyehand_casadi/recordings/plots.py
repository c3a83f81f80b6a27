"""The comparison's figure: figure 2 of the paper for the data beside the model, and the criteria.

Per scene, four panels: (a) the data's figure 2 (each hand's trial-mean path with a one-SD band,
the fixation clusters as two-SD ellipses; analysis.trial_plots draws both) with the model's plan
overlaid as in figure 1(b) (hands solid grey, gaze dashed black); (b) the same figure 2 for the
model's closed-loop trials when a simulate run is given, else the plan alone with its fixations;
(c) criterion 3, each gate's gaze lead: the subjects' means, the pooled mean with its bootstrap
interval, the model's lead; (d) criterion 1, the fraction of trials in the model's order per subject
and pooled, with Wilson intervals.  Synthetic data are labelled so in the title.
"""
from __future__ import annotations

import numpy as np

from eyehand_casadi.analysis.plots import HAND_COLOURS, new_figure, save_figure
from eyehand_casadi.analysis.trial_plots import draw_figure2_panel
from eyehand_casadi.model import layout

from .criteria import hand_paths
from .settings import SceneSettings


def figure2_panel(results: list[dict], t_grid, initial_mean, title: str) -> dict:
    """The input of trial_plots' figure-2 panel from trial results: states on a common time grid."""
    states = np.tile(np.asarray(initial_mean, float), (len(results), t_grid.size, 1))
    for hand, i in (("hand1", layout.HAND1), ("hand2", layout.HAND2)):
        states[:, :, i:i + 2] = hand_paths(results, t_grid, hand)
    fix = [(f["x"], f["y"], f["label"]) for r in results for f in r["fixations"]]
    return {"title": title, "states": states, "fixation_xy": np.array([f[:2] for f in fix]).reshape(-1, 2),
            "fixation_label": np.array([f[2] for f in fix], dtype=str)}


def _overlay_plan(ax, model: dict):
    for hand in ("hand1", "hand2"):
        xy = model["hands"][hand]
        ax.plot(xy[:, 0], xy[:, 1], color="0.35", lw=1.2, zorder=6, label="model plan, hands" if hand == "hand1" else None)
    g = model["gaze"]
    ax.plot(g[:, 0], g[:, 1], "k--", lw=1.0, zorder=6, label="model plan, gaze")
    for f in model["fixations"]:
        ax.plot(f["x"], f["y"], "ko", ms=4, zorder=7)
    _frame(ax)


def _frame(ax):
    """The task's part of the scene, the legend below the hands' starts (y < 0: off the scene)."""
    ax.set_xlim(0.1, 0.9)
    ax.set_ylim(-0.3, 1.0)
    ax.legend(loc="lower center", fontsize=5.5, ncol=2, framealpha=0.85)


def _plan_panel(ax, model: dict, sc: SceneSettings, title: str):
    panel = figure2_panel([model], model["t"], sc.initial_mean(), title)
    draw_figure2_panel(ax, {**panel, "fixation_xy": np.zeros((0, 2)), "fixation_label": np.array([], str)},
                       sc.obstacle_size)
    for i, f in enumerate(model["fixations"]):
        ax.plot(f["x"], f["y"], "o", color="k", ms=5, zorder=7)
        ax.annotate(str(i + 1), (f["x"], f["y"]), xytext=(4, 4), textcoords="offset points", fontsize=7)
    ax.plot(model["gaze"][:, 0], model["gaze"][:, 1], "k--", lw=1.0, zorder=6, label="model plan, gaze")
    _frame(ax)


def _hand_note(ax, crit: dict):
    """Criterion 2 in numbers, under the data panel's title."""
    h = crit["hands"]
    ax.set_title(ax.get_title() + "\n2. hand paths, RMS distance to the plan (trials' SD): " + ", ".join(
        f"{side} {h[k]['rms_distance']:.3f} ({h[k]['trial_sd']:.3f})" for k, side in (("hand1", "left"), ("hand2", "right"))),
        fontsize=8)


def _lead_panel(ax, crit: dict):
    for j, gate in enumerate(("right", "left")):
        e = crit["leads"][gate]
        if e.get("per_subject"):
            subj = [v["mean_s"] for v in e["per_subject"].values()]
            ax.plot(np.full(len(subj), j - 0.15), subj, "o", color="0.5", ms=4, label="subject means" if j == 0 else None)
            lo, hi = (e["model_s"] + c for c in e["difference_ci_s"])
            ax.errorbar([j], [e["data_mean_s"]], yerr=[[e["data_mean_s"] - lo], [hi - e["data_mean_s"]]], fmt="s",
                        color=HAND_COLOURS["hand2" if gate == "right" else "hand1"], capsize=4,
                        label="data mean, bootstrap interval" if j == 0 else None)
        if e["model_s"] is not None:
            ax.plot([j - 0.3, j + 0.3], [e["model_s"]] * 2, "k-", lw=2, label="model" if j == 0 else None)
    ax.set_xticks([0, 1])
    ax.set_xticklabels(["right gate", "left gate"])
    ax.set_xlim(-0.6, 1.6)
    ax.axhline(0.0, color="0.8", lw=0.8)
    ax.set_ylabel("gaze leaves the gate before its hand crosses (s)")
    ax.set_title("3. timing of gaze and hands", fontsize=9)
    ax.legend(fontsize=6, loc="lower right")


def _order_panel(ax, crit: dict):
    o = crit["order"]
    names = list(o["per_subject"]) + ["pooled"]
    entries = list(o["per_subject"].values()) + [o["pooled"]]
    p = np.array([e["p"] for e in entries])
    ci = np.array([e["ci"] for e in entries])
    # >= 0: a Wilson bound at p = 0 or 1 can differ from p by rounding (e.g. 13 of 13), and
    # matplotlib refuses a negative error bar
    ax.bar(np.arange(len(names)), p, yerr=np.maximum(np.vstack([p - ci[:, 0], ci[:, 1] - p]), 0), capsize=3,
           color=["0.6"] * (len(names) - 1) + ["tab:purple"])
    ax.set_xticks(np.arange(len(names)))
    ax.set_xticklabels(names, fontsize=7)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("fraction of trials in the model's order (Wilson)")
    ax.set_title("1. order: " + " > ".join(x.replace("_gate", "") for x in o["model_order"]), fontsize=9)


def plot_comparison(s: dict, meta, sc: SceneSettings, path, formats=("png",)) -> list[str]:
    """The figure of one scene's comparison (see the module docstring); returns the paths written."""
    tag = "synthetic data" if meta.synthetic else "data"
    model, half = s["_model"], sc.obstacle_size
    fig = new_figure((21.0, 5.8))
    ax = fig.add_subplot(1, 4, 1)
    draw_figure2_panel(ax, figure2_panel(s["_trials"], model["t"], sc.initial_mean(),
                                         f"(a) {tag}: {len(s['subjects'])} subjects, {s['trials']} trials, scene {s['scene']}"), half)
    _overlay_plan(ax, model)
    _hand_note(ax, s["criteria"])
    ax.set_ylabel("y (scene widths)")
    ax = fig.add_subplot(1, 4, 2)
    if s.get("_closed_loop"):
        draw_figure2_panel(ax, figure2_panel(s["_closed_loop"], model["t"], sc.initial_mean(),
                                             f"(b) model: {len(s['_closed_loop'])} closed-loop trials"), half)
        _overlay_plan(ax, model)
    else:
        _plan_panel(ax, model, sc, "(b) model: the plan (fixations numbered)")
    _lead_panel(fig.add_subplot(1, 4, 3), s["criteria"])
    _order_panel(fig.add_subplot(1, 4, 4), s["criteria"])
    return save_figure(fig, path, formats)
