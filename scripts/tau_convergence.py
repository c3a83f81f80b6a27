#!/usr/bin/env python3
"""Does the plan converge as the time step tau -> 0?

    python scripts/tau_convergence.py [--config FILE] [--taus 0.04 0.02 0.01 0.005] [--set KEY=VALUE ...] [--json FILE]

Solves the config's scene with its search at each tau (N = horizon / tau, the same 3 s) and
prints, per tau: the best plan's cost, the fixation order, the gaze leads, and its saccades'
durations and peak speeds; then the convergence criteria: successive cost differences shrink by
at least 1.8x per halving, the same fixation order at every tau, and the leads at the two finest
taus within 0.03 s.  Exit 0 when all three hold.
"""
import argparse
import json
import sys
from pathlib import Path

from eyehand_casadi.analysis.metrics import analyse
from eyehand_casadi.config import ConfigError, load_config
from eyehand_casadi.pipeline import build, solution_arrays, solve_plan

RATIO, LEAD_TOL = 1.8, 0.03


def solve_at(path: str, overrides: list[str], tau: float) -> dict:
    base = load_config(path, overrides)
    horizon = base["horizon"]["N"] * base["horizon"]["tau"]
    cfg = load_config(path, overrides + [f"horizon.tau={tau}", f"horizon.N={int(round(horizon / tau))}",
                                         "solver.verbose=0"])
    problem, _ = build(cfg, echo=lambda m: None)
    plan = solve_plan(cfg, problem, echo=lambda m: None)
    m = analyse(solution_arrays(problem, plan.result))
    return {"tau": tau, "N": cfg["horizon"]["N"], "cost": plan.result.cost, "status": plan.result.status,
            "order": m["fixation_order"], "lead_s": {g: v["lead_s"] for g, v in m["gaze_lead_s"].items()},
            "saccades": [{"start_s": s["start_s"], "duration_s": s["end_s"] - s["start_s"],
                          "peak_speed": s["peak_speed"], "amplitude": s["amplitude"]} for s in m["saccade_list"]],
            "best_start": plan.extra.get("best_start", {}).get("name"), "search_time_s": plan.extra.get("search_time_s")}


def criteria(rows: list[dict]) -> dict:
    diffs = [abs(a["cost"] - b["cost"]) for a, b in zip(rows, rows[1:])]
    ratios = [d0 / d1 if d1 > 0 else float("inf") for d0, d1 in zip(diffs, diffs[1:])]
    same_order = all(r["order"] == rows[0]["order"] for r in rows)
    a, b = rows[-2]["lead_s"], rows[-1]["lead_s"]
    lead_gap = max(abs(a[g] - b[g]) if a[g] is not None and b[g] is not None else float("inf") for g in a)
    return {"cost_differences": diffs, "ratios": ratios, "ratios_ok": all(r >= RATIO for r in ratios),
            "same_order": same_order, "finest_lead_gap_s": lead_gap, "leads_ok": lead_gap <= LEAD_TOL}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/default.yaml")
    ap.add_argument("--taus", type=float, nargs="+", default=[0.04, 0.02, 0.01, 0.005])
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    rows = []
    try:
        for tau in sorted(args.taus, reverse=True):
            r = solve_at(args.config, args.overrides, tau)
            rows.append(r)
            sacc = ", ".join(f"{s['duration_s'] * 1000:.0f} ms / {s['peak_speed']:.1f}" for s in r["saccades"])
            print(f"tau {tau:<6g} N {r['N']:4d}  cost {r['cost']:.6f} {r['status']:10s} order {'>'.join(r['order'])}  "
                  f"leads L {r['lead_s']['left']} R {r['lead_s']['right']}  saccades (duration / peak sw/s) {sacc}  "
                  f"[{r['best_start']}]", flush=True)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    c = criteria(rows)
    print("cost differences per halving: " + ", ".join(f"{d:.2e}" for d in c["cost_differences"])
          + "; ratios " + ", ".join(f"{r:.2f}" for r in c["ratios"]) + f" (>= {RATIO}: {c['ratios_ok']})")
    print(f"same fixation order at every tau: {c['same_order']}; leads at the two finest taus differ by "
          f"{c['finest_lead_gap_s']:.3f} s (<= {LEAD_TOL}: {c['leads_ok']})")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "criteria": c}, indent=2))
    return 0 if c["ratios_ok"] and c["same_order"] and c["leads_ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
