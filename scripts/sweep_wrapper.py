"""The body of scripts/solve_scenes.py, solve_regimes.py and solve_correlated.py: a sweep spec of
sweeps/, run with --resume into --out (--set: overrides of every cell), then its report;
run_spec: the same for a spec written by a script (tau_convergence.py)."""
import argparse
import tempfile
from pathlib import Path

import yaml

from eyehand_casadi.cli import sweep_main

ROOT = Path(__file__).resolve().parent.parent


def sweep_and_report(spec_path, out: str, docs: bool = False, workers=None, scheduler=None, sets=()) -> int:
    """`eyehand-sweep SPEC --out OUT --resume [--set ...]`, then `eyehand-sweep report OUT [--docs]`:
    the sweep's error, else the report's, else the sweep's 1 when a cell did not converge."""
    extra = (["--workers", str(workers)] if workers else []) + (["--scheduler", scheduler] if scheduler else [])
    extra += [a for t in sets for a in ("--set", t)]
    code = sweep_main([str(spec_path), "--out", out, "--resume"] + extra)
    if code not in (0, 1):
        return code
    report = sweep_main(["report", out] + (["--docs", "--readme", str(ROOT / "README.md")] if docs else []))
    return report or code


def run_spec(spec: dict, name: str, out: str, docs: bool = False, workers=None, scheduler=None) -> int:
    """sweep_and_report of a spec given as a mapping (its file names absolute)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{name}.yaml"
        path.write_text(yaml.safe_dump(spec, sort_keys=False))
        return sweep_and_report(path, out, docs, workers, scheduler)


def run(kind: str, argv) -> int:
    ap = argparse.ArgumentParser(description=f"Solve sweeps/{kind}.yaml with eyehand-sweep and write its report.")
    ap.add_argument("--out", default=f"runs/{kind}")
    ap.add_argument("--docs", action="store_true", help="also docs/figures/ and the table of its docs/results/ page")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override of every cell (eyehand-sweep --set)")
    ap.add_argument("--workers", default=None)
    ap.add_argument("--scheduler", default=None)
    args = ap.parse_args(argv)
    return sweep_and_report(ROOT / "sweeps" / f"{kind}.yaml", args.out, args.docs, args.workers, args.scheduler, args.set)
