"""Command-line entry points: `eyehand-solve` and `eyehand-compare`.

User mistakes (config errors, unreadable files) end with one line `error: ...` and exit code 2;
no traceback.  Anything else is a bug and shows its traceback.
"""
from __future__ import annotations

import argparse
import sys

from .config import ConfigError, load_config
from .solvers.common import NLP_SOLVERS, SOLVERS

EXIT_USAGE = 2


def _common_parser(prog: str, description: str) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description=description)
    ap.add_argument("--config", required=True, help="YAML config file (see configs/default.yaml)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config key, e.g. --set horizon.N=100 (repeatable)")
    ap.add_argument("--out", default=None, help="output directory (default: runs/<config name>-<timestamp>)")
    ap.add_argument("--quiet", action="store_true", help="no iteration table")
    return ap


def _load(args) -> dict:
    overrides = list(args.overrides)
    if getattr(args, "solver", None):
        overrides.append(f"solver.name={args.solver}")
    if getattr(args, "quiet", False):
        overrides.append("solver.verbose=0")
    cfg = load_config(args.config, overrides)
    if args.out is not None:
        cfg["output"]["dir"] = args.out
    return cfg


def solve_main(argv=None) -> int:
    ap = _common_parser("eyehand-solve", "Solve the eye-hand belief-space problem of a config and write the results.")
    ap.add_argument("--solver", choices=SOLVERS, default=None,
                    help="solver (default: the config's solver.name)")
    ap.add_argument("--animate", action="store_true", help="also write the animation (GIF, or MP4 with ffmpeg)")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    args = ap.parse_args(argv)
    try:
        cfg = _load(args)
        if args.animate:
            cfg["output"]["animate"] = True
        if args.no_figures:
            cfg["output"]["figures"] = False
        from .pipeline import run_solve

        run = run_solve(cfg, args.config)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {run.out_dir}/summary.json, solution.npz, config.yaml")
    return 0 if run.result.converged else 1


def compare_main(argv=None) -> int:
    ap = _common_parser("eyehand-compare", "Solve with DDP and with Ipopt from the same start and compare the solutions.")
    ap.add_argument("--solvers", nargs="+", choices=NLP_SOLVERS, default=["ipopt"],
                    help="NLP solvers to compare with (default: ipopt)")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold NLP solves; only KKT check and polish")
    args = ap.parse_args(argv)
    try:
        cfg = _load(args)
        from .pipeline import run_compare

        report = run_compare(cfg, args.config, solvers=tuple(args.solvers), cold=not args.no_cold)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_USAGE
    return 0 if report.get("agree") else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(solve_main())
