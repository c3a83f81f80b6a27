#!/usr/bin/env python3
"""The refinement to convergence (issue 22) on many scenes: each config solved as eyehand-solve does
(search, then refinement), and per scene the search's step against the finest level: fixation
order kept, both gates passed, converged or capped, leads and cost at each end, the band's leads.

    python scripts/check_refined_scenes.py CONFIG ... [--set KEY=VALUE ...] [--json FILE] [--keep DIR]

--keep DIR: each scene's run directory is kept as DIR/<config name> (summary.json, solution.npz).

Exit 0 when every scene keeps its fixation order and passes both gates at the finest level, else 1.
Slow at fine steps: run it with nice (each scene ~10 s on a quiet 2-core machine).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from eyehand_casadi.config import load_config  # noqa: E402
from eyehand_casadi.pipeline import run_solve  # noqa: E402


def check(path: str, sets: list[str], out: Path) -> dict:
    cfg = load_config(path, sets + ["output.figures=false", "solver.verbose=0", f"output.dir={out}"])
    t0 = time.perf_counter()
    run = run_solve(cfg, path, echo=lambda m: None)
    s = run.summary
    d = s.get("discretisation") or {"levels": [], "converged": None}
    first, last = (d["levels"][0], d["levels"][-1]) if d["levels"] else ({}, {})
    row = {"config": path, "time_s": time.perf_counter() - t0, "load": "%.1f" % os.getloadavg()[0],
           "levels": len(d["levels"]) - 1, "converged": d["converged"],
           "order_search": first.get("fixation_order"), "order_refined": s["fixation_order"],
           "gates_passed": s["gates_passed"], "cost_search": first.get("cost"), "cost_refined": s["cost"],
           "leads_search": first.get("leads_s"), "leads_refined": {g: v["lead_s"] for g, v in s["gaze_lead_s"].items()},
           "cost_error_rel": d.get("cost_error_rel"), "band_leads": s["near_optimal"]["lead_range_s"],
           "tau": s["tau"], "N": s["N"], "plans_per_level": [lv["plans"] for lv in d["levels"]]}
    row["ok"] = row["order_search"] == row["order_refined"] and all(row["gates_passed"].values())
    return row


def fmt_leads(leads) -> str:
    return "/".join("-" if leads is None or leads.get(g) is None else f"{leads[g]:.3f}" for g in ("left", "right"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("configs", nargs="+")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--json", default=None)
    ap.add_argument("--keep", default=None)
    args = ap.parse_args(argv)
    rows = []
    print("config | tau | levels | converged | order kept | gates | cost search -> refined | leads search -> refined "
          "(left/right, s) | band leads | plans per level | time s (load)")
    with tempfile.TemporaryDirectory() as tmp:
        for i, path in enumerate(args.configs):
            r = check(path, args.set, Path(args.keep) / Path(path).stem if args.keep else Path(tmp) / f"run{i}")
            rows.append(r)
            band = r["band_leads"]
            print(f"{Path(path).stem} | {r['tau']:g} | {r['levels']} | {r['converged']} | "
                  f"{r['order_search'] == r['order_refined']} | {all(r['gates_passed'].values())} | "
                  f"{r['cost_search']:.6f} -> {r['cost_refined']:.6f} | {fmt_leads(r['leads_search'])} -> "
                  f"{fmt_leads(r['leads_refined'])} | "
                  + "/".join("-" if band.get(g) is None else f"{band[g][0]:.2f}-{band[g][1]:.2f}" for g in ("left", "right"))
                  + f" | {'/'.join(map(str, r['plans_per_level']))} | {r['time_s']:.0f} ({r['load']})", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=str))
    bad = [r["config"] for r in rows if not r["ok"]]
    print(f"{len(rows) - len(bad)} of {len(rows)} scenes keep their order and pass both gates" +
          (f"; not: {', '.join(bad)}" if bad else ""))
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
