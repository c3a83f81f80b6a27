"""Refinement to convergence in the time step (eyehand_casadi/search/refine.py, issue 22).

The pure parts (the warm start's resampling, Richardson's estimate, the stopping rule) on hand-made
numbers; the levels and the record on a cheap problem (N 30 at tau 0.1 s, the numpy DDP reference,
two saccadic starts, at most two halvings: ~10 s); refine_levels 0 through eyehand-solve's
workflow, and a refined run's directory at its finest step (config.yaml, solution.npz, --from).
The default scene's figures are scripts/bench.py's (--refine) and docs/convergence.md's.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from eyehand_casadi import runs
from eyehand_casadi.config import ConfigError, load_config
from eyehand_casadi.pipeline import build, local_solver, run_settings, run_simulate, run_solve
from eyehand_casadi.search import run_search
from eyehand_casadi.search.refine import (RefineOptions, _moved, band_indices, plan_numbers, refine, resample_controls,
                                          richardson)

CHEAP = ["horizon.N=30", "horizon.tau=0.1", "codegen.enabled=false", "solver.verbose=0", "search.workers=1",
         "search.include_plain=false", "search.orders=[[first_gate, second_gate, target]]",
         "search.lead_times_s=[1.0, 0.7]", "search.target_delays_s=[0.0]", "search.routes=[[through, through]]",
         "search.refine_plans=0"]


# --- the pure parts ---------------------------------------------------------------------------------
def test_resampled_controls_pass_through_the_coarse_positions():
    rng = np.random.default_rng(0)
    U = rng.normal(size=(30, 6))
    fine = resample_controls(U, 0.1, 0.025, 120)
    assert fine.shape == (120, 6)
    coarse_pos, fine_pos = np.cumsum(U, axis=0), np.cumsum(fine, axis=0)
    np.testing.assert_allclose(fine_pos[3::4], coarse_pos, atol=1e-12)  # the same places at the same times
    np.testing.assert_allclose(resample_controls(U, 0.1, 0.05, 60), np.repeat(U / 2, 2, axis=0), atol=1e-12)


def test_richardson_recovers_the_error_and_order_of_a_power_law():
    taus = 0.02 / 2.0 ** np.arange(4)
    for p in (1.0, 2.0):
        values = list(0.6 + 3.0 * taus ** p)
        err, order, extrapolated = richardson(values)
        assert order == pytest.approx(p, rel=1e-9)
        assert err == pytest.approx(3.0 * taus[-1] ** p, rel=1e-9)
        assert extrapolated == pytest.approx(0.6, abs=1e-12)
    # two values: the formal first order; a sign change (not asymptotic): p = 1 as well
    assert richardson([1.0, 0.9])[1] == 1.0
    assert richardson([1.0, 0.9, 0.95])[1] == 1.0
    assert richardson([1.0]) == (None, None, None)


def _nums(cost, left, right):
    return {"cost": cost, "leads_s": {"left": left, "right": right}}


def test_stopping_rule_needs_both_leads_and_the_cost_within_tolerance():
    opts = RefineOptions(3, 0.01, 1e-3)
    a = _nums(0.6300, 0.150, 0.200)
    assert not _moved(a, _nums(0.63005, 0.155, 0.195), opts)
    assert _moved(a, _nums(0.63005, 0.161, 0.200), opts)     # a lead moved 0.011 s
    assert _moved(a, _nums(0.6308, 0.150, 0.200), opts)      # the cost 0.13 %
    assert _moved(a, _nums(0.6300, None, 0.200), opts)       # a lead vanished


def test_band_adds_the_plans_not_carried_within_its_window():
    from eyehand_casadi.pipeline.solve import _with_not_carried

    near = {"within": 0.01, "plans": [{"gaze_lead_s": {"left": 0.15, "right": 0.20}},
                                      {"gaze_lead_s": {"left": 0.13, "right": None}}]}
    record = {"not_carried": [
        {"cost_rel_best": 0.004, "leads_s": {"left": 0.30, "right": 0.10}},   # in the band's 1 %
        {"cost_rel_best": 0.02, "leads_s": {"left": 0.90, "right": 0.90}}]}   # outside it
    out = _with_not_carried(near, record)
    assert out["not_carried"] == record["not_carried"][:1]
    assert out["lead_range_with_not_carried_s"] == {"left": [0.13, 0.30], "right": [0.10, 0.20]}


# --- on a cheap problem -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def searched():
    s = run_settings(load_config(None, CHEAP))
    problem, _ = build(s, lambda m: None)
    search = run_search(problem, s.search.options, local_solver(s, problem), 1, lambda m: None)
    assert all(r.converged for r in search.results)

    def level_solver(tau, N):
        fine_settings = s.with_horizon(tau, N)
        fine, _ = build(fine_settings, lambda m: None)
        return fine, local_solver(fine_settings, fine)

    return s, problem, search, level_solver


@pytest.fixture(scope="module")
def refined(searched):
    cfg, problem, search, level_solver = searched
    plans = band_indices(problem, search, 1.0)  # a wide band: both starts followed
    assert len(plans) == 2 and plans[0] == search.best
    return refine(problem, search, plans, RefineOptions(2, 0.01, 1e-3), level_solver, 1, echo=lambda m: None)


def test_levels_halve_the_step_over_the_same_horizon(refined):
    levels = refined.record.levels
    assert 2 <= len(levels) <= 3
    for k, lv in enumerate(levels):
        assert lv.tau == pytest.approx(0.1 / 2 ** k) and lv.N == 30 * 2 ** k
    assert refined.problem.N == levels[-1].N and refined.problem.params.tau == pytest.approx(levels[-1].tau)
    assert refined.search.result.X.shape[0] == levels[-1].N + 1


def test_record_follows_the_stopping_rule(refined):
    rec = refined.record
    last, before = rec.levels[-1], rec.levels[-2]
    moved = _moved(before.__dict__, last.__dict__, RefineOptions(2, 0.01, 1e-3))
    assert rec.converged == (not moved)
    if not rec.converged:
        assert len(rec.levels) == 3  # the cap stopped it
    for earlier, later in zip(rec.levels[:-2], rec.levels[1:-1]):  # it did not stop too late
        assert _moved(earlier.__dict__, later.__dict__, RefineOptions(2, 0.01, 1e-3))
    err, p, _ = richardson([lv.cost for lv in rec.levels])
    assert rec.cost_error == pytest.approx(err) and rec.cost_order == p
    for g in ("left", "right"):
        assert rec.lead_error_s[g] >= 0.5 * last.tau
    json.dumps(rec.as_dict())  # summary.json's record is plain data


def _search_index(search, start):
    return next(k for k, s in enumerate(search.starts) if s.key == start.key)


def test_one_level_is_the_direct_solve_from_the_resampled_plan(searched):
    """refine_levels 1: the reported plan is the solve at tau/2 from the search's plan resampled
    (the record holds that solve's numbers)."""
    cfg, problem, search, level_solver = searched
    one = refine(problem, search, [search.best], RefineOptions(1, 0.01, 1e-3), level_solver, 1, echo=lambda m: None)
    last = one.record.levels[-1]
    fine, solve = level_solver(0.05, 60)
    direct = solve(resample_controls(search.result.U, 0.1, 0.05, 60))
    assert direct.converged and one.search.result.converged
    np.testing.assert_allclose(one.search.result.U, direct.U, atol=1e-9)
    nums = plan_numbers(fine, direct)
    assert last.cost == pytest.approx(nums["cost"], rel=1e-9)
    assert last.leads_s == pytest.approx(nums["leads_s"], abs=1e-9)


def test_finest_level_costs_what_a_direct_solve_at_that_step_costs(searched, refined):
    """The reported plan against a solve at the finest step from the search's plan resampled
    straight to it: the same cost to the rule's tolerance and the same fixation order.  (Their
    leads need not agree: at this coarse step the two solves end in neighbouring minima of equal
    cost whose right lead differs by 0.025 s; the default scene's figure is scripts/bench.py's.)"""
    cfg, problem, search, level_solver = searched
    last = refined.record.levels[-1]
    fine, solve = level_solver(last.tau, last.N)
    i = _search_index(search, refined.search.start)
    direct = solve(resample_controls(search.results[i].U, problem.params.tau, last.tau, last.N))
    assert direct.converged
    nums = plan_numbers(fine, direct)
    assert nums["cost"] == pytest.approx(last.cost, rel=1e-3)
    assert nums["fixation_order"] == last.fixation_order
    assert plan_numbers(fine, refined.search.result)["cost"] == pytest.approx(last.cost, rel=1e-12)


def test_carry_rule_solves_only_the_plans_near_the_best_at_the_next_level(searched):
    """carry_within 0: after level 1 only its best plan is solved at level 2, the other is listed
    in `not_carried` with its level-1 numbers (more expensive than the best there); the record
    counts the plans carried.  (Tolerances 1e-12: the rule cannot stop at level 1; band window 1:
    both plans stay in the band.)  The full run on 2 worker processes, the cut one in this process:
    the same solves give the same numbers on any number of workers."""
    cfg, problem, search, level_solver = searched
    plans = band_indices(problem, search, 1.0)
    full = refine(problem, search, plans, RefineOptions(2, 1e-12, 1e-12, 1.0), level_solver, 2, echo=lambda m: None,
                  within=1.0)
    cut = refine(problem, search, plans, RefineOptions(2, 1e-12, 1e-12, 0.0), level_solver, 1, echo=lambda m: None,
                 within=1.0)
    lv_full, lv_cut = full.record.levels, cut.record.levels
    assert [lv.plans for lv in lv_full] == [2, 2, 2] and [lv.carried for lv in lv_full] == [2, 2, None]
    assert [lv.plans for lv in lv_cut] == [2, 2, 1] and [lv.carried for lv in lv_cut] == [2, 1, None]
    assert lv_cut[1].cost == lv_full[1].cost and lv_cut[1].leads_s == lv_full[1].leads_s  # level 1: the same solves
    (dropped,) = cut.record.not_carried
    assert dropped["level"] == 1 and dropped["tau"] == pytest.approx(0.05) and dropped["cost_rel_best"] >= 0.0
    assert dropped["start"] != cut.search.start.name and len(cut.search.results) == 1
    # the plan carried is the level-1 best, solved at level 2 as the full run solved it
    i = next(k for k, s in enumerate(full.search.starts) if s.key == cut.search.start.key)
    assert cut.search.result.cost == full.search.results[i].cost
    np.testing.assert_array_equal(cut.search.result.U, full.search.results[i].U)


# --- the workflow -----------------------------------------------------------------------------------
def _solve(tmp_path, sets):
    cfg = load_config(None, CHEAP + ["output.figures=false", f"output.dir={tmp_path}"] + sets)
    run = run_solve(cfg, None, echo=lambda m: None)
    return run, json.loads((tmp_path / "summary.json").read_text())


def test_refine_levels_zero_keeps_the_single_step_result(tmp_path, searched):
    _, problem, search, _ = searched
    run, summary = _solve(tmp_path / "zero", ["horizon.refine_levels=0"])
    assert "discretisation" not in summary
    assert (summary["N"], summary["tau"]) == (30, 0.1)
    assert summary["cost"] == pytest.approx(search.result.cost, rel=1e-12)
    assert run.arrays["controls"].shape == (30, 6)


def test_solve_reports_the_finest_level(tmp_path, refined):
    run, summary = _solve(tmp_path / "one", ["horizon.refine_levels=1"])
    rec = summary["discretisation"]
    assert [lv["tau"] for lv in rec["levels"]] == [0.1, 0.05]
    assert (summary["N"], summary["tau"]) == (60, 0.05) and run.arrays["controls"].shape == (60, 6)
    assert summary["cost"] == pytest.approx(rec["levels"][-1]["cost"], rel=1e-12)
    assert summary["cost"] == pytest.approx(refined.record.levels[1].cost, rel=1e-9)
    for g in ("left", "right"):
        assert summary["gaze_lead_s"][g]["lead_s"] == pytest.approx(rec["levels"][-1]["leads_s"][g], abs=1e-12)
    band = summary["near_optimal"]
    assert band["plans"] and all(p["cost"] >= summary["cost"] for p in band["plans"])


def test_refine_levels_outside_its_range_is_a_config_error():
    with pytest.raises(ConfigError, match="horizon.refine_levels"):
        load_config(None, ["horizon.refine_levels=-1"])


def test_a_refined_run_s_directory_is_at_its_finest_step(tmp_path, refined):
    """config.yaml states the problem solution.npz solves (the finest step, no further refinement),
    the search's step is in the record, and the directory serves as --from with that config; with
    the config it was refined from, --from says which config to pass (one line, no shape error)."""
    run, summary = _solve(tmp_path / "run", ["horizon.refine_levels=1"])
    written = load_config(tmp_path / "run" / runs.CONFIG)
    assert (written["horizon"]["tau"], written["horizon"]["N"], written["horizon"]["refine_levels"]) == (0.05, 60, 0)
    rec = summary["discretisation"]
    assert (rec["search_tau"], rec["search_N"]) == (0.1, 30)
    assert runs.read_run_solution(tmp_path / "run")["controls"].shape == (written["horizon"]["N"], 6)
    assert run.config == written  # the in-memory run (eyehand_casadi.solve's Run.config) as its config.yaml
    trials = ["simulate.trials=2", "simulate.workers=1", "simulate.policy=open_loop", "output.figures=false"]
    original = load_config(None, CHEAP + trials + [f"output.dir={tmp_path / 'sim0'}"])
    with pytest.raises(ConfigError, match=r"^--from: .* refined to tau 0.05 s \(N 60\); pass the config it states"):
        run_simulate(original, None, str(tmp_path / "run"), echo=lambda m: None)
    cfg = load_config(tmp_path / "run" / runs.CONFIG, trials + [f"output.dir={tmp_path / 'sim'}"])
    out = run_simulate(cfg, None, str(tmp_path / "run"), echo=lambda m: None)
    assert out.report["plans"]["belief"]["source"] == str(tmp_path / "run" / runs.SOLUTION)
    assert out.report["settings"]["N"] == 60 and out.report["settings"]["tau"] == 0.05
    # the certainty-equivalent plan: searched at the belief plan's search step, refined to its step
    ce = out.report["plans"]["certainty_equivalent"]["discretisation"]
    assert [lv["tau"] for lv in ce["levels"]] == [0.1, 0.05] and [lv["N"] for lv in ce["levels"]] == [30, 60]


def test_min_levels_goes_on_past_the_rule(searched):
    """RefineOptions.min_levels: with tolerances the first halving meets, the rule stops at level 1;
    with min_levels 2 the plan is refined twice and the record still says converged."""
    cfg, problem, search, level_solver = searched
    loose = RefineOptions(2, 10.0, 10.0)
    stop = refine(problem, search, [search.best], loose, level_solver, 1, echo=lambda m: None)
    on = refine(problem, search, [search.best], RefineOptions(2, 10.0, 10.0, min_levels=2), level_solver, 1,
                echo=lambda m: None)
    assert [lv.N for lv in stop.record.levels] == [30, 60] and stop.record.converged
    assert [lv.N for lv in on.record.levels] == [30, 60, 120] and on.record.converged
    assert on.record.levels[1].cost == stop.record.levels[1].cost  # the same first halving


def test_simulate_refines_both_plans_to_one_step(tmp_path, refined):
    """eyehand-simulate refines its belief plan like eyehand-solve, and the certainty-equivalent
    plan by as many halvings, so the trials run at the belief plan's finest step; its config.yaml
    states that step (no further refinement, the replanning period the same in seconds) and the
    directory serves as --from with it (both plans read, none solved)."""
    sets = ["simulate.trials=2", "simulate.workers=1", "simulate.policy=open_loop", "output.figures=false",
            "horizon.refine_levels=1", "simulate.replan_every=4"]
    out = run_simulate(load_config(None, CHEAP + sets + [f"output.dir={tmp_path / 'sim'}"]), None, echo=lambda m: None)
    assert (out.report["settings"]["N"], out.report["settings"]["tau"]) == (60, 0.05)
    for which in ("belief", "certainty_equivalent"):
        rec = out.report["plans"][which]["discretisation"]
        assert [lv["N"] for lv in rec["levels"]] == [30, 60], which
        assert out.report["plans"][which]["cost"] == pytest.approx(rec["levels"][-1]["cost"], rel=1e-12)
    assert out.report["plans"]["belief"]["cost"] == pytest.approx(refined.record.levels[1].cost, rel=1e-9)
    # the certainty-equivalent plan was refined on its own problem (not the belief-space one's)
    fine = run_settings(load_config(tmp_path / "sim" / runs.CONFIG))
    ce_problem, _ = build(fine, lambda m: None, certainty_equivalent=True)
    with np.load(tmp_path / "sim" / runs.SOLUTION_CE) as z:
        _, ce_cost = ce_problem.ocp.rollout(z["controls"])
    assert ce_cost == pytest.approx(out.report["plans"]["certainty_equivalent"]["cost"], rel=1e-9)
    written = load_config(tmp_path / "sim" / runs.CONFIG)
    assert (written["horizon"]["N"], written["horizon"]["refine_levels"], written["simulate"]["replan_every"]) == (60, 0, 8)
    with np.load(tmp_path / "sim" / runs.TRIALS) as z:
        assert z["belief_controls"].shape[1] == 60
    again = run_simulate(load_config(tmp_path / "sim" / runs.CONFIG, [f"output.dir={tmp_path / 'again'}"]), None,
                         str(tmp_path / "sim"), echo=lambda m: None)
    assert all(p["source"].startswith(str(tmp_path / "sim")) for p in again.report["plans"].values())


def test_a_worker_solve_of_the_certainty_equivalent_twin_solves_that_problem():
    """WorkerSolve (the search's and the refinement's starts on dask workers) builds the problem
    it was asked for: the certainty-equivalent twin's result is the local CE solver's, not the
    belief-space problem's (outside a dask worker it builds once, in this process)."""
    from eyehand_casadi.guesses import plain_guess
    from eyehand_casadi.pipeline.build import WorkerSolve

    s = run_settings(load_config(None, CHEAP))
    ce, _ = build(s, lambda m: None, certainty_equivalent=True)
    U0 = plain_guess(ce.scene, ce.N, ce.params.tau)
    local = local_solver(s, ce)(U0)
    remote = WorkerSolve(s, s.solver, certainty_equivalent=True)(U0)
    belief = WorkerSolve(s, s.solver)(U0)
    assert remote.cost == pytest.approx(local.cost, rel=1e-9)
    assert abs(belief.cost - local.cost) > 1e-3 * abs(local.cost)  # the two problems differ at this plan
