"""The reports of a sweep (`eyehand-sweep report DIR`): the README's scenes and regimes tables and
their galleries, from the sweep's table and its cells' run directories.

The spec's `report` key chooses the report: `scenes` (sweeps/scenes.yaml: the experiment's 12 gate
arrangements; the expected fixation order from the geometry alone, paper section 5), `regimes`
(sweeps/regimes.yaml: section 4's regimes, each set beside its reference by a fixed rule, RULES),
`dense` (sweeps/dense.yaml: the search against a dense random one, sweep/dense.py; markdown
and CSV only), `correlated` (sweeps/correlated.yaml: rigid gates and an uncertain registration;
the fixations' places and what they told about the elements not fixated; a plane figure per case,
`correlated_<case>.png`, and correlated.json) or `tau` (sweeps/tau.yaml: the plan at several time
steps over one horizon and the convergence criteria, tau_criteria; markdown and CSV only).
Each writes `<name>.png` (a gallery of the xy plane, like figure 1(b); not `dense`, `correlated`,
`tau`), `<name>.md` and `<name>.csv` into the sweep's directory; with docs=True also into
docs/figures/ beside the README and the markdown table into its page of docs/results/ (DOCS_TABLES)
between `<!-- <name>-table:begin -->` and `:end -->`.
"""
from __future__ import annotations

import csv
import io
import json
import math
import re
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..config import ConfigError, load_config
from ..io import atomic_write
from ..model import layout
from .dense import SHORT  # the fixation labels' one-letter names



# ------------------------------------------------------------------ the cells' runs
def sweep_runs(out: Path) -> list[tuple[str, dict, dict, dict]]:
    """(name, config, summary, arrays) of every computed cell, in the table's order; the behaviour
    metrics are those of the current analysis code (a resumed run may predate a change to it)."""
    from ..analysis.metrics import analyse
    from .table import read_table

    table = read_table(out)
    _check_complete(out, table)
    runs = []
    for _, row in table.iterrows():
        d = out / row["run"]
        cfg = load_config(d / "config.yaml")
        summary = json.loads((d / "summary.json").read_text())
        with np.load(d / "solution.npz") as z:
            arrays = {k: z[k] for k in z.files}
        summary.update(analyse(arrays))
        name = row["config"] if "config" in table.columns and isinstance(row["config"], str) else row["label"]
        runs.append((name, cfg, summary, arrays))
    return runs


def _check_complete(out: Path, table):
    bad = table[table["status"].isin(["error", "pending"])]
    if len(bad):
        r = bad.iloc[0]
        raise ConfigError(f"dir: {out}: cell {r['cell']} ({r['label']}) has status {r['status']} "
                          f"({r['error'] if isinstance(r['error'], str) else 'not computed'}); rerun it with --resume first")


def expected_order(cfg: dict) -> list[str]:
    """The gate whose hand reaches it first on the straight-line guess, the other gate, the target."""
    from ..config import scene
    from ..guesses import gate_midpoints, hand_paths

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
    from ..analysis.metrics import path_length

    return float(np.mean([path_length(arrays["mean"], i) for i in (layout.HAND1, layout.HAND2)]))


# ------------------------------------------------------------------ tables and files
class Report(NamedTuple):
    """What a report writes: `<name>.md` and `<name>.csv` (rows); a gallery `<name>.png` of the
    entries (title, arrays, summary) when there are any; `<name>.json` of json_rows when given;
    one xy-plane figure `<stem>.png` per figures entry stem -> (arrays, metrics)."""

    markdown: str
    rows: list
    gallery: list | tuple = ()
    gallery_options: dict | None = None
    figures: dict | None = None
    json_rows: list | None = None


def fmt(v, digits=3) -> str:
    if v is None:
        return "-"
    if isinstance(v, list):
        return "/".join(fmt(x, digits) for x in v)
    if isinstance(v, bool):
        return "yes" if v else "**no**"
    if isinstance(v, float):
        return f"{v:.{digits}f}" if math.isfinite(v) else str(v)
    return str(v)


def lead_text(v) -> str:
    return "-" if v is None else f"{1000 * v:.0f}"


def markdown_table(rows: list[dict], columns: list[tuple[str, str, int]]) -> str:
    """columns: (key, header, digits)."""
    lines = ["| " + " | ".join(h for _, h, _ in columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    lines += ["| " + " | ".join(fmt(r.get(k), d) for k, _, d in columns) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def write_text(path: Path, text: str) -> Path:
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def csv_text(rows: list[dict]) -> str:
    buf = io.StringIO()
    # every row's keys (a correlated case without a gate fixation has no distances for that gate)
    w = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(k for r in rows for k in r)), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    return buf.getvalue()


def update_readme(readme: Path, tag: str, text: str):
    """Replace what lies between <!-- {tag}:begin --> and <!-- {tag}:end --> in the README."""
    src = readme.read_text()
    pat = re.compile(rf"(<!-- {re.escape(tag)}:begin -->\n)(.*?)(<!-- {re.escape(tag)}:end -->)", re.S)
    if not pat.search(src):
        raise ConfigError(f"--readme: {readme} has no markers <!-- {tag}:begin --> ... <!-- {tag}:end -->")
    write_text(readme, pat.sub(lambda m: m.group(1) + text + m.group(3), src, count=1))


# ------------------------------------------------------------------ gallery
def draw_scene(ax, arrays: dict, summary: dict, title: str):
    """A small xy view like figure 1(b): obstacles, target, hands, gaze, numbered fixations."""
    from matplotlib import colormaps
    from matplotlib.patches import Rectangle

    mean = np.asarray(arrays["mean"])
    size = float(np.asarray(arrays.get("obstacle_size", 0.016)))
    for io_ in layout.OBSTACLES:
        x, y = mean[0, io_], mean[0, io_ + 1]
        ax.add_patch(Rectangle((x - size / 2, y - size / 2), size, size, color="black", zorder=3))
    ax.plot([mean[0, layout.TARGET]], [mean[0, layout.TARGET + 1]], marker="*", ms=10, color="tab:green",
            ls="none", zorder=4)
    for ih, col in ((layout.HAND1, "tab:blue"), (layout.HAND2, "tab:red")):
        ax.plot(mean[:, ih], mean[:, ih + 1], color=col, lw=1.4)
    ax.plot(mean[:, layout.GAZE], mean[:, layout.GAZE + 1], "k--", lw=0.8)
    fix = summary["fixations"]
    cmap = colormaps["viridis"]
    for i, f in enumerate(fix):
        ax.plot([f["x"]], [f["y"]], "o", color=cmap(i / max(1, len(fix) - 1)), mec="black", mew=0.6, ms=6, zorder=5)
        ax.annotate(str(i + 1), (f["x"], f["y"]), xytext=(4, 3), textcoords="offset points", fontsize=6)
    ax.set_xlim(0.15, 0.85)
    ax.set_ylim(0.0, 1.0)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=7)


def draw_gallery(entries: list[tuple[str, dict, dict]], path: Path, ncols: int = 4, suptitle: str = ""):
    """entries: (title, arrays, summary).  Writes one PNG, atomically."""
    from ..analysis.plots import new_figure, save_figure

    nrows = max(1, math.ceil(len(entries) / ncols))
    fig = new_figure((2.3 * ncols, 3.1 * nrows))
    for k, (title, arrays, summary) in enumerate(entries):
        draw_scene(fig.add_subplot(nrows, ncols, k + 1), arrays, summary, title)
    if suptitle:
        fig.suptitle(suptitle, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path, ("png",))


# ------------------------------------------------------------------ the scenes
SCENE_COLUMNS = [
    ("scene", "scene", 0), ("expected_order", "expected", 0), ("fixation_order", "fixations", 0),
    ("order_as_expected", "order ok", 0), ("fix_dist_first", "fix. dist. 1st gate", 3),
    ("fix_dist_second", "fix. dist. 2nd gate", 3), ("fixations_between", "between (<= half gate width)", 0),
    ("lead_first_s", "lead 1st (s)", 2), ("lead_second_s", "lead 2nd (s)", 2),
    ("gates_passed", "gates passed", 0), ("saccades", "saccades", 0),
    ("min_obstacle_distance", "min. obst. dist.", 3), ("terminal_error", "terminal error", 4),
    ("cost", "cost", 4), ("still_eye_cost", "still-eye cost", 4),
]


def scene_row(name: str, cfg: dict, summary: dict) -> dict:
    """The scene table's row: order, fixation places, gaze-hand timing, passing, errors."""
    expected = expected_order(cfg)
    order = list(summary["fixation_order"] or [])
    while order and order[0] == "start":  # the initial fixation at the start point
        order.pop(0)
    first, second = expected[0].split("_")[0], expected[1].split("_")[0]
    half, dist, lead = gate_half_widths(cfg), gate_fixation_distances(summary), summary["gaze_lead_s"]
    return {
        "scene": name, "first_gate": first,
        "expected_order": ">".join(SHORT[x] for x in expected),
        "fixation_order": ">".join(SHORT.get(x, x) for x in summary["fixation_order"]),
        "order_as_expected": order == expected,
        "fix_dist_first": dist[first], "fix_dist_second": dist[second], "half_width": min(half.values()),
        "fixations_between": all(dist[g] is not None and dist[g] <= half[g] for g in (first, second)),
        "lead_first_s": lead[first]["lead_s"], "lead_second_s": lead[second]["lead_s"],
        "gates_passed": all(summary["gates_passed"].values()), "saccades": summary["saccades"],
        "min_obstacle_distance": summary["min_obstacle_distance"]["value"],
        "terminal_error": max(summary["terminal_error"].values()), "cost": summary["cost"],
        "still_eye_cost": next((s["cost"] for s in summary.get("starts", []) if s["name"] == "plain"), None),
        "status": summary["status"],
    }


def scenes_report(out: Path) -> tuple[str, list[dict], list, dict]:
    """(markdown, csv rows, gallery entries, gallery options) of the scenes."""
    runs = sweep_runs(out)
    rows, entries = [], []
    for name, cfg, summary, arrays in runs:
        row = scene_row(name, cfg, summary)
        rows.append(row)
        lf, ls = lead_text(row["lead_first_s"]), lead_text(row["lead_second_s"])
        title = f"{name.split('_', 1)[0]} {name.split('_', 1)[-1].replace('_', ' ')}\n{row['fixation_order']}  lead {lf}/{ls} ms"
        entries.append((title, arrays, summary))
    cfg = runs[-1][1]
    note = (f"{sum(r['order_as_expected'] for r in rows)} of {len(rows)} scenes fixate in the expected order, "
            f"{sum(r['fixations_between'] for r in rows)} of {len(rows)} between each gate's obstacles; "
            f"tau = {cfg['horizon']['tau']} s, N = {cfg['horizon']['N']}.")
    gallery = {"suptitle": "the 12 scenes: hands (blue left, red right), gaze (dashed), fixations numbered; "
               "lead = gaze leaves a gate before its hand passes (1st/2nd gate)"}
    return markdown_table(rows, SCENE_COLUMNS) + "\n" + note + "\n", rows, entries, gallery


# ------------------------------------------------------------------ the regimes of section 4
# name -> (reference row, what the paper says, our rule for "reproduced")
REGIMES = {
    "sigma_h_zero": ("default", "sigma_h = 0: the eye only looks at the obstacles",
                     "no pursuit (< 0.02), every gate fixation between its obstacles"),
    "sigma_c_zero": ("default", "sigma_c = 0: gaze shifts pre-emptively, before the hand reaches the obstacles",
                     "gaze leaves both gates >= 0.1 s before their hands pass"),
    "sigma_c_large": ("default", "sigma_c > 0: gaze stays on the obstacles until the hand has passed",
                      "gaze leaves both gates < 0.1 s before their hands pass"),
    "sigma_h_pursuit": ("default", "sigma_h > 0: smooth pursuit of each hand near the obstacles",
                        "pursuit fraction >= 0.05"),
    "sigma_h_pursuit_latency": ("default", "sigma_h > 0 (and vision during slow eye movement): smooth pursuit",
                                "pursuit fraction >= 0.05"),
    "small_sigma_p": ("sigma_h_pursuit_latency", "small sigma_p: no smooth pursuit",
                      "pursuit fraction < 0.02 and below half its reference's"),
    "small_sigma_o": ("default", "small sigma_o: saccades inhibited",
                      "no gate fixated, at most one saccade (default: 3)"),
    "large_obstacle_weight": ("scene_03", "large obstacle weight: hands speed up between the obstacles",
                              "both hands faster at their gates than in the reference, by >= 1.3x their mean speed on average"),
    "small_obstacle_weight": ("scene_03", "small obstacle weight: shorter path, close to the obstacle",
                              "hand paths >= 0.5% shorter and a smaller obstacle distance than its reference"),
    "small_target_weight": ("default", "too small target weight: hands miss the target",
                            "terminal error >= 0.05"),
}
REFERENCE_TEXT = {"default": "(reference)", "scene_03": "(reference: scene 03, default weights)"}


def _leads(r):
    return [r["lead_right_s"], r["lead_left_s"]]


RULES = {
    "sigma_h_zero": lambda r, ref: r["pursuit_fraction"] < 0.02 and r["fixations_between"],
    "sigma_c_zero": lambda r, ref: all(v is not None and v >= 0.1 for v in _leads(r)),
    "sigma_c_large": lambda r, ref: all(v is not None and v < 0.1 for v in _leads(r)),
    "sigma_h_pursuit": lambda r, ref: r["pursuit_fraction"] >= 0.05,
    "sigma_h_pursuit_latency": lambda r, ref: r["pursuit_fraction"] >= 0.05,
    "small_sigma_p": lambda r, ref: r["pursuit_fraction"] < 0.02 and r["pursuit_fraction"] < 0.5 * ref["pursuit_fraction"],
    "small_sigma_o": lambda r, ref: ("L" not in r["fixation_order"] and "R" not in r["fixation_order"]
                                     and r["saccades"] <= 1 < ref["saccades"]),
    "large_obstacle_weight": lambda r, ref: (None not in (r["speed_ratio_right"], r["speed_ratio_left"])
                                             and 0.5 * (r["speed_ratio_right"] + r["speed_ratio_left"]) >= 1.3
                                             and r["speed_ratio_right"] > ref["speed_ratio_right"]
                                             and r["speed_ratio_left"] > ref["speed_ratio_left"]),
    "small_obstacle_weight": lambda r, ref: (r["hand_path_length"] < 0.995 * ref["hand_path_length"]
                                             and r["min_obstacle_distance"] < ref["min_obstacle_distance"]),
    "small_target_weight": lambda r, ref: r["terminal_error"] >= 0.05,
}

REGIME_COLUMNS = [
    ("regime", "regime", 0), ("paper", "paper (section 4)", 0), ("fixation_order", "fixations", 0),
    ("saccades", "saccades", 0), ("pursuit_fraction", "pursuit fraction", 2),
    ("leads", "gaze lead R/L (ms)", 0), ("min_obstacle_distance", "min. obstacle dist.", 4),
    ("speeds", "hand speed at gate / mean, R/L", 0), ("hand_path_length", "hand path", 3),
    ("gates_passed", "gates passed", 0),
    ("terminal_error", "terminal error", 4), ("reference", "vs", 0), ("rule", "our test", 0),
    ("reproduced", "reproduced", 0),
]


def regime_row(name: str, cfg: dict, summary: dict, arrays: dict) -> dict:
    lead, speed = summary["gaze_lead_s"], summary["hand_speed_between_obstacles"]
    half, dist = gate_half_widths(cfg), gate_fixation_distances(summary)
    gate_fix = [f for f in summary["fixations"] if f["label"].endswith("_gate")]
    return {
        "regime": name,
        "fixation_order": ">".join(SHORT.get(x, x) for x in summary["fixation_order"]) or "-",
        "saccades": summary["saccades"], "pursuit_fraction": summary["pursuit_fraction"],
        "lead_right_s": lead["right"]["lead_s"], "lead_left_s": lead["left"]["lead_s"],
        "fixations_between": bool(gate_fix) and all(dist[g] is None or dist[g] <= half[g] for g in half),
        "min_obstacle_distance": summary["min_obstacle_distance"]["value"],
        "hand_path_length": hand_path_length(arrays),
        "speed_ratio_right": speed["right"]["ratio"], "speed_ratio_left": speed["left"]["ratio"],
        "gates_passed": all(summary["gates_passed"].values()),
        "terminal_error": max(summary["terminal_error"].values()),
        "tunnelling": summary["max_hand_step"]["tunnelling"], "cost": summary["cost"], "status": summary["status"],
    }


def regimes_report(out: Path) -> tuple[str, list[dict], list, dict]:
    """(markdown, csv rows, gallery entries, gallery options) of the regimes against their references."""
    runs = sweep_runs(out)
    rows = {name: regime_row(name, cfg, summary, arrays) for name, cfg, summary, arrays in runs}
    missing = sorted({REGIMES[n][0] for n in rows if n in REGIMES} - set(rows))
    if missing:
        raise ConfigError(f"configs: the regimes' references {', '.join(missing)} are not cells of the sweep")
    table_rows, entries = [], []
    for name, cfg, summary, arrays in runs:
        r = dict(rows[name])
        r["leads"] = f"{lead_text(r['lead_right_s'])}/{lead_text(r['lead_left_s'])}"
        r["speeds"] = f"{fmt(r['speed_ratio_right'], 2)}/{fmt(r['speed_ratio_left'], 2)}"
        if name in REGIMES:
            ref_name, paper, rule = REGIMES[name]
            r.update(paper=paper, rule=rule, reference=ref_name, reproduced=RULES[name](rows[name], rows[ref_name]))
        else:
            r.update(paper=REFERENCE_TEXT.get(name, "(reference)"), rule="", reference="", reproduced=None)
        table_rows.append(r)
        entries.append((f"{name}\n{r['fixation_order']}  pursuit {r['pursuit_fraction']:.2f}", arrays, summary))
    regimes = [r for r in table_rows if r["regime"] in REGIMES]
    cfg = runs[-1][1]
    note = (f"{sum(r['reproduced'] for r in regimes)} of {len(regimes)} regimes show what the paper describes "
            f"(rule in `our test`); tau = {cfg['horizon']['tau']} s, N = {cfg['horizon']['N']}.")
    csv_rows = [{k: v for k, v in r.items() if k not in ("leads", "speeds")} for r in table_rows]
    return markdown_table(table_rows, REGIME_COLUMNS) + "\n" + note + "\n", csv_rows, entries, {}


def dense_report(out: Path) -> tuple[str, list[dict], list, dict]:
    """(markdown, csv rows, no gallery) of the dense check (sweep job dense): every cell's dense.json."""
    from .dense import dense_markdown
    from .table import read_table

    table = read_table(out)
    _check_complete(out, table)
    rows = []
    for _, row in table.iterrows():
        check = json.loads((out / row["run"] / "dense.json").read_text())
        rows.append(dict(check, scene=row["config"] if "config" in table.columns else row["label"]))
    csv_rows = [{"scene": r["scene"], "search_cost": r["search"]["cost"],
                 "dense_cost": None if r["dense"] is None else r["dense"]["cost"], "excess": r["excess"],
                 "passes": r["search"]["passes"], "cheapest_not_passing": r["cheapest_not_passing"], "ok": r["ok"]}
                for r in rows]
    return dense_markdown(rows), csv_rows, [], {}


# ------------------------------------------------------------------ correlated uncertainty
GATE_OBSTACLES = {"left": (0, 1), "right": (2, 3)}  # indices into layout.OBSTACLES and ELEMENT_OF_OBSTACLE
CORRELATED_COLUMNS = [
    ("case", "case", 0), ("order", "fixation order", 0),
    ("right_from_midpoint", "1st gate: fix. from midpoint", 3),
    ("right_from_nearer_obstacle", "from nearer obstacle", 3),
    ("right_obstacle_std_after", "obstacles' std after", 4),
    ("right_target_std_after", "target's std after", 4),
    ("left_from_midpoint", "2nd gate: fix. from midpoint", 3),
    ("left_obstacle_std_after", "obstacles' std after", 4),
    ("right_lead_s", "lead 1st (s)", 2), ("left_lead_s", "lead 2nd (s)", 2),
    ("saccades", "saccades", 0), ("cost", "cost", 4),
]


def std_at(arrays: dict, k: int, element: int) -> float:
    """The larger standard deviation of an element's two coordinates at step k."""
    v = arrays["variance"][k, 2 * element:2 * element + 2]
    return float(np.sqrt(np.max(v)))


def correlated_row(name: str, summary: dict, arrays: dict) -> dict:
    """A case's row: per gate, its longest fixation's distance from the gate's midpoint and from
    its nearer obstacle, the stds of both obstacles and of the target when the gaze leaves it (what
    one fixation told about the elements it did not fixate), and the gaze lead."""
    mean = arrays["mean"]
    row = {"case": name, "order": " > ".join(summary["fixation_order"] or []), "cost": summary["cost"],
           "saccades": summary["saccades"], "status": summary["status"]}
    fix = summary["fixations"]
    for gate, (a, b) in GATE_OBSTACLES.items():
        ia, ib = layout.OBSTACLES[a], layout.OBSTACLES[b]
        pa, pb = mean[0, ia:ia + 2], mean[0, ib:ib + 2]
        on_gate = [f for f in fix if f["label"] == f"{gate}_gate"]
        if on_gate:
            f = max(on_gate, key=lambda f: f["duration_s"])
            p = np.array([f["x"], f["y"]])
            row[f"{gate}_from_midpoint"] = float(np.linalg.norm(p - 0.5 * (pa + pb)))
            row[f"{gate}_from_nearer_obstacle"] = float(min(np.linalg.norm(p - pa), np.linalg.norm(p - pb)))
            k = int(f["end_index"])
            ea, eb = layout.ELEMENT_OF_OBSTACLE[a], layout.ELEMENT_OF_OBSTACLE[b]
            row[f"{gate}_obstacle_std_after"] = [std_at(arrays, k, ea), std_at(arrays, k, eb)]
            row[f"{gate}_target_std_after"] = std_at(arrays, k, layout.ELEMENT_OF_TARGET)
        row[f"{gate}_lead_s"] = (summary["gaze_lead_s"] or {}).get(gate, {}).get("lead_s")
    row["target_std_start"] = std_at(arrays, 0, layout.ELEMENT_OF_TARGET)
    return row


def correlated_report(out: Path) -> Report:
    """The correlated cases (sweeps/correlated.yaml): the table (markdown, CSV and JSON, one row per
    cell, named by its config entry) and the xy plane of each case, `correlated_<case>.png`."""
    runs = sweep_runs(out)
    rows = [correlated_row(name, summary, arrays) for name, _, summary, arrays in runs]
    figures = {f"correlated_{name}": (arrays, summary) for name, _, summary, arrays in runs}
    return Report(markdown_table(rows, CORRELATED_COLUMNS), rows, figures=figures, json_rows=rows)


# ------------------------------------------------------------------ the time step (sweeps/tau.yaml)
TAU_RATIO, TAU_LEAD_TOL = 1.8, 0.03  # the convergence criteria: cost differences shrink >= 1.8x per halving; leads in 0.03 s
TAU_COLUMNS = [("tau", "tau [s]", 0), ("N", "N", 0), ("cost_text", "cost", 0), ("order_text", "order", 0),
               ("leads", "lead left / right [s]", 0),
               ("saccade_text", "saccades: duration [ms] / peak speed [scene widths/s]", 0)]


def tau_row(cfg: dict, summary: dict) -> dict:
    """One time step's plan: cost, fixation order, gaze leads and its saccades (duration, peak speed)."""
    lead = summary["gaze_lead_s"]
    return {"tau": cfg["horizon"]["tau"], "N": cfg["horizon"]["N"], "cost": summary["cost"], "status": summary["status"],
            "order": list(summary["fixation_order"] or []),
            "lead_s": {g: (lead.get(g) or {}).get("lead_s") for g in ("left", "right")},
            "saccades": [{"start_s": s["start_s"], "duration_s": s["end_s"] - s["start_s"],
                          "peak_speed": s["peak_speed"], "amplitude": s["amplitude"]} for s in summary["saccade_list"]]}


def tau_criteria(rows: list[dict]) -> dict:
    """The convergence criteria over rows from the coarsest tau to the finest: the successive cost
    differences shrink by >= TAU_RATIO per step of tau, the same fixation order at every tau, and
    the leads at the two finest taus within TAU_LEAD_TOL (a missing lead: an infinite gap)."""
    diffs = [abs(a["cost"] - b["cost"]) for a, b in zip(rows, rows[1:])]
    ratios = [d0 / d1 if d1 > 0 else math.inf for d0, d1 in zip(diffs, diffs[1:])]
    same_order = all(r["order"] == rows[0]["order"] for r in rows)
    a, b = rows[-2]["lead_s"], rows[-1]["lead_s"]
    lead_gap = max(abs(a[g] - b[g]) if a[g] is not None and b[g] is not None else math.inf for g in a)
    out = {"cost_differences": diffs, "ratios": ratios, "ratios_ok": all(r >= TAU_RATIO for r in ratios),
           "same_order": same_order, "finest_lead_gap_s": lead_gap, "leads_ok": lead_gap <= TAU_LEAD_TOL}
    out["ok"] = out["ratios_ok"] and out["same_order"] and out["leads_ok"]
    return out


def tau_rows(out: Path) -> list[dict]:
    """The rows of a time-step sweep, coarsest tau first; its cells must span one horizon."""
    rows = sorted((tau_row(cfg, summary) for _, cfg, summary, _ in sweep_runs(out)), key=lambda r: -r["tau"])
    if len({r["tau"] for r in rows}) < 2:
        raise ConfigError("axes.horizon.tau: the tau report needs at least two different time steps")
    horizons = {round(r["tau"] * r["N"], 9) for r in rows}
    if len(horizons) > 1:
        raise ConfigError("axes.horizon.N: the tau report needs one horizon N * tau at every tau, got "
                          + ", ".join(f"{h:g} s" for h in sorted(horizons)))
    return rows


def _met(ok: bool) -> str:
    return "met" if ok else "**not met**"


def tau_markdown(rows: list[dict], crit: dict) -> str:
    """The README's tau table and the criteria, one line each, with their numbers."""
    table = []
    for r in rows:
        table.append({"tau": f"{r['tau']:g}", "N": r["N"], "cost_text": f"{r['cost']:.6f}",
                      "order_text": " > ".join(SHORT.get(x, x) for x in r["order"]) or "-",
                      "leads": " / ".join("-" if r["lead_s"][g] is None else f"{r['lead_s'][g]:.2f}" for g in ("left", "right")),
                      "saccade_text": ", ".join(f"{1000 * s['duration_s']:.0f} / {s['peak_speed']:.1f}" for s in r["saccades"]) or "-"})
    ratios = ", ".join(f"{x:.2f}x" for x in crit["ratios"]) or "none (fewer than three taus)"
    order = " > ".join(SHORT.get(x, x) for x in rows[0]["order"])
    lines = [
        f"Criteria: the successive cost differences ({', '.join(f'{d:.1e}' for d in crit['cost_differences'])}) "
        f"shrink by {ratios} per halving (>= {TAU_RATIO}x each: {_met(crit['ratios_ok'])}); "
        f"the fixation order is the same at every tau ({order if crit['same_order'] else 'it differs'}: "
        f"{_met(crit['same_order'])}); the leads at {rows[-2]['tau']:g} and {rows[-1]['tau']:g} s differ by "
        f"{crit['finest_lead_gap_s']:.3f} s (<= {TAU_LEAD_TOL}: {_met(crit['leads_ok'])}).",
        f"Converged: {'yes' if crit['ok'] else '**no**'} (horizon {rows[0]['tau'] * rows[0]['N']:g} s).",
    ]
    return markdown_table(table, TAU_COLUMNS) + "\n" + "\n\n".join(lines) + "\n"


def tau_report(out: Path) -> Report:
    """The time-step sweep's table and convergence criteria (markdown and CSV, no gallery)."""
    rows = tau_rows(out)
    crit = tau_criteria(rows)
    csv_rows = [{"tau": r["tau"], "N": r["N"], "cost": r["cost"], "status": r["status"], "order": ">".join(r["order"]),
                 "lead_left_s": r["lead_s"]["left"], "lead_right_s": r["lead_s"]["right"],
                 "saccade_durations_s": " ".join(f"{s['duration_s']:.4f}" for s in r["saccades"]),
                 "saccade_peak_speeds": " ".join(f"{s['peak_speed']:.4f}" for s in r["saccades"])} for r in rows]
    return Report(tau_markdown(rows, crit), csv_rows)


# the results page (beside the README) whose table each report's markdown replaces, between
# <!-- NAME-table:begin/end -->
DOCS_TABLES = {"scenes": "docs/results/scenes.md", "regimes": "docs/results/regimes.md",
               "dense": "docs/results/optimality.md", "correlated": "docs/results/correlated.md",
               "tau": "docs/results/time-step.md"}
REPORTS = {"scenes": scenes_report, "regimes": regimes_report, "dense": dense_report,
           "correlated": correlated_report, "tau": tau_report}


def write_report(out: str | Path, docs: bool = False, readme: str | Path = "README.md") -> list[str]:
    """Write the report the sweep's spec names (`report`); returns what was written, one line each."""
    out = Path(out)
    try:
        meta = json.loads((out / "sweep.json").read_text())
    except (OSError, ValueError):
        raise ConfigError(f"dir: {out} is not a sweep's directory (no sweep.json)")
    name = meta.get("report")
    if name not in REPORTS:
        raise ConfigError(f"report: the sweep's spec names no report (expected report: {' | '.join(REPORTS)})")
    report = Report(*REPORTS[name](out))
    if report.figures:
        from ..analysis.plots import plot_plane
    md, entries = report.markdown, report.gallery
    readme = Path(readme)
    targets = [out] + ([readme.parent / "docs" / "figures"] if docs else [])
    lines = [md.rstrip().splitlines()[-1]]
    for d in targets:
        if entries:
            draw_gallery(entries, d / f"{name}.png", **(report.gallery_options or {}))
        for stem, (arrays, metrics) in (report.figures or {}).items():
            plot_plane(arrays, metrics, d / f"{stem}.png", formats=("png",))
        write_text(d / f"{name}.md", md)
        write_text(d / f"{name}.csv", csv_text(report.rows))
        kinds = (("png",) if entries else ()) + ("md", "csv")
        if report.json_rows is not None:
            write_text(d / f"{name}.json", json.dumps(report.json_rows, indent=1))
            kinds += ("json",)
        lines.append(f"wrote {', '.join(str(d / f'{name}.{x}') for x in kinds)}"
                     + (f" and {len(report.figures)} plane figures" if report.figures else ""))
    if docs and name in DOCS_TABLES:
        page = readme.parent / DOCS_TABLES[name]
        update_readme(page, f"{name}-table", md)
        lines.append(f"updated the {name} table in {page}")
    return lines
