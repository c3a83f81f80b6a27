#!/usr/bin/env python3
"""The whole default (the search and its refinement to convergence, issue 22) beside today's
single-step search, in one run, on the config's search.workers (0: all cores).

    python scripts/bench_refine.py [--config FILE] [--set KEY=VALUE ...] [--repeats 1] [--json FILE]
                                   [--variant NAME KEY=VALUE[;KEY=VALUE...]] ... [--check-tau 0.0025]

For each variant (`single`: today's single-step search, the config with horizon.refine_levels=0 and stage
3's pattern steps down to 0.02 s (SINGLE_STEPS); `default`: the config as it is;
any --variant: the config with those overrides) it runs the three search stages, timed apart, then
the refinement (eyehand_casadi.search.refine, as eyehand-solve does), and reports per stage: plans, solve
time summed over plans, iterations, time per iteration (and as a multiple of the derivative floor:
one batched evaluation of the generated derivatives along the trajectory, scripts/bench.py's
floor_function); per refinement level: tau, N, plans, iterations, time; the reported cost and
leads; the total wall time, and its ratio to the single-step search's in the same run.  The
machine's load average is printed with every timing (the machine may be shared: compare ratios).

--check-tau T: the reported plan of each refined variant (its search's plan) re-solved directly at
step T from its resampled controls, and the reported leads and cost against it (issue 22's "Done
when": leads within 0.02 s, cost within 0.1 %).

Compiled libraries for each level's step are built (or loaded from the cache) before any timing.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from eyehand_casadi import config as config_mod  # noqa: E402
from eyehand_casadi.pipeline import NEAR_OPTIMAL, RunSettings, build, local_solver, run_settings  # noqa: E402
from eyehand_casadi.search import (Search, SearchOptions, SearchResult, StartRunner, build_starts,  # noqa: E402
                                   distinct_best, route_starts)
from eyehand_casadi.search.refine import band_indices, plan_numbers, refine, resample_controls  # noqa: E402


# today's single-step search (main before issue 22's speed changes): no refinement, stage 3's pattern
# steps down to one search step and the timing of the 2 best plans (stated, not taken from the config, so
# that every variant is compared with the same single-step search)
SINGLE_STEPS = "search.refine_steps_s=[0.32, 0.16, 0.08, 0.04, 0.02]"
SINGLE_PLANS = "search.refine_plans=2"


def quiet(*_a, **_k):
    pass


def load() -> str:
    return "%.2f %.2f %.2f" % os.getloadavg()


def timed_search(problem, sc: SearchOptions, solve, workers: int) -> tuple[SearchResult, list[dict]]:
    """search.run_search's three stages, each timed (wall) and counted."""
    stages, t_all = [], time.perf_counter()
    with StartRunner(solve, workers) as runner:
        search = Search(problem, sc, runner, quiet)

        def stage(name, fn):
            n0, t0 = len(search.results), time.perf_counter()
            out = fn()
            res = search.results[n0:]
            stages.append({"stage": name, "plans": len(res), "wall_s": time.perf_counter() - t0,
                           "solve_s": sum(r.wall_time_s for r in res), "iterations": sum(r.iterations for r in res)})
            return out

        stage1 = stage("schedules", lambda: search.solve(build_starts(problem, sc), report=False))
        scheduled = [i for i in stage1 if search.starts[i].schedule] or stage1
        best_schedule = search.starts[search.best(scheduled)].schedule
        stage("routes", lambda: search.solve(route_starts(problem, best_schedule, sc), report=False))
        stage("timing", lambda: [search.refine_timing(i) for i in distinct_best(search, sc.refine_plans)])
        best = search.best()
    return SearchResult(search.starts, search.results, best, time.perf_counter() - t_all), stages


class Levels:
    """Each level's problem and solver, built once (before any timing) and reused."""

    def __init__(self, s: RunSettings):
        self.settings, self.built = s, {}

    def __call__(self, tau: float, N: int):
        key = (round(tau, 12), N)
        if key not in self.built:
            level = self.settings.with_horizon(tau, N)
            fine, _ = build(level, quiet)
            self.built[key] = (fine, local_solver(level, fine, None, 0, quiet))
        return self.built[key]


def run_variant(s: RunSettings, levels: Levels) -> dict:
    problem, solve = levels(s.tau, s.N)
    for k in range(1, s.refine.max_levels + 1):  # compile / load every level's code first
        levels(s.tau / 2 ** k, s.N * 2 ** k)
    workers = s.search.execution.workers
    t0 = time.perf_counter()
    search, stages = timed_search(problem, s.search.options, solve, workers)
    out = {"stages": stages, "search_s": time.perf_counter() - t0, "load_search": load()}
    reported = plan_numbers(problem, search.result)
    if s.refine.max_levels > 0:
        plans = band_indices(problem, search, NEAR_OPTIMAL)
        t1 = time.perf_counter()
        ref = refine(problem, search, plans, s.refine, levels, workers, echo=quiet)
        out["refine_s"] = time.perf_counter() - t1
        out["discretisation"] = ref.record.as_dict()
        reported = plan_numbers(ref.problem, ref.search.result)
        out["_refined"] = ref
    out["total_s"] = time.perf_counter() - t0
    out["load_total"] = load()
    out["reported"] = {**reported, "tau": (out["discretisation"]["levels"][-1]["tau"] if "discretisation" in out
                                           else s.tau)}
    out["_search"], out["_problem"] = search, problem
    return out


def floor_per_iteration(problem, result) -> float | None:
    """One batched evaluation of the generated derivatives along a trajectory (scripts/bench.py)."""
    try:
        from bench import floor_function, time_calls

        return time_calls(floor_function(problem, result.X, result.U), 3)
    except Exception as e:  # no compiled library (codegen off): no floor
        print(f"floor: not measured ({type(e).__name__}: {e})")
        return None


def check_tau(v: dict, levels: Levels, tau: float) -> dict:
    """The reported plan's search plan solved directly at `tau`, against the reported numbers."""
    ref, search, problem = v["_refined"], v["_search"], v["_problem"]
    i = next(k for k, s in enumerate(search.starts) if s.key == ref.search.start.key)
    N = int(round(problem.N * problem.params.tau / tau))
    fine, solve = levels(tau, N)
    t0 = time.perf_counter()
    res = solve(resample_controls(search.results[i].U, problem.params.tau, tau, N))
    nums = plan_numbers(fine, res)
    rep = v["reported"]
    return {"tau": tau, "N": N, "status": res.status, "iterations": res.iterations, "time_s": time.perf_counter() - t0,
            "cost": nums["cost"], "leads_s": nums["leads_s"], "fixation_order": nums["fixation_order"],
            "cost_rel_diff": (rep["cost"] - nums["cost"]) / abs(nums["cost"]),
            "lead_diff_s": {g: (None if rep["leads_s"][g] is None or nums["leads_s"][g] is None
                                else rep["leads_s"][g] - nums["leads_s"][g]) for g in ("left", "right")}}


def print_variant(name: str, v: dict, single_total: float | None, floor: float | None):
    print(f"\n== {name}: total {v['total_s']:.2f} s (load {v['load_total']})"
          + (f", {v['total_s'] / single_total:.2f}x the single-step search" if single_total else ""))
    for s in v["stages"]:
        per_it = s["solve_s"] / max(s["iterations"], 1)
        fl = f", {per_it / floor:.1f}x floor" if floor else ""
        print(f"  {s['stage']:9s} {s['plans']:3d} plans  {s['wall_s']:6.2f} s wall  {s['solve_s']:6.2f} s solves  "
              f"{s['iterations']:5d} it  {1e3 * per_it:6.2f} ms/it{fl}")
    print(f"  search    {sum(s['plans'] for s in v['stages']):3d} plans  {v['search_s']:6.2f} s (load {v['load_search']})")
    d = v.get("discretisation")
    if d:
        for lv in d["levels"][1:]:
            print(f"  level {lv['level']}   tau {lv['tau']:<7g} N {lv['N']:5d}  {lv['plans']:3d} plans  "
                  f"{sum(lv['iterations']):5d} it  {lv['time_s']:6.2f} s"
                  + (f"  ({lv['carried']} carried to the next level)" if lv.get("carried") is not None else ""))
        sb = d["search_best"]
        print(f"  search's best at its step: cost {sb['cost']:.6f}, leads {sb['leads_s']}")
        print(f"  refinement {v['refine_s']:.2f} s; converged {d['converged']}, cost error {d['cost_error']:.2g} "
              f"(rel {d['cost_error_rel']:.2g}), lead errors {d['lead_error_s']}")
    r = v["reported"]
    print(f"  reported at tau {r['tau']:g}: cost {r['cost']:.6f}, leads "
          + ", ".join(f"{g} {r['leads_s'][g]:.3f} s" for g in ("left", "right") if r["leads_s"][g] is not None)
          + f", order {' -> '.join(r['fixation_order'])}, gates {r['gates_passed']}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default=None)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--variant", nargs=2, action="append", default=[], metavar=("NAME", "SETS"))
    ap.add_argument("--check-tau", type=float, default=None)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    base = config_mod.load_config(args.config, args.set + ["solver.verbose=0"])
    variants = [("single", ["horizon.refine_levels=0", SINGLE_STEPS, SINGLE_PLANS]), ("default", [])]
    variants += [(n, s.split(";")) for n, s in args.variant]
    levels_by_cfg, report = {}, {"load_start": load(), "variants": {}}
    print(f"load average at the start: {report['load_start']}")
    floor = None
    for name, sets in variants:
        s = run_settings(config_mod.load_config(args.config, args.set + ["solver.verbose=0"] + sets))
        # the levels' problems and solvers are shared by variants of the same problem and solver
        key = repr((s.params, s.scene, s.belief, s.codegen, s.ddp, s.backend, s.solver))
        levels = levels_by_cfg.setdefault(key, Levels(s))
        v = run_variant(s, levels)
        if floor is None:
            floor = floor_per_iteration(v["_problem"], v["_search"].result)
            report["floor_s"] = floor
        single = report["variants"].get("single", {}).get("total_s")
        print_variant(name, v, single, floor)
        if args.check_tau and "_refined" in v:
            v["check_tau"] = check_tau(v, levels, args.check_tau)
            c = v["check_tau"]
            print(f"  against a direct solve at tau {c['tau']:g} (N {c['N']}, {c['status']}, {c['iterations']} it): "
                  f"cost {c['cost']:.6f} ({100 * c['cost_rel_diff']:+.3f} %), leads "
                  + ", ".join(f"{g} {c['leads_s'][g]:.3f} s ({c['lead_diff_s'][g]:+.3f})" for g in ("left", "right")))
        report["variants"][name] = {k: val for k, val in v.items() if not k.startswith("_")}
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
