#!/usr/bin/env python3
"""Does the plan converge as the time step tau -> 0?  A thin wrapper over eyehand-sweep (sweeps/tau.yaml).

    python scripts/tau_convergence.py [--config FILE] [--taus 0.04 0.02 0.01 0.005] [--set KEY=VALUE ...]
                                      [--out runs/tau] [--docs] [--json FILE] [--workers K | --scheduler ADDRESS]

Writes a spec like sweeps/tau.yaml (job solve on the config, horizon.tau and horizon.N zipped,
N = round(horizon / tau) for the config's horizon N * tau, 3 s by default), runs it with
`eyehand-sweep SPEC --out DIR --resume` and writes its report (`eyehand-sweep report DIR [--docs]`:
tau.md, tau.csv; per tau the cost, fixation order, gaze leads and saccades, then the criteria of
studies/tau.py tau_criteria: successive cost differences shrink >= 1.8x per
halving, the same fixation order at every tau, the leads at the two finest taus within 0.03 s).
--json: the rows and the criteria.  Exit 0 when all three hold, 1 when not, 2 on bad input.
"""
import argparse
import sys
from pathlib import Path

from eyehand_casadi.config import ConfigError, load_config
from eyehand_casadi.io import write_json_atomic
from studies.tau import tau_criteria, tau_rows

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sweep_wrapper import ROOT, run_spec  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "default.yaml"))
    ap.add_argument("--taus", type=float, nargs="+", default=[0.04, 0.02, 0.01, 0.005])
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--out", default="runs/tau")
    ap.add_argument("--docs", action="store_true", help="also docs/figures/ and the tau table of docs/results/time-step.md")
    ap.add_argument("--json", default=None)
    ap.add_argument("--workers", default=None)
    ap.add_argument("--scheduler", default=None)
    args = ap.parse_args(argv)
    try:
        base = load_config(args.config, args.overrides)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if any(not tau > 0 for tau in args.taus):
        print("error: --taus: expected time steps > 0", file=sys.stderr)
        return 2
    horizon = base["horizon"]["N"] * base["horizon"]["tau"]
    taus = sorted(set(args.taus), reverse=True)
    # each cell the search at its own step alone, as sweeps/tau.yaml (eyehand-solve refines by default: docs/convergence.md)
    spec = {"job": "solve", "base": str(Path(args.config).resolve()), "set": ["horizon.refine_levels=0"] + args.overrides,
            "combine": "zip",
            "axes": {"horizon.tau": taus, "horizon.N": [int(round(horizon / tau)) for tau in taus]}, "report": "tau"}
    code = run_spec(spec, "tau", args.out, args.docs, args.workers, args.scheduler)
    if code not in (0, 1):  # the sweep's or the report's error (it printed it); 1: a cell did not converge
        return code
    rows = tau_rows(Path(args.out))
    crit = tau_criteria(rows)
    print((Path(args.out) / "tau.md").read_text(), end="")
    if args.json:
        write_json_atomic(Path(args.json), {"rows": rows, "criteria": crit})
    return 0 if crit["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
