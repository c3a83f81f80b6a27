#!/usr/bin/env python3
"""The sweep's overhead: a 24-cell sweep on the embedded LocalCluster against the same cells on
the local process pool (executors.LocalExecutor, forked workers), with the same number of workers.

    python scripts/bench_sweep.py [--workers 2] [--set KEY=VALUE ...] [--repeat 1] [--trials T]

The cells: 6 target positions x 4 left-hand starts (the scene's values are states of the problem,
so every cell uses the one compiled library), at tau 0.075 s, N = 40, with a reduced search
(the three stages, 2 lead times x 2 target delays, 2 hand routes, 1 plan refined): a few seconds
each.  One cell is solved first so that both runs find the libraries compiled.  Printed: each
run's wall time, the LocalCluster's start-up, and the ratios dask / local with and without it
(target: overhead <= 10%).  Both runs publish every cell's directory and the table.

--trials T (default 0: skipped): also the closed loop's trials, T of them, replanned every 8
steps on the same cheap grid, on the local process pool (simulate.executor local) and as slices
on the LocalCluster (simulate.executor dask, pipeline.WorkerTrials): both times, their ratio, and
whether the trials are identical.
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

from eyehand_casadi.pipeline.settings import run_settings
from eyehand_casadi.executors import LocalExecutor
from eyehand_casadi.sweep import expand, parse_spec, run_cell, run_sweep

CHEAP = ["horizon.tau=0.075", "horizon.N=40", "search.lead_times_s=[1.0, 0.7]", "search.target_delays_s=[-0.15, 0.0]",
         "search.routes=[[through, through], [straight, straight]]", "search.refine_plans=1",
         "search.refine_steps_s=[0.16, 0.08]", "search.refine_max_solves=8"]


def spec(overrides: list[str]) -> dict:
    targets = [[0.5, 0.9], [0.45, 0.9], [0.55, 0.9], [0.5, 0.85], [0.47, 0.93], [0.53, 0.93]]
    starts = [[0.3, 0.1], [0.28, 0.1], [0.32, 0.1], [0.3, 0.12]]
    return {"job": "solve", "set": CHEAP + overrides,
            "axes": {"scene.target": targets, "scene.hand1_start": starts}}


def timed_local(cells, workers: int, out: Path) -> float:
    t0 = time.perf_counter()
    with LocalExecutor(workers) as pool:
        res = run_sweep(cells, out, executor=pool, progress=False)
    assert not res.failed, res.failed
    return time.perf_counter() - t0


def _noop(i):
    return i


def scheduler_overhead(client, n: int = 1000) -> float:
    """Seconds per task of `n` no-op tasks through the scheduler (submit, run, gather)."""
    client.gather(client.map(_noop, range(50), pure=False))  # warm
    t0 = time.perf_counter()
    client.gather(client.map(_noop, range(n), pure=False))
    return (time.perf_counter() - t0) / n


def result_size(out: Path) -> float:
    """Mean bytes of a cell's directory (what a worker sends back)."""
    sizes = [sum(f.stat().st_size for f in d.iterdir()) for d in (out / "cells").iterdir()]
    return sum(sizes) / len(sizes)


def timed_dask(cells, workers: int, out: Path) -> tuple[float, float]:
    from distributed import Client

    from eyehand_casadi.sweep.runner import local_cluster

    t0 = time.perf_counter()
    with local_cluster(workers) as cluster, Client(cluster, set_as_default=False) as client:
        client.wait_for_workers(workers)
        t_start = time.perf_counter() - t0
        t1 = time.perf_counter()
        res = run_sweep(cells, out, client=client, progress=False)
        t_run = time.perf_counter() - t1
        per_task = scheduler_overhead(client)
    assert not res.failed, res.failed
    print(f"  scheduler: {1e3 * per_task:.2f} ms per no-op task (1000 tasks, {workers} workers); "
          f"a cell's result {result_size(out) / 1e3:.0f} kB", flush=True)
    return t_start, t_run


def trials_local_vs_dask(trials: int, workers: int, overrides: list[str]):
    """The same replanned trials on the local pool and on the LocalCluster: times and equality."""
    import numpy as np
    from distributed import Client

    from eyehand_casadi.config import load_config
    from eyehand_casadi.executors import DaskExecutor
    from eyehand_casadi.pipeline import plan_policies, run_trials, trials_executor, world_setting
    from eyehand_casadi.simulation.worlds import sample_worlds
    from eyehand_casadi.sweep.runner import local_cluster

    quiet = lambda msg: None  # noqa: E731
    cfg = load_config(None, CHEAP + overrides + ["solver.verbose=0", "simulate.policy=replan", "simulate.replan_every=8",
                                                 f"simulate.trials={trials}", f"simulate.workers={workers}",
                                                 "horizon.refine_levels=0"])
    planned = plan_policies(run_settings(cfg), None, quiet, quiet)[1]["belief"]
    worlds = sample_worlds(planned.problem, trials, cfg["seed"], world_setting(cfg))
    t0 = time.perf_counter()
    with trials_executor(run_settings(cfg)) as pool:
        local = run_trials(run_settings(cfg), planned, worlds, "belief", pool, quiet)[0]
    t_local = time.perf_counter() - t0
    with local_cluster(workers) as cluster, Client(cluster, set_as_default=False) as client:
        client.wait_for_workers(workers)
        t0 = time.perf_counter()
        with DaskExecutor(client=client) as ex:
            remote = run_trials(run_settings(cfg), planned, worlds, "belief", ex, quiet)[0]
        t_dask = time.perf_counter() - t0
    same = all(np.array_equal(getattr(local, k), getattr(remote, k)) for k in ("true_states", "beliefs", "controls"))
    print(f"closed loop, {trials} trials replanned every 8 steps (N = {cfg['horizon']['N']}): local pool "
          f"{t_local:.2f} s, LocalCluster {t_dask:.2f} s (workers build their engines in it); ratio dask / local "
          f"{t_dask / t_local:.3f} ({100 * (t_dask / t_local - 1):+.1f}%); trials identical: {same}", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--repeat", type=int, default=1, help="alternate local and dask runs this many times")
    ap.add_argument("--trials", type=int, default=0, help="also this many closed-loop trials, local and on dask")
    args = ap.parse_args(argv)
    cells = expand(parse_spec(spec(args.overrides)))
    print(f"{len(cells)} cells, {args.workers} workers; warm-up cell (compiles the libraries once) ...", flush=True)
    t0 = time.perf_counter()
    run_cell(cells[0])
    print(f"  one cell in this process: {time.perf_counter() - t0:.2f} s", flush=True)
    local, dask_run, dask_start = [], [], []
    root = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    try:
        for k in range(args.repeat):
            local.append(timed_local(cells, args.workers, root / f"local-{k}"))
            print(f"  local process pool: {local[-1]:.2f} s", flush=True)
            s, r = timed_dask(cells, args.workers, root / f"dask-{k}")
            dask_start.append(s)
            dask_run.append(r)
            print(f"  LocalCluster: start {s:.2f} s, sweep {r:.2f} s", flush=True)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    t_local, t_run, t_start = (statistics.median(x) for x in (local, dask_run, dask_start))
    print(f"sweep of {len(cells)} cells: local pool {t_local:.2f} s, LocalCluster {t_run:.2f} s "
          f"(+ {t_start:.2f} s start-up); per cell {t_local / len(cells):.3f} s / {t_run / len(cells):.3f} s")
    print(f"ratio dask / local: {t_run / t_local:.3f} (overhead {100 * (t_run / t_local - 1):+.1f}%); "
          f"with the cluster's start-up {(t_run + t_start) / t_local:.3f} ({100 * ((t_run + t_start) / t_local - 1):+.1f}%)")
    if args.trials:
        trials_local_vs_dask(args.trials, args.workers, args.overrides)
    return 0


if __name__ == "__main__":
    sys.exit(main())
