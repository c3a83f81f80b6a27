"""The closed loop's outcomes over world models and policies, for the plans of one run directory.

Reads the belief-space and certainty-equivalent plans of an `eyehand-simulate` run directory
(--from, solved with --config and --set), runs both planners' trials in the same sampled worlds
for each (world model, drift, policy) asked for, and prints one markdown table: success with its
95% Wilson interval per planner, the paired failure difference (belief - CE) with McNemar's exact
p, and each planner's NEES (mean over trials and steps, the fraction of steps whose trial mean lies
in the chi-square band).  --json writes the rows.

    nice .venv/bin/python scripts/closed_loop_matrix.py --config C --from RUN [--set K=V ...]
        [--trials 1000] [--worlds rigid independent nominal] [--drift true false]
        [--policies open_loop feedback mean_feedback] [--json rows.json]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from eyehand_casadi import config as config_mod
from eyehand_casadi.pipeline import PLANNERS, check_from_dir, codegen_options, plan_policies, run_settings
from eyehand_casadi.simulation import sample_worlds
from eyehand_casadi.simulation.engine import TrialEngine
from eyehand_casadi.simulation.outcomes import aggregate, compare_planners, evaluate_trials


def rate(p: dict) -> str:
    return f"{p['p']:.3f} [{p['ci95'][0]:.3f}, {p['ci95'][1]:.3f}]"


def run(args) -> list[dict]:
    cfg = config_mod.load_config(args.config, args.set)
    source = check_from_dir(args.from_dir, cfg)
    quiet = lambda m: None  # noqa: E731
    _, planned = plan_policies(run_settings(cfg), source, quiet, quiet)
    engines = {w: TrialEngine(planned[w].problem, codegen_options(cfg), args.workers) for w in PLANNERS}
    size = cfg["scene"]["obstacle_size"]
    rows = []
    for model in args.worlds:
        for drift in args.drift:
            worlds = sample_worlds(planned["belief"].problem, args.trials, cfg["seed"],
                                   {"model": model, "prior_scale": 1.0, "scene": None, "drift": drift == "true"})
            for policy in args.policies:
                t0 = time.perf_counter()
                out, agg = {}, {}
                for w in PLANNERS:
                    pr = planned[w].problem
                    batch = engines[w].run(planned[w].arrays, policy, worlds)
                    out[w] = evaluate_trials(pr, pr.times(), batch.true_states, batch.controls, size)
                    agg[w] = aggregate(out[w], batch.nees, batch.nees_dof)
                f = compare_planners(out["belief"], out["certainty_equivalent"])["failure"]
                rows.append({"world": model, "drift": drift, "policy": policy, "trials": args.trials,
                             "success": {w: agg[w]["success"] for w in PLANNERS},
                             "collision": {w: agg[w]["collision"]["p"] for w in PLANNERS},
                             "nees": {w: {k: agg[w]["nees"][k] for k in ("mean", "band_per_step",
                                                                          "fraction_of_steps_in_band")}
                                      for w in PLANNERS},
                             "failure_difference": f["difference"], "difference_ci95": f["difference_ci95"],
                             "mcnemar_p": f["mcnemar"]["p_two_sided"], "seconds": time.perf_counter() - t0})
    return rows


def table(rows: list[dict]) -> str:
    head = ("| world | drift | policy | success belief | success CE | failure diff (belief - CE) | McNemar p "
            "| NEES belief (in band) | NEES CE (in band) |\n|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        n = r["nees"]
        lines.append(f"| {r['world']} | {r['drift']} | {r['policy']} | {rate(r['success']['belief'])} | "
                     f"{rate(r['success']['certainty_equivalent'])} | {r['failure_difference']:+.3f} "
                     f"[{r['difference_ci95'][0]:+.3f}, {r['difference_ci95'][1]:+.3f}] | {r['mcnemar_p']:.2g} | "
                     f"{n['belief']['mean']:.1f} ({n['belief']['fraction_of_steps_in_band']:.2f}) | "
                     f"{n['certainty_equivalent']['mean']:.1f} ({n['certainty_equivalent']['fraction_of_steps_in_band']:.2f}) |")
    band = rows[0]["nees"]["belief"]["band_per_step"] if rows else [0, 0]
    lines.append(f"\nNEES band of a per-step trial mean (14 dof, {rows[0]['trials'] if rows else 0} trials): "
                 f"[{band[0]:.2f}, {band[1]:.2f}]")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--from", dest="from_dir", required=True)
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--worlds", nargs="+", default=["rigid", "independent"])
    ap.add_argument("--drift", nargs="+", default=["false"], choices=["true", "false"])
    ap.add_argument("--policies", nargs="+", default=["open_loop", "feedback", "mean_feedback"])
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    rows = run(args)
    print(table(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
