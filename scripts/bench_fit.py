"""Benchmark of eyehand-fit: a 2-parameter fit on the shipped example data (examples/synthetic_subjects),
evaluations on a dask LocalCluster of 1 and of 2 workers (the same machine), or with `--executor
local` on 1 and 2 spawned local processes (fit.workers), the wall time, evaluations and time per
evaluation of each and the speed-up.  The fitted values agree between the two (the same
evaluations, in another order of arrival).

  nice python scripts/bench_fit.py [--executor dask|local] [--grid 5] [--fit model.sigma_c=0.0005:0.005 --fit cost.obstacle_weight=0.01:0.25]
"""
from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import tempfile
import time
from pathlib import Path

from eyehand_casadi.config import apply_overrides, load_config
from eyehand_casadi.pipeline.fit import run_fit

CHEAP = {"horizon.N": 40, "horizon.tau": 0.075, "search.orders": [["first_gate", "second_gate", "target"]],
         "search.lead_times_s": [1.0], "search.target_delays_s": [-0.15], "search.routes": [["through", "through"]],
         "search.refine_plans": 1, "search.refine_max_solves": 6, "search.include_plain": False, "search.workers": 1,
         "recordings.bootstrap": 500, "fit.max_evaluations": 20}


def main(argv=None) -> int:
    from distributed import LocalCluster

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grid", type=int, default=5)
    ap.add_argument("--fit", action="append", default=None)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--executor", choices=["dask", "local"], default="dask")
    args = ap.parse_args(argv)
    specs = args.fit or ["model.sigma_c=0.0005:0.005", "cost.obstacle_weight=0.01:0.25"]
    work = Path(tempfile.mkdtemp(prefix="bench-fit-"))
    times = {}
    try:
        for w in args.workers:
            with (LocalCluster(n_workers=w, threads_per_worker=1, processes=True, dashboard_address=None)
                  if args.executor == "dask" else contextlib.nullcontext()) as cluster:
                if cluster is not None:
                    os.environ["EYEHAND_SCHEDULER"] = cluster.scheduler_address  # never a config key (docs/security.md)
                cfg = apply_overrides(load_config("configs/default.yaml", CHEAP),
                                      {"fit.grid": args.grid, "fit.executor": args.executor, "fit.workers": w})
                t0 = time.perf_counter()
                rep = run_fit("examples/synthetic_subjects", cfg, specs, str(work / f"w{w}"), echo=lambda m: None)
                times[w] = time.perf_counter() - t0
            est = {k: (p["estimate"] if p["determined"] else p["message"][:40]) for k, p in rep["parameters"].items()}
            print(f"{args.executor} workers {w}: {times[w]:.1f} s wall, {rep['evaluations']} evaluations, "
                  f"{rep['time_per_evaluation_s']:.2f} s per evaluation (in a worker); Q {rep['objective']:.4g}; {est}", flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if 1 in times and 2 in times:
        print(f"speed-up 2 workers vs 1: {times[1] / times[2]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
