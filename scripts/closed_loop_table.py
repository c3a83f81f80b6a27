#!/usr/bin/env python3
"""The belief-space against certainty-equivalent table of eyehand-simulate runs, as markdown.

    python scripts/closed_loop_table.py RUN_DIR [RUN_DIR ...]

One row per run directory (its simulation.json): the config it ran, the policy, the trials, the
failure probability (a collision or a missed gate) of each planner with its 95% Wilson interval,
the paired difference belief - CE with Newcombe's interval, McNemar's exact p on the discordant
pairs, the collision probabilities and the filter's mean NEES (14 for a consistent filter).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import yaml

HEADER = ("| run | policy | trials | failure, belief space | failure, certainty equivalent | difference [95%] | "
          "McNemar p (discordant) | collision, belief / CE | NEES, belief / CE |\n|---|---|---|---|---|---|---|---|---|")


def _p(entry: dict) -> str:
    lo, hi = entry["ci95"]
    return f"{entry['p']:.3f} [{lo:.3f}, {hi:.3f}]"


def row(run_dir: Path) -> str:
    """The table row of one eyehand-simulate run directory."""
    report = json.loads((run_dir / "simulation.json").read_text())
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    b, c = report["planners"]["belief"], report["planners"]["certainty_equivalent"]
    f = report["paired"]["failure"]
    s = report["settings"]
    policy = s["policy"] + (f" every {s['replan_every']}" if s["policy"] == "replan" else "")
    grid = f"N = {cfg['horizon']['N']}, tau = {cfg['horizon']['tau']}"
    lo, hi = f["difference_ci95"]
    return (f"| {run_dir.name} ({grid}) | {policy} | {s['trials']} | {_p(b['failure'])} | {_p(c['failure'])} | "
            f"{f['difference']:+.3f} [{lo:+.3f}, {hi:+.3f}] | {f['mcnemar']['p_two_sided']:.2g} "
            f"({f['mcnemar']['b']} / {f['mcnemar']['c']}) | {b['collision']['p']:.3f} / {c['collision']['p']:.3f} | "
            f"{b['nees']['mean']:.1f} / {c['nees']['mean']:.1f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run directories of eyehand-simulate")
    args = ap.parse_args(argv)
    print(HEADER)
    for d in args.runs:
        print(row(d))
    return 0


if __name__ == "__main__":
    sys.exit(main())
