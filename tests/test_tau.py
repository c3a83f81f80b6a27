"""The plan as tau -> 0: the model's rates make one schedule give the same behaviour at any step."""
import copy

import numpy as np
import pytest

from eyehand_casadi.pipeline.settings import run_settings, search_options
from eyehand_casadi.analysis.metrics import analyse
from eyehand_casadi.pipeline import build, local_solver, solution_arrays
from eyehand_casadi.search import make_start


@pytest.fixture(scope="module")
def plans(default_cfg, cache_dir):
    """The default scene's best schedule (right gate at once, left gate at 1.0 s, target at 2.15 s)
    solved by DDP at three steps, 3 s each."""
    out = {}
    for tau in (0.04, 0.02, 0.01):
        cfg = copy.deepcopy(default_cfg)
        cfg["horizon"].update(tau=tau, N=int(round(3.0 / tau)))
        cfg["solver"]["verbose"] = 0
        problem, _ = build(run_settings(cfg), lambda m: None)
        schedule = ((0.04, "right_gate"), (1.0, "left_gate"), (2.15, "target"))
        start = make_start(problem, schedule, ("through", "through"), "schedule", search_options(cfg))
        res = local_solver(run_settings(cfg), problem)(start.U0)
        out[tau] = (res, analyse(solution_arrays(problem, res)))
    return out


def test_one_schedule_gives_the_same_behaviour_at_every_step(plans):
    orders = {tau: m["fixation_order"] for tau, (_, m) in plans.items()}
    assert all(o == ["right_gate", "left_gate", "target"] for o in orders.values()), orders
    for tau, (res, m) in plans.items():
        assert res.converged and all(m["gates_passed"].values())
    # the leads at the two finest steps agree to 0.03 s (the criterion)
    leads = {tau: {g: v["lead_s"] for g, v in m["gaze_lead_s"].items()} for tau, (_, m) in plans.items()}
    for gate in ("left", "right"):
        assert abs(leads[0.02][gate] - leads[0.01][gate]) <= 0.03, leads
    # the cost moves by well under 1% per halving of the step
    costs = [plans[tau][0].cost for tau in (0.04, 0.02, 0.01)]
    assert max(costs) - min(costs) <= 0.01 * min(costs), costs


def test_saccades_last_the_same_time_at_every_step(plans):
    """A saccade is a movement of finite duration, not one step: its duration at tau 0.01 is
    within a coarse step of its duration at tau 0.02 (it would halve if saccades took one step)."""
    dur = {tau: np.array([s["end_s"] - s["start_s"] for s in m["saccade_list"]]) for tau, (_, m) in plans.items()}
    assert len(dur[0.02]) == len(dur[0.01]) == 3
    assert np.all(dur[0.01] >= 0.04) and np.all(np.abs(dur[0.01] - dur[0.02]) <= 0.04), dur
