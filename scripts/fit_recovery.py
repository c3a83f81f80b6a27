"""Recovery study of eyehand-fit (docs/fit.md): synthetic data made by the model itself, fitted back.

For each of --sets seeds: a synthetic data set of the model's closed-loop trials at the true
values (--truth KEY=VALUE, not told to the fit) plus tracker noise (fit/synthetic_model.py), then
eyehand-fit of the --fit keys on it.  Prints per set the estimates and intervals, then per key the
coverage of the 95% intervals with its Wilson interval and the median relative error.

  nice python scripts/fit_recovery.py --truth cost.obstacle_weight=0.05 --fit cost.obstacle_weight=0.01:0.25 --sets 10

A key fitted but not in --truth is fitted at the config's value's start and reported, not scored.
"""
from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from eyehand_casadi.config import load_config
from eyehand_casadi.pipeline.fit_synthetic import model_dataset
from eyehand_casadi.pipeline.fit import run_fit
from eyehand_casadi.simulation.outcomes import wilson_interval

CHEAP = {"horizon.N": 40, "horizon.tau": 0.075, "search.orders": [["first_gate", "second_gate", "target"]],
         "search.lead_times_s": [1.0], "search.target_delays_s": [-0.15], "search.routes": [["through", "through"]],
         "search.refine_plans": 1, "search.refine_max_solves": 6, "search.include_plain": False, "search.workers": 1,
         "world.prior_scale": 0.1, "fit.trials": 64, "fit.grid": 7, "fit.max_evaluations": 10, "recordings.bootstrap": 500}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--truth", action="append", required=True, metavar="KEY=VALUE")
    ap.add_argument("--fit", action="append", required=True, metavar="KEY=LO:HI")
    ap.add_argument("--sets", type=int, default=10)
    ap.add_argument("--subjects", type=int, default=6)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", default=None)
    ap.add_argument("--keep", default=None, help="keep the data sets and fits (fit.json, evaluations.jsonl) in this directory")
    args = ap.parse_args(argv)
    truth = {k: float(v) for k, v in (t.split("=", 1) for t in args.truth)}
    cfg = load_config("configs/default.yaml", CHEAP)
    if args.overrides:
        from eyehand_casadi.config import apply_overrides
        cfg = apply_overrides(cfg, args.overrides)
    keys = [f.split("=", 1)[0] for f in args.fit]
    rows, t0 = [], time.perf_counter()
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="fit-recovery-"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        for s in range(args.sets):
            data = work / f"synthetic_set{s}"
            model_dataset(cfg, truth, str(data), args.subjects, args.trials, seed=100 + s)
            rep = run_fit(str(data), {**cfg, "seed": s}, args.fit, str(work / f"fit{s}"), echo=lambda m: None,
                          run_outputs=False)
            row = {"set": s, **{k: rep["parameters"][k] for k in keys}, "evaluations": rep["evaluations"],
                   "objective": rep["objective"], "wall_time_s": rep["wall_time_s"]}
            rows.append(row)
            print(f"set {s}: " + "; ".join(
                f"{k} {p['estimate']:.4g} [{p['interval_95'][0]:.4g}, {p['interval_95'][1]:.4g}] "
                f"(Wald [{p['wald_interval_95'][0]:.4g}, {p['wald_interval_95'][1]:.4g}])"
                if p["determined"]
                else f"{k} {p['message']}" for k, p in ((k, row[k]) for k in keys)) + f" ({time.perf_counter() - t0:.0f} s)", flush=True)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    summary = {}
    for k in keys:
        if k not in truth:
            continue
        ok = [r[k] for r in rows if r[k]["determined"]]
        cover = sum(p["interval_95"][0] <= truth[k] <= p["interval_95"][1] for p in ok)
        cover_wald = sum(p["wald_interval_95"][0] <= truth[k] <= p["wald_interval_95"][1] for p in ok)
        rel = [abs(p["estimate"] - truth[k]) / abs(truth[k]) for p in ok]
        lo, hi = wilson_interval(cover, len(rows), 0.95)
        plo, phi = wilson_interval(cover_wald, len(rows), 0.95)
        summary[k] = {"covered": cover, "covered_wald": cover_wald, "sets": len(rows), "determined": len(ok),
                      "wilson_95": [lo, hi], "wilson_95_wald": [plo, phi],
                      "median_relative_error": float(np.median(rel)) if rel else None}
        print(f"{k}: truth {truth[k]:g}; determined in {len(ok)}/{len(rows)}; covered by the reported (profile) 95% interval "
              f"{cover}/{len(rows)} (Wilson 95% [{lo:.3f}, {hi:.3f}]), by the sandwich's Wald interval {cover_wald}/{len(rows)} "
              f"(Wilson 95% [{plo:.3f}, {phi:.3f}]); median relative error "
              + (f"{summary[k]['median_relative_error']:.3f}" if rel else "n/a"))
    print(f"wall time {time.perf_counter() - t0:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps({"truth": truth, "rows": rows, "summary": summary}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
