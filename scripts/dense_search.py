#!/usr/bin/env python3
"""Check the default gaze-schedule search against a much denser one.

    python scripts/dense_search.py --config configs/default.yaml [--set KEY=VALUE ...] [--json FILE]

Runs the config's search, then a dense one that contains it (both gate orders and the target,
also gate-only and target-only orders; lead times from 0 to 1.6 s and target delays from -0.4 to
0.4 s, in 0.1 s steps, plus the config's own values), and prints both best costs and their
relative difference.  The default search is good enough when it is within 1% of the dense one.
"""
import argparse
import copy
import json
import sys
import time

from eyehand_casadi.config import ConfigError, load_config
from eyehand_casadi.pipeline import build, local_solver
from eyehand_casadi.search import build_starts, run_search

DENSE = {
    "orders": [["first_gate", "second_gate", "target"], ["second_gate", "first_gate", "target"],
               ["first_gate", "second_gate"], ["first_gate", "target"], ["target"]],
    "lead_times_s": [round(0.1 * i, 2) for i in range(17)],
    "target_delays_s": [round(0.1 * i, 2) for i in range(-4, 5)],
}


def dense_search_config(search_cfg: dict) -> dict:
    """The dense grid, united with the config's own orders and times (so it contains the default search)."""
    dense = copy.deepcopy(search_cfg)
    dense["orders"] = DENSE["orders"] + [o for o in search_cfg["orders"] if o not in DENSE["orders"]]
    for key in ("lead_times_s", "target_delays_s"):
        dense[key] = sorted(set(DENSE[key]) | set(search_cfg[key]))
    return dense


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/default.yaml")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    try:
        cfg = load_config(args.config, args.overrides + ["solver.verbose=0"])
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    problem, _ = build(cfg)
    solve = local_solver(cfg, problem)
    out = {}
    for label, search_cfg in (("default", cfg["search"]), ("dense", dense_search_config(cfg["search"]))):
        starts = build_starts(problem, search_cfg)
        print(f"{label} search: {len(starts)} starts")
        t0 = time.perf_counter()
        best, results = run_search(starts, solve, search_cfg["workers"], print)
        out[label] = {"starts": len(starts), "best_cost": results[best].cost, "best_start": starts[best].name,
                      "time_s": time.perf_counter() - t0}
    rel = (out["default"]["best_cost"] - out["dense"]["best_cost"]) / abs(out["dense"]["best_cost"])
    out["relative_excess"] = rel
    print(f"default search: {out['default']['starts']} starts, best {out['default']['best_cost']:.6g} "
          f"({out['default']['best_start']}), {out['default']['time_s']:.1f} s")
    print(f"dense search:   {out['dense']['starts']} starts, best {out['dense']['best_cost']:.6g} "
          f"({out['dense']['best_start']}), {out['dense']['time_s']:.1f} s")
    print(f"default best is {100 * rel:+.3f}% above the dense best: {'within' if rel <= 0.01 else 'NOT within'} 1%")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return 0 if rel <= 0.01 else 1


if __name__ == "__main__":
    sys.exit(main())
