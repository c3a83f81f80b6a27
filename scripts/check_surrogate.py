#!/usr/bin/env python3
"""Check the surrogate search of a full-belief config against the full belief's own search.

    python scripts/check_surrogate.py [--config FILE ...] [--random-scenes K --scene-seed S]
                                      [--starts 24] [--seed 1] [--set KEY=VALUE ...]

For each config (default: configs/scenes/rigid_gates.yaml and scene_offset.yaml; `--random-scenes
K`: K scenes of eyehand_casadi.scenes.random_scenes(S, K) on rigid_gates.yaml, each gate's
obstacles re-spaced to that config's 0.10 about the gate's midpoint): the config's
search with `search.surrogate` (three stages on the marginal problem, its best plans re-solved in
the full belief), then, solved directly in the full belief by the same local solver, the stage-1
starts (schedules and the plain start) and `--starts` random starts (random orders, jump times
and hand routes; search.random_starts), which could lead elsewhere.  Prints every direct plan and
a verdict: the surrogate's plan passes if it is no more than 0.5% above the best direct plan.
Exit 0 when every config passes.  Slow: ~25 s per direct full-belief solve.
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np

from eyehand_casadi.pipeline.settings import run_settings, search_options
from eyehand_casadi.analysis.metrics import analyse
from eyehand_casadi.config import ConfigError, apply_overrides, load_config
from eyehand_casadi.pipeline import build, local_solver, solution_arrays, solve_plan
from eyehand_casadi.scenes import random_scenes, scene_overrides
from eyehand_casadi.search import StartRunner, best_index, build_starts, random_starts

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = [ROOT / "configs" / "scenes" / "rigid_gates.yaml", ROOT / "configs" / "scenes" / "scene_offset.yaml"]
TOLERANCE = 0.005
WIDE_GAP = 0.10  # rigid_gates.yaml's distance between a gate's two obstacle centres


def quiet(*_):
    pass


def order_of(problem, result) -> str:
    return " > ".join(analyse(solution_arrays(problem, result))["fixation_order"])


def wide_scene(scene: dict) -> dict:
    """The scene with each gate's obstacles WIDE_GAP apart about the gate's midpoint."""
    gates = {}
    for side, ((x1, y1), (x2, y2)) in scene["gates"].items():
        mid = 0.5 * (x1 + x2)
        gates[side] = [[round(mid - WIDE_GAP / 2, 4), y1], [round(mid + WIDE_GAP / 2, 4), y2]]
    return {**scene, "gates": gates}


def check(name: str, path: Path, overrides: list[str], count: int, seed: int) -> bool:
    cfg = apply_overrides(load_config(path, overrides), ["search.surrogate=true", "solver.verbose=0"])
    problem, _ = build(run_settings(cfg), quiet, print)
    t0 = time.perf_counter()
    plan = solve_plan(run_settings(cfg), problem, quiet, print)
    t_surrogate = time.perf_counter() - t0
    direct_cfg = apply_overrides(cfg, ["search.surrogate=false"])
    starts = build_starts(problem, search_options(direct_cfg))
    starts += random_starts(problem, search_options(direct_cfg), np.random.default_rng(seed), count)
    t0 = time.perf_counter()
    with StartRunner(local_solver(run_settings(direct_cfg), problem, None, 0, quiet, print), cfg["search"]["workers"]) as runner:
        results = runner.solve_all(starts)
    t_direct = time.perf_counter() - t0
    print(f"\n{name}: {len(starts)} starts solved directly in the full belief ({t_direct:.0f} s)")
    for i in sorted(range(len(starts)), key=lambda i: results[i].cost):
        r = results[i]
        print(f"  {starts[i].name:<72s} {r.cost:9.6f} {r.status:<14s} {r.iterations:4d} it  {order_of(problem, r)}")
    best = results[best_index(results)]
    rel = plan.result.cost / best.cost - 1
    ok = plan.result.converged and rel <= TOLERANCE
    print(f"  surrogate search: {plan.result.cost:.6f} ({plan.start.name}; {order_of(problem, plan.result)}; "
          f"{t_surrogate:.0f} s) against the best direct {best.cost:.6f}: {100 * rel:+.2f}%  "
          f"{'pass' if ok else 'FAIL'}")
    return ok


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", action="append", default=[])
    ap.add_argument("--random-scenes", type=int, default=0)
    ap.add_argument("--scene-seed", type=int, default=0)
    ap.add_argument("--starts", type=int, default=24)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args(argv)
    cases = [(Path(p).name, Path(p), args.overrides) for p in args.config]
    for i, sc in enumerate(random_scenes(args.scene_seed, args.random_scenes)):
        cases.append((f"random scene {i} (seed {args.scene_seed})", CONFIGS[0],
                      scene_overrides(wide_scene(sc)) + args.overrides))
    cases = cases or [(p.name, p, args.overrides) for p in CONFIGS]
    try:
        oks = [check(name, path, over, args.starts, args.seed) for name, path, over in cases]
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"\n{sum(oks)} of {len(oks)} configs pass")
    return 0 if all(oks) else 1


if __name__ == "__main__":
    sys.exit(main())
