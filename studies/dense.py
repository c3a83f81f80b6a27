"""The dense check of the search (the sweep job `dense`, sweeps/dense.yaml): on one scene, the
config's search against `starts` random starts solved by the same local solver, with the timing
of the dense search's 3 best plans refined like the search's own (so that the reference is at
least as good as the best random start).  A scene passes when the search's plan converged, passes
both gates, lies within 0.5% of the dense search's best and is cheaper than every converged plan
found that does not pass a gate.  The report (`dense_markdown`) also fits the gaze's departure
from each gate against its hand's arrival over all scenes: does the eye follow the hands or the
clock?
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from eyehand_casadi import runs
from eyehand_casadi.analysis.metrics import analyse
from eyehand_casadi.config import ConfigError
from eyehand_casadi.pipeline import build, local_solver, run_settings, search_plans, solution_arrays
from eyehand_casadi.search import Search, StartRunner, best_index, distinct_best, random_starts
from eyehand_casadi.sweep.reporting import SHORT, check_complete
from eyehand_casadi.sweep.table import read_table


TOLERANCE = 0.005


REFINE_DENSE = 3  # the dense search's best plans (one per order and routes) whose timing is refined too


def _quiet(msg: str):
    pass


def plan_facts(problem, result) -> dict:
    m = analyse(solution_arrays(problem, result))
    return {"cost": result.cost, "status": result.status, "passes": all(m["gates_passed"].values()),
            "order": m["fixation_order"],
            "lead_s": {g: v["lead_s"] for g, v in m["gaze_lead_s"].items()},
            "leaves_s": {g: v["gaze_leaves_s"] for g, v in m["gaze_lead_s"].items()},
            "arrives_s": {g: v["hand_passes_s"] for g, v in m["gaze_lead_s"].items()}}


def dense_search(s, problem, solve, n_starts: int) -> tuple[Search, int]:
    """The dense random search at the settings' step: `n_starts` random starts (drawn with the
    config's seed) solved by `solve`, then the timing of its REFINE_DENSE best plans (one per order
    and routes) refined like the search's own.  Returns the search (every plan solved) and how many
    of the random starts converged.  scripts/check_dense_refined.py refines its best plans further."""
    with StartRunner(solve, s.search.execution.workers) as runner:
        search = Search(problem, s.search.options, runner, echo=_quiet)
        search.solve(random_starts(problem, s.search.options, np.random.default_rng(s.seed), n_starts), report=False)
        n_converged = int(sum(r.converged for r in search.results))
        for i in distinct_best(search, REFINE_DENSE):
            search.refine_timing(i)
    return search, n_converged


def check_scene(cfg: dict, n_starts: int) -> dict:
    """The search and the dense search on the scene of `cfg` (module docstring), the random starts
    drawn with the config's seed."""
    s = run_settings(cfg)
    problem, _ = build(s, echo=_quiet)
    solve = local_solver(s, problem, None, 0, _quiet)
    t0 = time.perf_counter()
    ours = search_plans(s, problem, _quiet, _quiet)  # the config's search as eyehand-solve runs it
    t_ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    search, n_converged = dense_search(s, problem, solve, n_starts)
    t_dense = time.perf_counter() - t0
    dense = search.results
    facts = plan_facts(problem, ours.result)
    dense_facts = plan_facts(problem, dense[best_index(dense)]) if dense else None
    converged = sorted((r for r in list(ours.results) + list(dense) if r.converged), key=lambda r: r.cost)
    around = next((r.cost for r in converged if not plan_facts(problem, r)["passes"]), None)
    excess = (ours.result.cost - dense_facts["cost"]) / abs(dense_facts["cost"]) if dense else None
    ok = (facts["passes"] and ours.result.converged and (excess is None or excess <= TOLERANCE)
          and (around is None or around > ours.result.cost))
    return {"search": facts, "search_plans": len(ours.starts), "search_time_s": t_ours,
            "dense": dense_facts, "dense_starts": n_starts, "dense_time_s": t_dense,
            "dense_converged": n_converged, "dense_plans": len(dense),
            "excess": excess, "cheapest_not_passing": around, "ok": bool(ok)}


def dense_fields(check: dict) -> dict:
    """The sweep row's fields of a check."""
    s, d = check["search"], check["dense"]
    return {"status": "ok" if check["ok"] else "fail", "ok": check["ok"], "cost": s["cost"],
            "dense_cost": None if d is None else d["cost"], "excess": check["excess"], "passes": s["passes"],
            "fixation_order": ">".join(s["order"] or []), "lead_left_s": s["lead_s"]["left"],
            "lead_right_s": s["lead_s"]["right"], "cheapest_not_passing": check["cheapest_not_passing"],
            "search_plans": check["search_plans"], "dense_converged": check["dense_converged"]}


def check_dense_options(options: dict):
    """The dense job's option `starts`: an integer from 0 to 100000 (checked with the spec)."""
    starts = options.get("starts", 200)
    if not (isinstance(starts, int) and not isinstance(starts, bool) and 0 <= starts <= 100_000):
        raise ConfigError("options.starts: the job dense has one option, starts: an integer from 0 to 100000")


def dense_job(cfg: dict, options: dict, write_dir: Path) -> dict:
    """The sweep job `dense` (option `starts`, default 200): check_scene's check, as dense.json."""
    check_dense_options(options)
    starts = options.get("starts", 200)
    check = check_scene(cfg, starts)
    runs.write_dense(write_dir, cfg, check)
    return dense_fields(check)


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
            "residual_sd": float(np.std(res, ddof=2)), "clock_sd": float(np.std(y, ddof=1)),
            "lead_sd": float(np.std(x - y, ddof=1)), "mean_lead_s": float(np.mean(x - y))}


def _lead(lead: dict) -> str:
    return "/".join("-" if lead.get(g) is None else f"{lead[g]:.2f}" for g in ("left", "right"))


def dense_markdown(rows: list[dict]) -> str:
    """The dense table (rows: checks with their `scene`), its verdict and the departure fit."""
    out = ["| scene | search cost | dense best | excess | passes both gates | order | leads L/R [s] | "
           "cheapest plan not passing | ok |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s, d = r["search"], r["dense"]
        around = "-" if r["cheapest_not_passing"] is None else f"{r['cheapest_not_passing']:.4f}"
        excess = "-" if r["excess"] is None else f"{100 * r['excess']:+.2f}%"
        out.append(f"| {r['scene']} | {s['cost']:.5f} | {'-' if d is None else format(d['cost'], '.5f')} | {excess} | "
                   f"{'yes' if s['passes'] else '**no**'} | {'>'.join(SHORT.get(o, o) for o in s['order'])} | "
                   f"{_lead(s['lead_s'])} | {around} | {'yes' if r['ok'] else '**no**'} |")
    out += ["", f"{sum(r['ok'] for r in rows)} of {len(rows)} scenes pass (plan passes both gates, converged, within "
            f"{100 * TOLERANCE:.1f}% of the best of {rows[0]['dense_starts']} random starts and their refinement, and "
            "cheaper than every converged plan found that does not pass a gate)."]
    fit = departure_fit(rows)
    if fit:
        out += ["", f"Gaze departure from a gate against its hand's arrival, {fit['n']} gates: departure = "
                f"{fit['intercept']:.3f} s + {fit['slope']:.3f} x arrival (R^2 {fit['r2']:.3f}; residual SD "
                f"{fit['residual_sd']:.3f} s against {fit['clock_sd']:.3f} s for a fixed clock time and "
                f"{fit['lead_sd']:.3f} s for a fixed lead)."]
    return "\n".join(out) + "\n"


def dense_report(out: Path) -> tuple[str, list[dict], list, dict]:
    """(markdown, csv rows, no gallery) of the dense check (sweep job dense): every cell's dense.json."""
    table = read_table(out)
    check_complete(out, table)
    rows = []
    for _, row in table.iterrows():
        check = runs.read_json(out / row["run"] / runs.DENSE)
        rows.append(dict(check, scene=row["config"] if "config" in table.columns else row["label"]))
    csv_rows = [{"scene": r["scene"], "search_cost": r["search"]["cost"],
                 "dense_cost": None if r["dense"] is None else r["dense"]["cost"], "excess": r["excess"],
                 "passes": r["search"]["passes"], "cheapest_not_passing": r["cheapest_not_passing"], "ok": r["ok"]}
                for r in rows]
    return dense_markdown(rows), csv_rows, [], {}
