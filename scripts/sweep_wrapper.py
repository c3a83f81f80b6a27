"""The body of scripts/solve_scenes.py, solve_regimes.py and solve_correlated.py: a sweep spec of
sweeps/, run with --resume into --out (--set: overrides of every cell), then its report."""
import argparse
from pathlib import Path

from eyehand_casadi.cli import sweep_main

ROOT = Path(__file__).resolve().parent.parent


def run(kind: str, argv) -> int:
    ap = argparse.ArgumentParser(description=f"Solve sweeps/{kind}.yaml with eyehand-sweep and write its report.")
    ap.add_argument("--out", default=f"runs/{kind}")
    ap.add_argument("--docs", action="store_true", help="also docs/figures/ and the README's table")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override of every cell (eyehand-sweep --set)")
    ap.add_argument("--workers", default=None)
    ap.add_argument("--scheduler", default=None)
    args = ap.parse_args(argv)
    extra = (["--workers", args.workers] if args.workers else []) + (["--scheduler", args.scheduler] if args.scheduler else [])
    extra += [a for t in args.set for a in ("--set", t)]
    code = sweep_main([str(ROOT / "sweeps" / f"{kind}.yaml"), "--out", args.out, "--resume"] + extra)
    if code not in (0, 1):
        return code
    report = sweep_main(["report", args.out] + (["--docs", "--readme", str(ROOT / "README.md")] if args.docs else []))
    return report or code  # the report's error, else the sweep's 1 when a cell did not converge
