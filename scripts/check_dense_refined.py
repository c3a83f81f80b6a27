#!/usr/bin/env python3
"""Issue 22's dense check at the refined step: is eyehand-solve's refined result within 0.5% of a
dense random search's best, refined to the same step?

    python scripts/check_dense_refined.py CONFIG ... [--set KEY=VALUE ...] [--starts 200]
                                          [--json FILE] [--markdown FILE]

Per scene (config):
  (a) the reported result, as eyehand-solve gives it: the search at the config's step, then the
      refinement to convergence (horizon.refine_levels): cost, finest step, leads, fixation order
      (scripts/check_refined_scenes.py's `check`);
  (b) the dense random search at the search's step (studies/dense.py's `dense_search`: `--starts`
      random starts drawn with the config's seed, the timing of its 3 best plans refined);
  (c) its 3 best converged plans, one per (fixation order, routes), refined by
      `search.refine.refine` with the whole band carried (carry_within 1, no band window, no
      stopping rule) through every halving down to the reported plan's finest step, each level
      built as eyehand-solve builds it (pipeline.solve.level_solver);
  (d) the verdict: reported cost <= (1 + 0.005) x the dense-refined best; also the signed relative
      difference (reported - dense) / |dense| and whether the dense-refined best has the reported
      fixation order.

One progress line per scene; --json is rewritten whole (atomically) after every scene, --markdown
at the end.  Exit 0 when every scene passes, 1 otherwise, 2 (one line) on bad input.  Slow: each
scene is one eyehand-solve plus `--starts` local solves at the search's step plus 3 plans refined;
run it with nice.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "scripts")]

from check_refined_scenes import check as reported_result  # noqa: E402
from eyehand_casadi.config import ConfigError, load_config  # noqa: E402
from eyehand_casadi.io import write_bytes_atomic, write_json_atomic  # noqa: E402
from eyehand_casadi.pipeline import build, local_solver, run_settings  # noqa: E402
from eyehand_casadi.pipeline.solve import level_solver  # noqa: E402
from eyehand_casadi.search import distinct_best  # noqa: E402
from eyehand_casadi.search.refine import RefineOptions, plan_numbers, refine  # noqa: E402
from eyehand_casadi.search.starts import SearchResult  # noqa: E402
from studies.dense import REFINE_DENSE, TOLERANCE, dense_search  # noqa: E402

QUIET = ["output.figures=false", "solver.verbose=0"]


def _quiet(*args, **kwargs):
    pass


def halvings(tau: float, finest_tau: float) -> int:
    """How many halvings take the search's step `tau` to `finest_tau` (a whole number, >= 0)."""
    k = math.log2(tau / finest_tau)
    if abs(k - round(k)) > 1e-6 or round(k) < 0:
        raise ValueError(f"the finest step {finest_tau} is not the search's step {tau} halved a whole number of times")
    return int(round(k))


def plan_row(problem, result, start) -> dict:
    """A plan's numbers at its problem's step (plan_numbers), with that step, N and its start."""
    return {**plan_numbers(problem, result), "tau": problem.params.tau, "N": problem.N, "start": start.name,
            "routes": list(start.routes), "status": result.status, "converged": bool(result.converged)}


def refine_to(problem, search, plans: list[int], levels: int, level_solver_at, workers: int):
    """The search's `plans` (the first its best) re-solved through `levels` halvings of the step,
    every plan carried to every level (carry_within 1, band window infinite) and no stopping
    rule (tolerances 0: every level is "moved"): a search.refine.Refinement at the finest step."""
    opts = RefineOptions(levels, lead_tol_s=0.0, cost_tol=0.0, carry_within=1.0)
    band = SearchResult(search.starts, search.results, plans[0], 0.0)
    return refine(problem, band, plans, opts, level_solver_at, workers, None, echo=_quiet, within=math.inf)


def dense_refined(cfg: dict, n_starts: int, finest_tau: float) -> dict:
    """(b) and (c) of the module docstring on the scene of `cfg`: the dense search's best at the
    search's step, its REFINE_DENSE best plans and their best at `finest_tau`."""
    s = run_settings(cfg)
    problem, _ = build(s, echo=_quiet)
    search, n_converged = dense_search(s, problem, local_solver(s, problem, None, 0, _quiet), n_starts)
    plans = distinct_best(search, REFINE_DENSE)
    if not plans:
        return {"search_step": None, "refined": [], "best": None, "converged_starts": n_converged}
    at_search = [plan_row(problem, search.results[i], search.starts[i]) for i in plans]
    levels = halvings(s.tau, finest_tau)
    if levels == 0:
        refined = at_search
    else:
        ref = refine_to(problem, search, plans, levels, level_solver(s, None), s.search.execution.workers)
        refined = [plan_row(ref.problem, r, st) for st, r in zip(ref.search.starts, ref.search.results)]
    converged = [r for r in refined if r["converged"]] or refined
    return {"search_step": at_search, "refined": refined, "best": min(converged, key=lambda r: r["cost"]),
            "converged_starts": n_converged}


def verdict(reported_cost: float, dense_best_cost: float | None) -> dict:
    """(d): the signed relative difference (reported - dense) / |dense| and whether the reported
    cost is within TOLERANCE above the dense-refined best (no dense plan: nothing to beat, passes)."""
    if dense_best_cost is None:
        return {"rel_diff": None, "ok": True}
    rel = (reported_cost - dense_best_cost) / abs(dense_best_cost)
    return {"rel_diff": rel, "ok": bool(reported_cost <= dense_best_cost + TOLERANCE * abs(dense_best_cost))}


def check_scene(path: str, sets: list[str], n_starts: int, out: Path) -> dict:
    """One scene: (a)-(d) of the module docstring."""
    t0 = time.perf_counter()
    rep = reported_result(path, sets, out)
    t1 = time.perf_counter()
    dense = dense_refined(load_config(path, sets + QUIET), n_starts, rep["tau"])
    best = dense["best"]
    row = {"config": path, "scene": Path(path).stem, "reported": rep, "dense": dense,
           **verdict(rep["cost_refined"], None if best is None else best["cost"]),
           "starts": n_starts, "same_order": None if best is None else best["fixation_order"] == rep["order_refined"],
           "time_reported_s": t1 - t0, "time_dense_s": time.perf_counter() - t1,
           "load": "%.1f" % os.getloadavg()[0]}
    return row


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:+.3f}%"


def _yes(v) -> str:
    return "-" if v is None else ("yes" if v else "**no**")


def progress_line(r: dict) -> str:
    rep, best = r["reported"], r["dense"]["best"]
    at_search = r["dense"]["search_step"]
    return (f"{r['scene']} | {rep['cost_refined']:.6f} @ {rep['tau']:g} | "
            f"{'-' if not at_search else format(at_search[0]['cost'], '.6f')} | "
            f"{'-' if best is None else format(best['cost'], '.6f') + ' @ ' + format(best['tau'], 'g')} | "
            f"{_pct(r['rel_diff'])} | {_yes(r['same_order'])} | {_yes(r['ok'])} | "
            f"{r['time_reported_s']:.0f} + {r['time_dense_s']:.0f} s ({r['load']})")


def markdown(rows: list[dict]) -> str:
    """The table of docs/convergence.md: scene, reported cost and step, dense-refined best, the
    relative difference, same fixation order, pass."""
    out = ["| scene | reported cost (tau s) | dense-refined best | relative difference | same order | pass |",
           "|---|---|---|---|---|---|"]
    for r in rows:
        rep, best = r["reported"], r["dense"]["best"]
        out.append(f"| {r['scene']} | {rep['cost_refined']:.6f} ({rep['tau']:g}) | "
                   f"{'-' if best is None else format(best['cost'], '.6f')} | {_pct(r['rel_diff'])} | "
                   f"{_yes(r['same_order'])} | {_yes(r['ok'])} |")
    starts = sorted({r["starts"] for r in rows})
    out += ["", f"{sum(r['ok'] for r in rows)} of {len(rows)} scenes pass (reported cost at most "
            f"{100 * TOLERANCE:.1f}% above the best of the dense search's {REFINE_DENSE} best plans, from "
            f"{'/'.join(map(str, starts))} random starts, refined to the reported step)."]
    return "\n".join(out) + "\n"


def parse(argv) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("configs", nargs="+")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--starts", type=int, default=200)
    ap.add_argument("--json", default=None)
    ap.add_argument("--markdown", default=None)
    args = ap.parse_args(argv)
    if args.starts < 1:
        raise ConfigError(f"--starts: expected a whole number >= 1, got {args.starts}")
    for path in args.configs:  # every config read before anything runs: bad input fails at once
        load_config(path, args.set + QUIET)
    return args


def main(argv=None) -> int:
    try:
        args = parse(argv)
    except (ConfigError, OSError) as e:
        print(f"check_dense_refined: {e}", file=sys.stderr)
        return 2
    print("scene | reported cost @ tau | dense best @ search step | dense-refined best @ tau | relative difference "
          "| same order | pass | time reported + dense (load)", flush=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, path in enumerate(args.configs):
            rows.append(check_scene(path, args.set, args.starts, Path(tmp) / f"run{i}"))
            print(progress_line(rows[-1]), flush=True)
            if args.json:
                write_json_atomic(args.json, rows)
    if args.markdown:
        write_bytes_atomic(args.markdown, markdown(rows).encode())
    bad = [r["scene"] for r in rows if not r["ok"]]
    print(f"{len(rows) - len(bad)} of {len(rows)} scenes within {100 * TOLERANCE:.1f}% of the dense-refined best"
          + (f"; not: {', '.join(bad)}" if bad else ""))
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
