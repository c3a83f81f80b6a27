"""Writing a sweep's report (`eyehand-sweep report DIR`): the engine's half.  The report itself (its
rows, its markdown, its gallery entries) comes from the registry (sweep/registry.py), where the
studies register theirs; here: reading the cells' runs (`sweep_runs`), the table helpers, the
xy-plane gallery, and `write_report`, which writes `<name>.md`, `<name>.csv` (and `<name>.png`,
`<name>.json`, the plane figures) into the sweep's directory, and with docs=True also into
docs/figures/ beside the README and the markdown table between `<!-- <name>-table:begin -->` and
`:end -->` of the README, for the reports the study lists in its `tables`.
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

from .. import runs
from ..analysis.metrics import analyse
from ..config import ConfigError, load_config
from ..io import atomic_write
from ..model import layout
from .registry import registry
from .table import read_table

SHORT = {"start": "S", "right_gate": "R", "left_gate": "L", "target": "T"}  # the fixation labels' one-letter names


def sweep_runs(out: Path) -> list[tuple[str, dict, dict, dict]]:
    """(name, config, summary, arrays) of every computed cell, in the table's order; the behaviour
    metrics are those of the current analysis code (a resumed run may predate a change to it)."""
    table = read_table(out)
    check_complete(out, table)
    out_runs = []
    for _, row in table.iterrows():
        d = out / row["run"]
        cfg = load_config(d / runs.CONFIG, run_directory=True)
        summary = runs.read_summary(d).data
        arrays = runs.read_run_solution(d)
        summary.update(analyse(arrays))
        name = row["config"] if "config" in table.columns and isinstance(row["config"], str) else row["label"]
        out_runs.append((name, cfg, summary, arrays))
    return out_runs


def check_complete(out: Path, table):
    bad = table[table["status"].isin(["error", "pending"])]
    if len(bad):
        r = bad.iloc[0]
        raise ConfigError(f"dir: {out}: cell {r['cell']} ({r['label']}) has status {r['status']} "
                          f"({r['error'] if isinstance(r['error'], str) else 'not computed'}); rerun it with --resume first")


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


def step_note(cells: list) -> str:
    """The time steps behind a report's rows, from each cell's summary.json: "tau = T s, N = n" when
    no cell was refined, else the search's step and the steps the reported plans are at (`tau`,
    `N`; the search's in `discretisation`: eyehand-solve refines the search's plans,
    docs/convergence.md), how many cells are at each, and how many met the refinement's rule."""
    steps, searched, converged, refined = {}, {}, 0, 0
    for _, _, summary, _ in cells:
        step, record = (summary["tau"], summary["N"]), summary.get("discretisation")
        steps[step] = steps.get(step, 0) + 1
        if record:
            refined += 1
            converged += bool(record.get("converged"))
            searched[(record["search_tau"], record["search_N"])] = True
        else:
            searched[step] = True
    if not refined:
        return ", ".join(f"tau = {t} s, N = {n}" for t, n in steps)
    search = ", ".join(f"tau {t} s (N {n})" for t, n in searched)
    at = ", ".join(f"tau {t} s (N {n}) in {k}" for (t, n), k in sorted(steps.items(), reverse=True))
    return (f"searched at {search}, the reported plans refined in the step (docs/convergence.md) to {at} "
            f"of {len(cells)} cells; the refinement's stopping rule met in {converged} of {refined}")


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


def write_report(out: str | Path, docs: bool = False, readme: str | Path = "README.md") -> list[str]:
    """Write the report the sweep's spec names (`report`); returns what was written, one line each."""
    out = Path(out)
    try:
        meta = json.loads((out / "sweep.json").read_text())
    except (OSError, ValueError):
        raise ConfigError(f"dir: {out} is not a sweep's directory (no sweep.json)")
    name = meta.get("report")
    reports = registry().reports
    if name not in reports:
        raise ConfigError(f"report: the sweep's spec names no report (expected report: {' | '.join(reports)})")
    report = Report(*reports[name](out))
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
    tables = registry().tables
    if docs and name in tables:
        page = readme.parent / tables[name]
        update_readme(page, f"{name}-table", md)
        lines.append(f"updated the {name} table in {page}")
    return lines
