"""The DDP iteration with E_b[W] (model.observation_noise: expected) against W(mean), one run.

Builds the default problem twice (the two observation_noise settings; both compiled as the
default solver does: generated C derivatives and iteration), times one iteration's work
(linearisation, backward pass, one forward rollout: the best of --repeats calls) at the same
trajectory, and a solve of --iterations from the search's first saccadic start; prints the times,
the build (generation + compilation) times and the ratio expected / mean of one iteration, of
wall and of CPU time.  Target (issue 21): ratio <= 2 at N 150 (exit 0 iff the CPU ratio meets it).

    nice .venv/bin/python scripts/bench_observation_noise.py [--N 150] [--iterations 20] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time

from eyehand_casadi import config as config_mod
from eyehand_casadi.pipeline import build, ddp_solver
from eyehand_casadi.pipeline.settings import run_settings, search_options
from eyehand_casadi.search import build_starts


def best_time(fn, repeats: int) -> tuple[float, float]:
    """The fastest of `repeats` calls of fn: (wall seconds, CPU seconds of this process).  The
    machine is shared: the minimum is the least disturbed measurement, and the CPU time is what the
    call itself costs (a call longer than the scheduler's slice is preempted on a loaded machine
    even in its best repeat, so the wall-time ratio of a long to a short call overstates it)."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return min(wall), min(cpu)


def measure(mode: str, N: int, tau: float, iterations: int, repeats: int) -> dict:
    """One iteration's work at a fixed trajectory (the rollout of the search's first saccadic
    start): linearisation (the generated derivatives), backward pass, one forward rollout; then a
    solve of `iterations` iterations from that start for the solver's own per-iteration time."""
    cfg = config_mod.load_config(None, [f"model.observation_noise={mode}", f"horizon.N={N}", f"horizon.tau={tau}",
                                        f"solver.max_iterations={iterations}", "solver.verbose=0"])
    t0 = time.perf_counter()
    s = run_settings(cfg)
    problem, _ = build(s, lambda m: None)
    solver = ddp_solver(s, problem, echo=lambda m: None)
    build_s = time.perf_counter() - t0
    start = next(s for s in build_starts(problem, search_options(cfg)) if s.stage == "schedule")
    engine = solver.engine.compiled
    X, _ = problem.ocp.rollout(start.U0)
    U = start.U0
    engine.linearize(X, U)
    bp = engine.backward(1e-3)
    timed = {"linearize": best_time(lambda: engine.linearize(X, U), repeats),
             "backward": best_time(lambda: engine.backward(1e-3), repeats),
             "rollout": best_time(lambda: engine.rollout(X, U, bp.k, bp.K, 0.5), repeats)}
    parts = {f"{k}_s": v[0] for k, v in timed.items()} | {f"{k}_cpu_s": v[1] for k, v in timed.items()}
    res = solver.solve(start.U0)
    return {"mode": mode, "N": N, "build_s": build_s, **parts, "iteration_s": sum(v[0] for v in timed.values()),
            "iteration_cpu_s": sum(v[1] for v in timed.values()),
            "solve_iterations": res.iterations, "solve_per_iteration_s": res.info["timings"]["per_iteration"],
            "status": res.status, "cost": res.cost}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=150)
    ap.add_argument("--horizon-s", type=float, default=3.0)
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    tau = args.horizon_s / args.N
    rows = [measure(mode, args.N, tau, args.iterations, args.repeats) for mode in ("mean", "expected")]
    ratio = rows[1]["iteration_s"] / rows[0]["iteration_s"]
    ratio_cpu = rows[1]["iteration_cpu_s"] / rows[0]["iteration_cpu_s"]
    for r in rows:
        print(f"observation_noise {r['mode']:8s} N {r['N']}: iteration {1e3 * r['iteration_s']:.2f} ms (linearize "
              f"{1e3 * r['linearize_s']:.2f}, backward {1e3 * r['backward_s']:.2f}, rollout {1e3 * r['rollout_s']:.2f}); "
              f"build {r['build_s']:.1f} s; a solve: {1e3 * r['solve_per_iteration_s']:.2f} ms/iteration over "
              f"{r['solve_iterations']} iterations ({r['status']}, cost {r['cost']:.6g})")
        print(f"  CPU time: iteration {1e3 * r['iteration_cpu_s']:.2f} ms (linearize {1e3 * r['linearize_cpu_s']:.2f})")
    print(f"ratio expected / mean, one iteration (linearize + backward + rollout): wall {ratio:.2f}, CPU {ratio_cpu:.2f} "
          f"(target <= 2); load average {os.getloadavg()[0]:.1f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "ratio": ratio, "ratio_cpu": ratio_cpu}, f, indent=1)
    return 0 if ratio_cpu <= 2.0 else 1  # the CPU ratio: the wall one is the machine's load (best_time)


if __name__ == "__main__":
    raise SystemExit(main())
