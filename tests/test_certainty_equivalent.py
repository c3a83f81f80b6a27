"""The certainty-equivalent planner: the same task planned as if the belief means were the truth."""
import copy

import casadi as ca
import numpy as np
import pytest

from eyehand_casadi.pipeline.settings import model_parameters, run_settings, scene, search_options
from eyehand_casadi.guesses import plain_guess
from eyehand_casadi.model import layout
from eyehand_casadi.model.belief import make_representation
from eyehand_casadi.model.costs import running_cost, terminal_cost
from eyehand_casadi.pipeline import build, gaze_travel, local_solver, solution_arrays, solve_plan
from eyehand_casadi.problem import build_problem
from eyehand_casadi.search import build_starts


@pytest.mark.parametrize("belief", ["isotropic", "diagonal", "full"])
def test_certainty_equivalent_costs_ignore_the_covariance(default_cfg, belief):
    """The CE costs are the belief costs at zero covariance (only the obstacle size left), and
    do not change with the covariance; the belief costs do."""
    params = model_parameters(default_cfg)
    rep = make_representation(belief)
    s, P, a = ca.SX.sym("s", 17), ca.SX.sym("P", rep.size), ca.SX.sym("a", 6)
    fns = {ce: ca.Function("c", [s, P, a], [running_cost(s, P, a, rep, params, ce), terminal_cost(s, P, rep, params, ce)])
           for ce in (False, True)}
    mean = scene(default_cfg).initial_mean()
    mean[layout.HAND2:layout.HAND2 + 2] = [0.64, 0.39]  # next to the right gate's first obstacle
    step = np.array([0.0, 0.01, 0.002, 0.01, 0.0, 0.0])
    zero = rep.pack_prior(np.zeros(layout.N_UNCERTAIN))
    wide = rep.pack_prior(np.full(layout.N_UNCERTAIN, 4e-4))
    narrow = rep.pack_prior(np.full(layout.N_UNCERTAIN, 1e-5))
    at_zero = [float(v) for v in fns[False](mean, zero, step)]
    for P_val in (wide, narrow, zero):
        assert [float(v) for v in fns[True](mean, P_val, step)] == pytest.approx(at_zero, rel=1e-12)
    assert float(fns[False](mean, wide, step)[1]) > at_zero[1] + 1.0  # the trace of the covariance


def test_certainty_equivalent_problem_shares_the_belief_dynamics(default_cfg):
    params, sc = model_parameters(default_cfg), scene(default_cfg)
    belief, ce = build_problem(params, sc, 6), build_problem(params, sc, 6, certainty_equivalent=True)
    assert ce.certainty_equivalent and not belief.certainty_equivalent and ce.ocp.name != belief.ocp.name
    U = plain_guess(sc, 6, params.tau)
    Xb, cost_b = belief.ocp.rollout(U)
    Xc, cost_c = ce.ocp.rollout(U)
    np.testing.assert_array_equal(Xb, Xc)  # the same EKF
    assert cost_c < cost_b  # no price on the uncertainty


def test_certainty_equivalent_optimum_keeps_the_eye_still(default_cfg, cache_dir):
    """The search's saccadic starts all end where the still-gaze start does: nothing in the CE cost
    rewards looking, so the eye's moves are pure cost and DDP removes them."""
    cfg = copy.deepcopy(default_cfg)
    cfg["horizon"].update(tau=0.075, N=40)  # the grid of test_simulate_cli: the same compiled code
    cfg["solver"]["verbose"] = 0
    cfg["search"]["enabled"] = False
    problem, _ = build(run_settings(cfg), lambda m: None, certainty_equivalent=True)
    plain = solve_plan(run_settings(cfg), problem, lambda m: None).result
    saccadic = [s for s in build_starts(problem, search_options(cfg)) if s.stage == "schedule"][:3]
    assert saccadic and all(gaze_travel({"mean": problem.split(problem.ocp.rollout(s.U0)[0])[0]}) > 0.3
                            for s in saccadic)
    solver = local_solver(run_settings(cfg), problem)
    assert plain.converged and gaze_travel(solution_arrays(problem, plain)) < 1e-9
    for start in saccadic:
        res = solver(start.U0)
        assert res.converged
        assert res.cost == pytest.approx(plain.cost, rel=1e-9)
        assert gaze_travel(solution_arrays(problem, res)) < 1e-6
    # the belief-space problem keeps a saccadic plan from the same start, cheaper than its still eye
    belief_problem, _ = build(run_settings(cfg), lambda m: None)
    belief_solver = local_solver(run_settings(cfg), belief_problem)
    still, looking = belief_solver(plain_guess(problem.scene, 40, problem.params.tau)), belief_solver(saccadic[0].U0)
    assert looking.cost < still.cost and gaze_travel(solution_arrays(belief_problem, looking)) > 0.3
