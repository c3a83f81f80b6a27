"""Figures of a solution, after figure 1 of Erez et al. (2011), and of a solver's convergence.

Every function draws on its own `matplotlib.figure.Figure` with the Agg canvas (no pyplot, no
global backend change), writes one file per entry of `formats` (e.g. ("png", "pdf"); None, the
default, means the suffix of `path` if it is .png/.pdf/.svg, else PNG), each atomically (saved
to a temporary file in the target directory, then os.replace), and returns (paths, info): the
written paths and a small dict of what was drawn, counted from the artists themselves, so that
tests can check the figure against the metrics.

`path` names the file without or with a known image suffix (.png, .pdf, .svg); with explicit
formats, that suffix is replaced by each format's.  `metrics` is the dict of `metrics.analyse`;
None computes it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from eyehand_casadi.io import atomic_write
from eyehand_casadi.model import layout

from .metrics import OBSTACLE_NAMES, analyse, as_arrays

KNOWN_SUFFIXES = (".png", ".pdf", ".svg")
HAND_COLOURS = {"hand1": "tab:blue", "hand2": "tab:red"}  # left blue, right red (figure 1)
LABEL_COLOURS = {"start": "0.5", "left_gate": "tab:blue", "right_gate": "tab:red",
                 "target": "tab:green"}
ELEMENT_COLOURS = {"hand1": "tab:blue", "hand2": "tab:red", "target": "tab:green",
                   "obstacle1": "tab:purple", "obstacle2": "tab:cyan",
                   "obstacle3": "tab:orange", "obstacle4": "tab:brown"}
FIXATION_CMAP = "viridis"  # dark blue (first fixation) to yellow (last), as in figure 1(b)
DEFAULT_OBSTACLE_SIZE = 0.03  # side of the drawn obstacle squares, scene widths




def new_figure(figsize=(6.0, 6.0)) -> Figure:
    """A Figure with an Agg canvas, independent of pyplot's state."""
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def output_paths(path, formats) -> list[Path]:
    """The file of each format: `path` with its known image suffix (if any) replaced."""
    base = Path(path)
    if base.suffix.lower() in KNOWN_SUFFIXES:
        if formats is None:
            formats = (base.suffix.lower().lstrip("."),)
        base = base.with_suffix("")
    if formats is None:
        formats = ("png",)
    if isinstance(formats, str):
        formats = (formats,)
    if not formats:
        raise ValueError("formats is empty")
    return [base.parent / f"{base.name}.{str(f).lower().lstrip('.')}" for f in formats]


def save_figure(fig: Figure, path, formats=None, dpi: int = 120) -> list[str]:
    """Write fig once per format, atomically; returns the paths as strings."""
    out = []
    for final in output_paths(path, formats):
        fmt = final.suffix.lstrip(".")
        atomic_write(final, lambda tmp, fmt=fmt: fig.savefig(tmp, format=fmt, dpi=dpi,
                                                             bbox_inches="tight"))
        out.append(str(final))
    return out


def _metrics(solution, metrics):
    return analyse(solution) if metrics is None else metrics


def _fixation_colours(n: int) -> list:
    cmap = colormaps[FIXATION_CMAP]
    return [cmap(v) for v in (np.linspace(0.0, 1.0, n) if n > 1 else [0.0] * n)]


def obstacle_size_of(solution) -> float:
    v = solution.get("obstacle_size") if hasattr(solution, "get") else None
    return DEFAULT_OBSTACLE_SIZE if v is None else float(np.asarray(v).reshape(-1)[0])


def plot_plane(solution, metrics=None, path="plane", formats=None) -> tuple[list[str], dict]:
    """Figure 1(b): the xy plane (the unit square, equal aspect).

    Obstacles as black squares (side `solution["obstacle_size"]`, default 0.03), the target, the
    left hand's (hand1) path blue, the right hand's (hand2) red, the gaze path dashed black, and
    the fixations as dots coloured by order (viridis, dark blue first) and numbered 1, 2, ...
    info: n_fixation_markers, n_obstacles, n_hand_paths.
    """
    m = _metrics(solution, metrics)
    arr = as_arrays(solution)
    mean = arr["mean"]
    fig = new_figure((6.0, 6.0))
    ax = fig.add_subplot(1, 1, 1)

    size = obstacle_size_of(solution)
    n_obst = 0
    for name, io in zip(OBSTACLE_NAMES, layout.OBSTACLES):
        x, y = mean[0, io], mean[0, io + 1]
        ax.add_patch(Rectangle((x - size / 2, y - size / 2), size, size, facecolor="black",
                               edgecolor="black", zorder=3,
                               label="obstacles" if n_obst == 0 else None))
        n_obst += 1
    tx, ty = mean[0, layout.TARGET], mean[0, layout.TARGET + 1]
    ax.plot([tx], [ty], marker="*", markersize=16, color="tab:green", linestyle="none",
            zorder=4, label="target")

    n_paths = 0
    for hname, ih, side in (("hand1", layout.HAND1, "left"), ("hand2", layout.HAND2, "right")):
        ax.plot(mean[:, ih], mean[:, ih + 1], color=HAND_COLOURS[hname], lw=2,
                label=f"{side} hand ({hname})")
        ax.plot([mean[0, ih]], [mean[0, ih + 1]], marker="o", color=HAND_COLOURS[hname],
                markersize=5)
        n_paths += 1
    ax.plot(mean[:, layout.GAZE], mean[:, layout.GAZE + 1], "k--", lw=1.2, label="gaze")

    fix = m["fixations"]
    n_markers = 0
    if fix:
        colours = _fixation_colours(len(fix))
        # half-transparent, so that a gate's obstacles stay visible under a fixation between them
        sc = ax.scatter([f["x"] for f in fix], [f["y"] for f in fix], c=colours, s=60, alpha=0.8,
                        edgecolors="black", linewidths=0.8, zorder=5, label="fixations")
        n_markers = len(sc.get_offsets())
        for i, f in enumerate(fix):
            ax.annotate(str(i + 1), (f["x"], f["y"]), xytext=(6, 6), textcoords="offset points",
                        fontsize=9, zorder=6)
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 1.0)
    ax.set_aspect("equal")
    ax.set_xlabel("x (scene widths)")
    ax.set_ylabel("y (scene widths)")
    order = " > ".join(m.get("fixation_order", []))
    ax.set_title(f"hands, gaze and fixations\n{order}", fontsize=9)
    # upper left: the hands start at the bottom (a legend there hid their start points)
    ax.legend(loc="upper left", fontsize=7, ncol=1, framealpha=0.8)
    paths = save_figure(fig, path, formats)
    return paths, {"n_fixation_markers": n_markers, "n_obstacles": n_obst, "n_hand_paths": n_paths}


def plot_time(solution, metrics=None, path="time", formats=None) -> tuple[list[str], dict]:
    """Figure 1(c): x and y against time.

    Hands (blue left, red right), gaze (dashed black), fixations as horizontal bars over their
    durations at their mean x (top) or y (bottom), coloured by order like `plot_plane`; the
    obstacles' (thin black) and the target's (dashed green) positions as horizontal lines, and
    each gate's hand crossing as a dotted vertical line.
    info: n_fixation_bars (per panel, both equal to the number of fixations), n_crossings.
    """
    m = _metrics(solution, metrics)
    arr = as_arrays(solution)
    t, mean = arr["t"], arr["mean"]
    fig = new_figure((8.0, 6.0))
    axes = [fig.add_subplot(2, 1, 1)]
    axes.append(fig.add_subplot(2, 1, 2, sharex=axes[0]))
    fix = m["fixations"]
    colours = _fixation_colours(len(fix))
    bars = []
    n_cross = 0
    for c, (ax, coord) in enumerate(zip(axes, ("x", "y"))):
        for io in layout.OBSTACLES:
            ax.axhline(mean[0, io + c], color="black", lw=0.6, alpha=0.6)
        ax.axhline(mean[0, layout.TARGET + c], color="tab:green", lw=1.0, ls="--", label="target")
        for hname, ih, side in (("hand1", layout.HAND1, "left"), ("hand2", layout.HAND2, "right")):
            ax.plot(t, mean[:, ih + c], color=HAND_COLOURS[hname], lw=1.8, label=f"{side} hand")
        ax.plot(t, mean[:, layout.GAZE + c], "k--", lw=1.2, label="gaze")
        if fix:
            lc = ax.hlines([f[coord] for f in fix], [f["start_s"] for f in fix],
                           [f["end_s"] for f in fix], colors=colours, lw=7, alpha=0.85,
                           zorder=4, label="fixations")
            bars.append(len(lc.get_segments()))
        else:
            bars.append(0)
        for name, cr in m.get("gate_crossings", {}).items():
            if cr.get("time_s") is not None:
                ax.axvline(cr["time_s"], color=HAND_COLOURS[cr["hand"]], ls=":", lw=1.0)
                n_cross += 1
        ax.set_ylabel(f"{coord} (scene widths)")
    axes[0].legend(loc="best", fontsize=7, ncol=3)
    axes[1].set_xlabel("time (s)")
    axes[0].set_title("positions against time; bars: fixations, dotted: hand passes its gate",
                      fontsize=9)
    paths = save_figure(fig, path, formats)
    return paths, {"n_fixation_bars": bars, "n_crossings": n_cross // 2}


def plot_uncertainty(solution, metrics=None, path="uncertainty", formats=None,
                     floor: float = 1e-12) -> tuple[list[str], dict]:
    """Each uncertain element's belief variance over time (log scale), with the fixations.

    One line per element (colour per element, x variance solid; the y variance dotted when it
    differs from x by more than 1e-6 relative), values below `floor` clipped to it for the log
    axis.  Each fixation is a shaded span over its duration, coloured by its label (start grey,
    left gate blue, right gate red, target green) and named at the top.
    info: n_spans, n_elements, n_lines.
    """
    m = _metrics(solution, metrics)
    arr = as_arrays(solution)
    if "variance" not in arr:
        raise ValueError("solution has no 'variance'")
    t, var = arr["t"], arr["variance"]
    fig = new_figure((8.0, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    n_lines = 0
    for e, name in enumerate(layout.UNCERTAIN_ELEMENTS):
        vx = np.maximum(var[:, 2 * e], floor)
        vy = np.maximum(var[:, 2 * e + 1], floor)
        col = ELEMENT_COLOURS[name]
        ax.plot(t, vx, color=col, lw=1.6, label=name)
        n_lines += 1
        if not np.allclose(vx, vy, rtol=1e-6, atol=0.0):
            ax.plot(t, vy, color=col, lw=1.2, ls=":")
            n_lines += 1
    ax.set_yscale("log")
    n_spans = 0
    seen = set()
    for f in m["fixations"]:
        lab = f["label"]
        ax.axvspan(f["start_s"], f["end_s"], color=LABEL_COLOURS.get(lab, "0.8"), alpha=0.15,
                   lw=0, label=None if lab in seen else f"fixating {lab}")
        seen.add(lab)
        ax.text(0.5 * (f["start_s"] + f["end_s"]), 1.01, lab.replace("_", " "),
                transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=7,
                color=LABEL_COLOURS.get(lab, "0.3"))
        n_spans += 1
    ax.set_xlim(t[0], t[-1])
    ax.set_xlabel("time (s)")
    ax.set_ylabel("belief variance (scene widths$^2$)")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=7)
    paths = save_figure(fig, path, formats)
    return paths, {"n_spans": n_spans, "n_elements": layout.N_ELEMENTS, "n_lines": n_lines}


def _finite(values) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray([np.nan if x is None else x for x in (values or [])], dtype=float).reshape(-1)
    it = np.arange(v.size)
    ok = np.isfinite(v)
    return it[ok], v[ok]


def plot_convergence(cost_history, grad_history=None, path="convergence", formats=None,
                     grad_label: str = "gradient / feed-forward norm") -> tuple[list[str], dict]:
    """Cost and gradient (or feed-forward norm) per iteration.

    Cost on a log axis when all recorded values are positive, else linear; the gradient's absolute
    value on a log axis (zeros and non-finite values left out).  Empty or missing histories get a
    "no data" note instead of a line; a one-entry history is a single marker.
    info: n_cost, n_grad (points drawn), cost_log (bool).
    """
    fig = new_figure((7.0, 5.0))
    ax_c = fig.add_subplot(2, 1, 1)
    ax_g = fig.add_subplot(2, 1, 2, sharex=ax_c)
    ic, c = _finite(cost_history)
    cost_log = bool(c.size and np.all(c > 0))
    if c.size:
        ax_c.plot(ic, c, "o-" if c.size < 30 else "-", color="tab:blue", ms=3)
        if cost_log:
            ax_c.set_yscale("log")
    else:
        ax_c.text(0.5, 0.5, "no cost history", transform=ax_c.transAxes, ha="center", va="center")
    ax_c.set_ylabel("cost")
    ig, g = _finite(grad_history)
    g = np.abs(g)
    keep = g > 0
    ig, g = ig[keep], g[keep]
    if g.size:
        ax_g.plot(ig, g, "o-" if g.size < 30 else "-", color="tab:orange", ms=3)
        ax_g.set_yscale("log")
    else:
        ax_g.text(0.5, 0.5, "no gradient history", transform=ax_g.transAxes, ha="center",
                  va="center")
    ax_g.set_ylabel(grad_label, fontsize=8)
    ax_g.set_xlabel("iteration")
    paths = save_figure(fig, path, formats)
    return paths, {"n_cost": int(c.size), "n_grad": int(g.size), "cost_log": cost_log}
