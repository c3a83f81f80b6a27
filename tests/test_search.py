"""The gaze-schedule search on the eye-hand problem (issue: DDP and the search)."""
import copy

import pytest

from eyehand_casadi.analysis.metrics import analyse
from eyehand_casadi.pipeline import build, solution_arrays, solve_plan
from eyehand_casadi.search import build_starts, gate_crossing_times


@pytest.fixture(scope="module")
def coarse_cfg(default_cfg, cache_dir):
    # The default problem on a coarser grid (tau = 0.04 s, N = 75: still 3 s), to keep CI short.
    cfg = copy.deepcopy(default_cfg)
    cfg["horizon"].update(tau=0.04, N=75)
    cfg["codegen"]["cache_dir"] = str(cache_dir)
    cfg["solver"]["verbose"] = 0
    return cfg


@pytest.fixture(scope="module")
def solved(coarse_cfg):
    problem, _ = build(coarse_cfg, lambda m: None)
    result, extra, _ = solve_plan(coarse_cfg, problem, lambda m: None)
    return problem, result, extra


def test_starts_follow_the_geometry(coarse_cfg):
    problem, _ = build(coarse_cfg, lambda m: None)
    crossing = gate_crossing_times(problem)
    assert crossing["right"] < crossing["left"]  # the right gate is lower: reached first
    starts = build_starts(problem, coarse_cfg["search"])
    assert starts[0].name == "plain" and not starts[0].schedule
    first = starts[1].schedule
    assert [lab for _, lab in first] == ["right_gate", "left_gate", "target"]
    assert all(t1 < t2 for (t1, _), (t2, _) in zip(first, first[1:]))


def test_search_beats_the_still_eye_with_saccades_and_a_certificate(solved):
    problem, result, extra = solved
    starts = extra["starts"]
    plain = next(s for s in starts if s["name"] == "plain")
    assert result.status == "converged"
    assert result.cost < plain["cost"] * 0.95  # saccadic plans are markedly cheaper than the trap
    assert result.cost == min(s["cost"] for s in starts)
    assert extra["certificate_min_eig_quu"] > 0
    metrics = analyse(solution_arrays(problem, result))
    assert metrics["saccades"] >= 2
    # the plain start stays in the still-eye basin: the trap is real
    assert plain["status"] == "converged"
