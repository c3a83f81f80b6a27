#!/usr/bin/env python3
"""Solve the experiment's 12 gate arrangements and tabulate the behaviour.

    python scripts/solve_scenes.py [--scenes DIR] [--out DIR] [--set KEY=VALUE ...] [--docs]

Each configs/scenes/*.yaml is the default config with other gates (section 5 of the paper: 12
arrangements; here the right or the left gate lower, the gates low or high, on the hands' straight
paths or shifted left or right).  Every scene is solved with eyehand-solve's pipeline (the
gaze-schedule search and DDP), one after the other (the search itself uses the cores).  Written to
--out (default runs/scenes): one run directory per scene, `scenes.png` (a gallery of the xy plane,
like figure 1(b)), `scenes.md` and `scenes.csv` (the behaviour metrics).  With --docs the gallery
and the tables also go to docs/figures/ and the markdown table into README.md between
`<!-- scenes-table:begin -->` and `<!-- scenes-table:end -->`.

The expected fixation order comes from the geometry alone: the gate whose hand reaches it first on
the straight-line guess, then the other gate, then the target (paper, section 5).
"""
from __future__ import annotations

import argparse
import csv
import io
import math
import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from eyehand_casadi.config import ConfigError, load_config  # noqa: E402
from eyehand_casadi.model import layout  # noqa: E402

SHORT = {"start": "S", "right_gate": "R", "left_gate": "L", "target": "T"}


# ------------------------------------------------------------------ solving
def expected_order(cfg: dict) -> list[str]:
    """The gate whose hand reaches it first on the straight-line guess, the other gate, the target."""
    from eyehand_casadi.config import scene
    from eyehand_casadi.guesses import gate_midpoints, hand_paths

    sc = scene(cfg)
    h1, h2 = hand_paths(sc, cfg["horizon"]["N"])
    mid = gate_midpoints(sc)
    reach = {gate: int(np.argmax(path[:, 1] >= mid[gate][1])) for gate, path in (("left", h1), ("right", h2))}
    first, second = sorted(reach, key=reach.get)
    return [f"{first}_gate", f"{second}_gate", "target"]


def _same_config(a: dict, b: dict) -> bool:
    a, b = dict(a, output=None), dict(b, output=None)
    return a == b


def solve_config(path: Path | None, overrides: list[str], out_dir: Path, reuse: bool = False, echo=print):
    """Solve one config through the pipeline; returns (cfg, summary, arrays, expected_order).

    reuse: load the run in out_dir instead when it was made from the same resolved config.
    """
    import json

    import yaml

    from eyehand_casadi.pipeline import run_solve

    cfg = load_config(path, list(overrides) + [f"output.dir={out_dir}", "solver.verbose=0"])
    done = all((out_dir / f).is_file() for f in ("config.yaml", "summary.json", "solution.npz"))
    if not (reuse and done and _same_config(yaml.safe_load((out_dir / "config.yaml").read_text()), cfg)):
        run_solve(cfg, str(path) if path else None, echo=lambda m: None)
    summary = json.loads((out_dir / "summary.json").read_text())
    with np.load(out_dir / "solution.npz") as z:
        arrays = {k: z[k] for k in z.files}
    # the behaviour metrics of the current analysis code (a reused run may predate a change to it)
    from eyehand_casadi.analysis.metrics import analyse

    summary.update(analyse(arrays))
    return cfg, summary, arrays, expected_order(cfg)


def gate_half_widths(cfg: dict) -> dict[str, float]:
    out = {}
    for gate in ("left", "right"):
        (x1, y1), (x2, y2) = cfg["scene"]["gates"][gate]
        out[gate] = 0.5 * math.hypot(x2 - x1, y2 - y1)
    return out


def order_without_start(order: list[str]) -> list[str]:
    """The fixation order without the initial fixation at the start point (if the gaze stayed
    there at least the analysis' minimum fixation duration)."""
    out = list(order or [])
    while out and out[0] == "start":
        out.pop(0)
    return out


def gate_fixation_distances(summary: dict) -> dict[str, float | None]:
    """Per gate: the largest distance of a fixation labelled with that gate from its midpoint."""
    out = {}
    for gate in ("left", "right"):
        ds = [f["distance"] for f in summary["fixations"] if f["label"] == f"{gate}_gate"]
        out[gate] = max(ds) if ds else None
    return out


def behaviour_row(name: str, cfg: dict, summary: dict, expected: list[str]) -> dict:
    """The scene table's row: order, fixation places, gaze-hand timing, passing, errors."""
    order = order_without_start(summary["fixation_order"])
    first, second = expected[0].split("_")[0], expected[1].split("_")[0]
    half = gate_half_widths(cfg)
    dist = gate_fixation_distances(summary)
    lead = summary["gaze_lead_s"]
    within = all(dist[g] is not None and dist[g] <= half[g] for g in (first, second))
    return {
        "scene": name,
        "first_gate": first,
        "expected_order": ">".join(SHORT[x] for x in expected),
        "fixation_order": ">".join(SHORT.get(x, x) for x in summary["fixation_order"]),
        "order_as_expected": order == expected,
        "fix_dist_first": dist[first],
        "fix_dist_second": dist[second],
        "half_width": min(half.values()),
        "fixations_between": within,
        "lead_first_s": lead[first]["lead_s"],
        "lead_second_s": lead[second]["lead_s"],
        "gates_passed": all(summary["gates_passed"].values()),
        "saccades": summary["saccades"],
        "min_obstacle_distance": summary["min_obstacle_distance"]["value"],
        "terminal_error": max(summary["terminal_error"].values()),
        "cost": summary["cost"],
        "still_eye_cost": next((s["cost"] for s in summary.get("starts", []) if s["name"] == "plain"), None),
        "status": summary["status"],
    }


# ------------------------------------------------------------------ tables
def fmt(v, digits=3) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "**no**"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.{digits}f}"
    return str(v)


def markdown_table(rows: list[dict], columns: list[tuple[str, str, int]]) -> str:
    """columns: (key, header, digits)."""
    lines = ["| " + " | ".join(h for _, h, _ in columns) + " |",
             "|" + "|".join("---" for _ in columns) + "|"]
    for r in rows:
        lines.append("| " + " | ".join(fmt(r.get(k), d) for k, _, d in columns) + " |")
    return "\n".join(lines) + "\n"


def write_csv(rows: list[dict], path: Path):
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0].keys()), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    write_text(path, buf.getvalue())


def write_text(path: Path, text: str):
    from eyehand_casadi.io import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def update_readme(readme: Path, tag: str, text: str):
    """Replace what lies between <!-- {tag}:begin --> and <!-- {tag}:end --> in the README."""
    src = readme.read_text()
    pat = re.compile(rf"(<!-- {re.escape(tag)}:begin -->\n)(.*?)(<!-- {re.escape(tag)}:end -->)", re.S)
    if not pat.search(src):
        raise SystemExit(f"{readme}: markers <!-- {tag}:begin --> ... <!-- {tag}:end --> not found")
    write_text(readme, pat.sub(lambda m: m.group(1) + text + m.group(3), src, count=1))


SCENE_COLUMNS = [
    ("scene", "scene", 0), ("expected_order", "expected", 0), ("fixation_order", "fixations", 0),
    ("order_as_expected", "order ok", 0), ("fix_dist_first", "fix. dist. 1st gate", 3),
    ("fix_dist_second", "fix. dist. 2nd gate", 3), ("fixations_between", "between (<= half gate width)", 0),
    ("lead_first_s", "lead 1st (s)", 2), ("lead_second_s", "lead 2nd (s)", 2),
    ("gates_passed", "gates passed", 0), ("saccades", "saccades", 0),
    ("min_obstacle_distance", "min. obst. dist.", 3), ("terminal_error", "terminal error", 4),
    ("cost", "cost", 4), ("still_eye_cost", "still-eye cost", 4),
]


# ------------------------------------------------------------------ gallery
def draw_scene(ax, arrays: dict, summary: dict, title: str, fovea: bool = True):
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
        c = cmap(i / max(1, len(fix) - 1))
        ax.plot([f["x"]], [f["y"]], "o", color=c, mec="black", mew=0.6, ms=6, zorder=5)
        ax.annotate(str(i + 1), (f["x"], f["y"]), xytext=(4, 3), textcoords="offset points", fontsize=6)
    ax.set_xlim(0.15, 0.85)
    ax.set_ylim(0.0, 1.0)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=7)


def draw_gallery(entries: list[tuple[str, dict, dict]], path: Path, ncols: int = 4, suptitle: str = ""):
    """entries: (title, arrays, summary).  Writes one PNG, atomically."""
    from eyehand_casadi.analysis.plots import new_figure, save_figure

    n = len(entries)
    nrows = max(1, math.ceil(n / ncols))
    fig = new_figure((2.3 * ncols, 3.1 * nrows))
    for k, (title, arrays, summary) in enumerate(entries):
        ax = fig.add_subplot(nrows, ncols, k + 1)
        draw_scene(ax, arrays, summary, title)
    if suptitle:
        fig.suptitle(suptitle, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path, ("png",))


def lead_text(v) -> str:
    return "-" if v is None else f"{1000 * v:.0f}"


# ------------------------------------------------------------------ main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default=str(ROOT / "configs" / "scenes"), help="directory of scene configs")
    ap.add_argument("--out", default="runs/scenes", help="output directory (runs, gallery, tables)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config key in every scene (e.g. horizon.tau=0.04)")
    ap.add_argument("--only", action="append", default=[], help="solve only scenes whose name contains this")
    ap.add_argument("--docs", action="store_true",
                    help="also write docs/figures/scenes.{png,md,csv} and the README's scenes table")
    ap.add_argument("--reuse", action="store_true",
                    help="reuse the runs already in --out that were solved from the same config (tables only)")
    args = ap.parse_args(argv)

    paths = sorted(Path(args.scenes).glob("[0-9][0-9]_*.yaml"))  # the 12 numbered scenes of the experiment
    if args.only:
        paths = [p for p in paths if any(s in p.stem for s in args.only)]
    if not paths:
        print(f"error: no scene configs in {args.scenes}", file=sys.stderr)
        return 2
    out = Path(args.out)
    rows, entries = [], []
    t_all = time.perf_counter()
    for p in paths:
        t0 = time.perf_counter()
        try:
            cfg, summary, arrays, expected = solve_config(p, args.overrides, out / p.stem, args.reuse)
        except ConfigError as e:
            print(f"error: {p.name}: {e}", file=sys.stderr)
            return 2
        row = behaviour_row(p.stem, cfg, summary, expected)
        rows.append(row)
        lf, ls = row["lead_first_s"], row["lead_second_s"]
        print(f"{p.stem:28s} {row['fixation_order']:12s} expected {row['expected_order']:8s} "
              f"{'ok ' if row['order_as_expected'] else 'NOT'} between {fmt(row['fixations_between'])} "
              f"leads {lead_text(lf)}/{lead_text(ls)} ms  passed {fmt(row['gates_passed'])}  "
              f"cost {row['cost']:.4f}  {time.perf_counter() - t0:.0f} s", flush=True)
        title = (f"{p.stem.split('_', 1)[0]} {p.stem.split('_', 1)[1].replace('_', ' ')}\n"
                 f"{row['fixation_order']}  lead {lead_text(lf)}/{lead_text(ls)} ms")
        entries.append((title, arrays, summary))
    n_ok = sum(r["order_as_expected"] for r in rows)
    n_between = sum(r["fixations_between"] for r in rows)
    tau, N = cfg["horizon"]["tau"], cfg["horizon"]["N"]
    note = (f"{n_ok} of {len(rows)} scenes fixate in the expected order, {n_between} of {len(rows)} "
            f"between each gate's obstacles; tau = {tau} s, N = {N}.")
    print(note + f"  ({time.perf_counter() - t_all:.0f} s in all)")

    table = markdown_table(rows, SCENE_COLUMNS)
    md = table + "\n" + note + "\n"
    targets = [out]
    if args.docs:
        targets.append(ROOT / "docs" / "figures")
    for d in targets:
        draw_gallery(entries, d / "scenes.png", suptitle="the 12 scenes: hands (blue left, red right), gaze (dashed), "
                     "fixations numbered; lead = gaze leaves a gate before its hand passes (1st/2nd gate)")
        write_text(d / "scenes.md", md)
        write_csv(rows, d / "scenes.csv")
        print(f"wrote {d / 'scenes.png'}, {d / 'scenes.md'}, {d / 'scenes.csv'}")
    if args.docs:
        update_readme(ROOT / "README.md", "scenes-table", md)
        print("updated the scenes table in README.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
