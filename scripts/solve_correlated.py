#!/usr/bin/env python3
"""What the model predicts with correlated uncertainty: rigid gates and an uncertain registration.

    python scripts/solve_correlated.py [--out DIR] [--set KEY=VALUE ...] [--docs]

Solves (eyehand-solve's pipeline: the gaze-schedule search and DDP, belief full) five cases on
the grid of configs/scenes/rigid_gates.yaml (tau = 0.04 s, N = 75):

* wide gates (obstacles 0.10 apart), independent obstacles: the prior variance and drift of each
  obstacle coordinate as in rigid_gates.yaml, none of it shared;
* wide gates, rigid (configs/scenes/rigid_gates.yaml): nine tenths of it shared within each gate;
* the default's narrow gates (0.04 apart), independent and rigid;
* the default's narrow gates with an uncertain registration (configs/scenes/scene_offset.yaml).

For each: the fixations (place, nearest element and its distance, duration), the distance of each
gate fixation from the gate's midpoint and from its nearer obstacle, the order, the gaze leads and
the standard deviations of both obstacles of each gate and of the target when the gaze leaves a
gate (what one fixation told about the elements it did not fixate).  Writes `correlated.md`,
`correlated.json` and one plane figure per case to --out (default runs/correlated); with --docs the
figures go to docs/figures/correlated_<case>.png and the table into README.md between
`<!-- correlated-table:begin -->` and `<!-- correlated-table:end -->`.
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from eyehand_casadi.config import ConfigError, load_config
from eyehand_casadi.io import write_bytes_atomic
from eyehand_casadi.model import layout
from eyehand_casadi.pipeline import run_solve

ROOT = Path(__file__).resolve().parent.parent
RIGID = ROOT / "configs" / "scenes" / "rigid_gates.yaml"
OFFSET = ROOT / "configs" / "scenes" / "scene_offset.yaml"
NARROW = ["scene.gates.left=[[0.42, 0.7], [0.46, 0.7]]", "scene.gates.right=[[0.63, 0.4], [0.67, 0.4]]"]
# The rigid scene's variances, none shared: the same total prior variance and drift per coordinate.
INDEPENDENT = ["prior.obstacle_variance=1e-3", "prior.gate_offset_variance=0", "model.sigma_c=0.001",
               "model.sigma_gate=0"]
CASES = [
    ("wide_independent", RIGID, INDEPENDENT),
    ("wide_rigid", RIGID, []),
    ("narrow_independent", RIGID, NARROW + INDEPENDENT),
    ("narrow_rigid", RIGID, NARROW),
    ("narrow_scene_offset", OFFSET, []),
]
GATE_OBSTACLES = {"left": (0, 1), "right": (2, 3)}  # indices into layout.ELEMENT_OF_OBSTACLE


def std_at(arrays: dict, k: int, element: int) -> float:
    """The larger standard deviation of an element's two coordinates at step k."""
    v = arrays["variance"][k, 2 * element:2 * element + 2]
    return float(np.sqrt(np.max(v)))


def case_row(name: str, summary: dict, arrays: dict) -> dict:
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


def fmt(v, d=3):
    if v is None:
        return "-"
    if isinstance(v, list):
        return "/".join(f"{x:.{d}f}" for x in v)
    if isinstance(v, float):
        return f"{v:.{d}f}"
    return str(v)


def markdown(rows: list[dict]) -> str:
    cols = [("case", "case", 0), ("order", "fixation order", 0),
            ("right_from_midpoint", "1st gate: fix. from midpoint", 3),
            ("right_from_nearer_obstacle", "from nearer obstacle", 3),
            ("right_obstacle_std_after", "obstacles' std after", 4),
            ("right_target_std_after", "target's std after", 4),
            ("left_from_midpoint", "2nd gate: fix. from midpoint", 3),
            ("left_obstacle_std_after", "obstacles' std after", 4),
            ("right_lead_s", "lead 1st (s)", 2), ("left_lead_s", "lead 2nd (s)", 2),
            ("saccades", "saccades", 0), ("cost", "cost", 4)]
    lines = ["| " + " | ".join(h for _, h, _ in cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for r in rows:
        lines.append("| " + " | ".join(fmt(r.get(k), d) for k, _, d in cols) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "runs" / "correlated"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--docs", action="store_true")
    args = ap.parse_args(argv)
    out = Path(args.out)
    rows, t0 = [], time.perf_counter()
    for name, path, sets in CASES:
        try:
            cfg = load_config(path, sets + list(args.set) + [f"output.dir={out / name}", "solver.verbose=0"])
        except ConfigError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        run = run_solve(cfg, str(path), echo=lambda m: None)
        arrays = dict(np.load(run.out_dir / "solution.npz"))
        rows.append(case_row(name, run.summary, arrays))
        print(f"{name:22s} {rows[-1]['order']:40s} cost {run.summary['cost']:.5f} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    table = markdown(rows)
    print(table)
    write_bytes_atomic(out / "correlated.md", table.encode())
    write_bytes_atomic(out / "correlated.json", json.dumps(rows, indent=1).encode())
    if args.docs:
        figs = ROOT / "docs" / "figures"
        figs.mkdir(parents=True, exist_ok=True)
        for name, _, _ in CASES:
            shutil.copyfile(out / name / "plane.png", figs / f"correlated_{name}.png")
        readme = ROOT / "README.md"
        src = readme.read_text()
        pat = re.compile(r"(<!-- correlated-table:begin -->\n)(.*?)(<!-- correlated-table:end -->)", re.S)
        if not pat.search(src):
            print("error: README.md has no <!-- correlated-table:begin/end --> markers", file=sys.stderr)
            return 2
        write_bytes_atomic(readme, pat.sub(lambda m: m.group(1) + table + m.group(3), src, count=1).encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
