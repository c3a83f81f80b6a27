#!/usr/bin/env python3
"""Check the search against a dense random one, on the shipped scenes and on random scenes.

    python scripts/dense_search.py [--config FILE ...] [--shipped] [--random K --seed S]
                                   [--starts 200] [--set KEY=VALUE ...] [--json FILE] [--markdown FILE]

For every scene: the config's search (schedules, hand routes, timing), then `--starts` starts drawn
at random (random gaze orders and jump times, each hand's route through, straight, or around its
gate on either side; `search.random_starts`), each solved by the same local solver, and the timing
of the dense search's 3 best plans refined like the search's own (so that the reference is at
least as good as the best random start).  A row says
whether the search's plan passes both gates and lies within 0.5% of the best of the dense
search, and what the cheapest plan that does not pass a gate costs.  Scenes: `--config` files,
`--shipped` (the 12 scenes configs/scenes/NN_*.yaml; 01 is the default), `--random K` scenes of
`eyehand_casadi.scenes.random_scenes(S, K)`.  `--starts 0` runs the search alone (the gate and
around-the-gate checks without the dense reference).  Last, the gaze's departure from each gate is
fitted against its hand's arrival over all scenes: does the eye follow the hands or the clock?
Exit 0 when every scene passes.
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from eyehand_casadi.analysis.metrics import analyse
from eyehand_casadi.config import ConfigError, load_config
from eyehand_casadi.pipeline import build, local_solver, solution_arrays
from eyehand_casadi.scenes import random_scenes, scene_overrides
from eyehand_casadi.search import Search, StartRunner, best_index, distinct_best, random_starts, run_search

TOLERANCE = 0.005
REFINE_DENSE = 3  # the dense search's best plans (one per order and routes) whose timing is refined too
ROOT = Path(__file__).resolve().parent.parent


def plan_facts(problem, result) -> dict:
    m = analyse(solution_arrays(problem, result))
    return {"cost": result.cost, "status": result.status, "passes": all(m["gates_passed"].values()),
            "order": m["fixation_order"],
            "lead_s": {g: v["lead_s"] for g, v in m["gaze_lead_s"].items()},
            "leaves_s": {g: v["gaze_leaves_s"] for g, v in m["gaze_lead_s"].items()},
            "arrives_s": {g: v["hand_passes_s"] for g, v in m["gaze_lead_s"].items()}}


def check_scene(label: str, cfg: dict, n_starts: int, seed: int) -> dict:
    problem, _ = build(cfg, echo=lambda m: None)
    solve = local_solver(cfg, problem)
    workers = cfg["search"]["workers"]
    t0 = time.perf_counter()
    ours = run_search(problem, cfg["search"], solve, workers, echo=lambda m: None)
    t_ours = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    with StartRunner(solve, workers) as runner:
        search = Search(problem, cfg["search"], runner, echo=lambda m: None)
        search.solve(random_starts(problem, cfg["search"], rng, n_starts), report=False)
        n_converged = int(sum(r.converged for r in search.results))
        for i in distinct_best(search, REFINE_DENSE):
            search.refine_timing(i)
    t_dense = time.perf_counter() - t0
    dense = search.results
    facts = plan_facts(problem, ours.result)
    dense_facts = plan_facts(problem, dense[best_index(dense)]) if dense else None
    # the cheapest converged plan, of the search or the dense one, whose hands do not both pass
    failing = [r for r in list(ours.results) + list(dense) if r.converged]
    failing = sorted(failing, key=lambda r: r.cost)
    around = next((r.cost for r in failing if not plan_facts(problem, r)["passes"]), None)
    excess = (ours.result.cost - dense_facts["cost"]) / abs(dense_facts["cost"]) if dense else None
    ok = (facts["passes"] and ours.result.converged and (excess is None or excess <= TOLERANCE)
          and (around is None or around > ours.result.cost))
    return {"scene": label, "search": facts, "search_plans": len(ours.starts), "search_time_s": t_ours,
            "dense": dense_facts, "dense_starts": n_starts, "dense_time_s": t_dense,
            "dense_converged": n_converged, "dense_plans": len(dense),
            "excess": excess, "cheapest_not_passing": around, "ok": bool(ok)}


def fmt_lead(lead: dict) -> str:
    return "/".join("-" if lead.get(g) is None else f"{lead[g]:.2f}" for g in ("left", "right"))


def markdown(rows: list[dict], fit: dict | None) -> str:
    short = {"start": "S", "right_gate": "R", "left_gate": "L", "target": "T"}
    out = ["| scene | search cost | dense best | excess | passes both gates | order | leads L/R [s] | "
           "cheapest plan not passing | ok |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s, d = r["search"], r["dense"]
        around = "-" if r["cheapest_not_passing"] is None else f"{r['cheapest_not_passing']:.4f}"
        dense = "-" if d is None else f"{d['cost']:.5f}"
        excess = "-" if r["excess"] is None else f"{100 * r['excess']:+.2f}%"
        out.append(f"| {r['scene']} | {s['cost']:.5f} | {dense} | {excess} | "
                   f"{'yes' if s['passes'] else '**no**'} | {'>'.join(short.get(o, o) for o in s['order'])} | "
                   f"{fmt_lead(s['lead_s'])} | {around} | {'yes' if r['ok'] else '**no**'} |")
    n_ok = sum(r["ok"] for r in rows)
    out.append("")
    out.append(f"{n_ok} of {len(rows)} scenes pass (plan passes both gates, converged, within "
               f"{100 * TOLERANCE:.1f}% of the best of {rows[0]['dense_starts']} random starts and their refinement, and cheaper than every "
               "converged plan found that does not pass a gate).")
    if fit:
        out.append("")
        out.append(f"Gaze departure from a gate against its hand's arrival, {fit['n']} gates: departure = "
                   f"{fit['intercept']:.3f} s + {fit['slope']:.3f} x arrival (R^2 {fit['r2']:.3f}; residual SD "
                   f"{fit['residual_sd']:.3f} s against {fit['clock_sd']:.3f} s for a fixed clock time and "
                   f"{fit['lead_sd']:.3f} s for a fixed lead).")
    return "\n".join(out)


def departure_fit(rows: list[dict]) -> dict | None:
    """Least-squares departure = a + b * arrival over all gates that are fixated and passed."""
    pts = [(r["search"]["arrives_s"][g], r["search"]["leaves_s"][g]) for r in rows for g in ("left", "right")
           if r["search"]["arrives_s"][g] is not None and r["search"]["leaves_s"][g] is not None]
    if len(pts) < 3:
        return None
    x, y = np.array(pts).T
    b, a = np.polyfit(x, y, 1)
    res = y - (a + b * x)
    ss = float(np.sum((y - y.mean()) ** 2))
    return {"n": len(pts), "slope": float(b), "intercept": float(a),
            "r2": 1 - float(np.sum(res**2)) / ss if ss > 0 else 1.0,
            "residual_sd": float(np.std(res, ddof=2)) if len(pts) > 2 else 0.0,
            "clock_sd": float(np.std(y, ddof=1)), "lead_sd": float(np.std(x - y, ddof=1)),
            "mean_lead_s": float(np.mean(x - y))}


def scene_configs(args) -> list[tuple[str, list[str], str]]:
    """(label, overrides, config path) of every scene asked for."""
    out = [(Path(c).stem, [], c) for c in args.config]
    if args.shipped:  # the 12 scenes of the experiment (scene 01 is the default config's)
        out += [(p.stem[:2], [], str(p)) for p in sorted((ROOT / "configs" / "scenes").glob("[0-9][0-9]_*.yaml"))]
    for i, sc in enumerate(random_scenes(args.seed, args.random)):
        out.append((f"random {args.seed}/{i}", scene_overrides(sc), str(ROOT / "configs" / "default.yaml")))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", action="append", default=[])
    ap.add_argument("--shipped", action="store_true")
    ap.add_argument("--random", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--starts", type=int, default=200)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--json", default=None)
    ap.add_argument("--markdown", default=None)
    args = ap.parse_args(argv)
    if not (args.config or args.shipped or args.random):
        args.shipped = True
    rows = []
    for label, scene_ov, path in scene_configs(args):
        try:
            cfg = load_config(path, scene_ov + args.overrides + ["solver.verbose=0"])
        except ConfigError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        row = check_scene(label, cfg, args.starts, cfg["seed"] + len(rows))
        rows.append(row)
        s, d = row["search"], row["dense"]
        dense = "-" if d is None else (f"{d['cost']:.6f} ({row['dense_converged']}/{args.starts} converged, "
                                       f"{row['dense_time_s']:.0f} s)  excess {100 * row['excess']:+.2f}%")
        print(f"{label:12s} search {s['cost']:.6f} ({row['search_plans']} plans, {row['search_time_s']:.1f} s)  "
              f"dense {dense}  passes {s['passes']}  order {'>'.join(s['order'])}  "
              f"not passing {row['cheapest_not_passing']}  {'ok' if row['ok'] else 'FAIL'}", flush=True)
    fit = departure_fit(rows)
    text = markdown(rows, fit)
    print()
    print(text)
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "departure_fit": fit}, indent=2, default=float))
    if args.markdown:
        Path(args.markdown).write_text(text + "\n")
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
