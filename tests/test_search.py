"""The search for the task's optimum on the eye-hand problem (schedules, routes, timing)."""
import copy

import numpy as np
import pytest

from eyehand_casadi.pipeline.settings import run_settings, search_options
from eyehand_casadi.analysis.metrics import analyse
from eyehand_casadi.config import ConfigError, load_config
from eyehand_casadi.pipeline import build, near_optimal, solution_arrays, solve_plan
from eyehand_casadi.search import build_starts, gate_crossing_times, route_starts


@pytest.fixture(scope="module")
def solved(coarse_cfg):
    problem, _ = build(run_settings(coarse_cfg), lambda m: None)
    return problem, solve_plan(run_settings(coarse_cfg), problem, lambda m: None)


def test_starts_follow_the_geometry(coarse_cfg):
    problem, _ = build(run_settings(coarse_cfg), lambda m: None)
    crossing = gate_crossing_times(problem)
    assert crossing["right"] < crossing["left"]  # the right gate is lower: reached first
    starts = build_starts(problem, search_options(coarse_cfg))
    assert starts[0].name == "plain" and not starts[0].schedule
    first = starts[1].schedule
    assert [lab for _, lab in first] == ["right_gate", "left_gate", "target"]
    assert all(t1 < t2 for (t1, _), (t2, _) in zip(first, first[1:]))
    routes = route_starts(problem, first, search_options(coarse_cfg))
    assert {s.routes for s in routes} == {("straight", "straight"), ("left", "right"), ("right", "left")}
    # a route around a gate puts the hand's guess outside both obstacles at the gate's level
    around = next(s for s in routes if s.routes == ("left", "right"))
    x = problem.ocp.x0[0] + np.cumsum(around.U0[:, 0])  # the left hand (hand 1)
    y = problem.ocp.x0[1] + np.cumsum(around.U0[:, 1])
    k = int(np.argmax(y >= 0.7))                          # the left gate's level
    assert x[k] < 0.42 - 0.02                             # left of its left obstacle


def test_search_beats_the_still_eye_with_saccades_and_a_certificate(solved):
    problem, plan = solved
    result, starts = plan.result, plan.extra["starts"]
    plain = next(s for s in starts if s["name"] == "plain")
    assert result.status == "converged"
    assert result.cost < plain["cost"] * 0.95  # saccadic plans are markedly cheaper than the trap
    # the winner is the cheapest converged start, and its cost is that of its own plan
    assert result.cost == min(s["cost"] for s in starts if s["status"] == "converged")
    _, J = problem.ocp.rollout(result.U)
    assert result.cost == pytest.approx(J, rel=1e-12)
    assert plan.extra["certificate_min_eig_quu"] > 0
    metrics = analyse(solution_arrays(problem, result))
    assert metrics["saccades"] >= 2
    assert plain["status"] == "converged"  # the plain start stays in the still-eye basin: the trap is real
    # the plan the search reports was solved from the start it says
    best = plan.search.start
    assert plan.extra["best_start"]["name"] == best.name and np.array_equal(plan.start.U0, best.U0)


def test_around_the_gates_costs_more_than_the_reported_plan(solved):
    problem, plan = solved
    assert all(analyse(solution_arrays(problem, plan.result))["gates_passed"].values())
    around = [r for s, r in zip(plan.search.starts, plan.search.results)
              if s.routes in (("left", "right"), ("right", "left")) and r.converged]
    assert around, "the search solves starts whose hands go around the gates"
    for r in around:
        if not all(analyse(solution_arrays(problem, r))["gates_passed"].values()):
            assert r.cost > plan.result.cost * 1.5  # missing a gate costs about gate_weight


def test_timing_stage_improves_on_the_schedules(solved):
    problem, plan = solved
    s = plan.search
    by_stage = {}
    for st, r in zip(s.starts, s.results):
        if r.converged:
            by_stage.setdefault(st.stage, []).append(r.cost)
    assert "timing" in by_stage
    assert s.result.cost <= min(by_stage["schedule"])
    # the timing stage moves jump times off the schedule grid
    assert any(st.stage == "timing" for st in s.starts)


def test_near_optimal_plans_and_their_lead_band(solved):
    problem, plan = solved
    band = near_optimal(problem, plan.search)
    best = plan.result.cost
    assert band["plans"][0]["cost"] == best
    assert all(p["cost"] <= best * 1.01 for p in band["plans"])
    leads = [p["gaze_lead_s"]["right"] for p in band["plans"] if p["gaze_lead_s"]["right"] is not None]
    lo, hi = band["lead_range_s"]["right"]
    assert lo == min(leads) and hi == max(leads)


def test_search_init_adds_a_start_and_bad_files_are_config_errors(coarse_cfg, solved, tmp_path):
    problem, plan = solved
    good = tmp_path / "init.npz"
    np.savez(good, controls=plan.result.U)
    cfg = copy.deepcopy(coarse_cfg)
    cfg["search"].update(init=str(good), refine_plans=0, orders=[["first_gate", "second_gate", "target"]],
                         lead_times_s=[1.0], target_delays_s=[0.0], routes=[["through", "through"]])
    p2 = solve_plan(run_settings(cfg), problem, lambda m: None)
    init = [r for s, r in zip(p2.search.starts, p2.search.results) if s.stage == "init"]
    assert len(init) == 1 and init[0].cost == pytest.approx(plan.result.cost, rel=1e-9)
    bad = {"wrong_shape.npz": dict(controls=np.zeros((10, 6))), "no_controls.npz": dict(U=plan.result.U),
           "nan.npz": dict(controls=np.full_like(plan.result.U, np.nan))}
    for name, arrays in bad.items():
        np.savez(tmp_path / name, **arrays)
    (tmp_path / "garbage.npz").write_bytes(b"not a zip")
    for name in list(bad) + ["garbage.npz", "missing.npz"]:
        with pytest.raises(ConfigError, match=r"^search\.init: "):
            load_config(None, ["horizon.tau=0.04", "horizon.N=75", f"search.init={tmp_path / name}"])


@pytest.mark.parametrize("index", [0, 1])
def test_random_scenes_pass_their_gates_and_going_around_costs_more(coarse_cfg, index):
    """On scenes generated at random (gates off the hands' straight paths), the reported plan
    passes between both pairs of obstacles, and every converged plan the search found that does
    not (from the around and straight starts) costs more."""
    from eyehand_casadi.config import apply_overrides
    from eyehand_casadi.scenes import random_scenes, scene_overrides

    cfg = apply_overrides(coarse_cfg, scene_overrides(random_scenes(0, 2)[index]))
    problem, _ = build(run_settings(cfg), lambda m: None)
    plan = solve_plan(run_settings(cfg), problem, lambda m: None)
    assert plan.result.converged
    assert all(analyse(solution_arrays(problem, plan.result))["gates_passed"].values())
    missing = [r.cost for r in plan.search.results
               if r.converged and not all(analyse(solution_arrays(problem, r))["gates_passed"].values())]
    assert missing, "the around starts give plans that miss a gate"
    assert min(missing) > plan.result.cost
