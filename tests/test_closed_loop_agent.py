"""The closed-loop agent of issue 21 at cheap settings (N 40, tau 0.075 s: 3 s), seeded 200-trial
sets of experiment-shaped (rigid, still) worlds: feedback on the mean never worse than open loop,
the belief-space agent better than certainty equivalence (McNemar), and the E_b[W] filter
consistent (NEES) where the W(mean) filter is not.  Measured figures: docs/results/closed-loop.md."""
from __future__ import annotations

import numpy as np
import pytest

from eyehand_casadi import config as config_mod
from eyehand_casadi.codegen import CodegenOptions
from eyehand_casadi.pipeline import build, ddp_solver
from eyehand_casadi.pipeline.settings import run_settings, search_options
from eyehand_casadi.search import build_starts
from eyehand_casadi.simulation import as_plan, sample_worlds
from eyehand_casadi.simulation.engine import TrialEngine
from eyehand_casadi.simulation.outcomes import evaluate_trials, paired_comparison

TRIALS = 200
RIGID = {"model": "rigid", "drift": False}


def cheap_plan(cache_dir, noise: str, certainty_equivalent: bool = False):
    """(cfg, problem, plan) at N 40: the belief plan from the search's first saccadic start, the
    certainty-equivalent one from the still-gaze start (where every start of its search ends)."""
    cfg = config_mod.load_config(None, ["horizon.tau=0.075", "horizon.N=40", "solver.verbose=0",
                                        f"model.observation_noise={noise}"])  # the cache: conftest's EYEHAND_CACHE_DIR
    s = run_settings(cfg)
    problem, _ = build(s, lambda m: None, certainty_equivalent=certainty_equivalent)
    stage = "plain" if certainty_equivalent else "schedule"
    start = next(s for s in build_starts(problem, search_options(cfg)) if s.stage == stage)
    res = ddp_solver(s, problem, echo=lambda m: None).solve(start.U0)
    assert res.converged
    return cfg, problem, as_plan(res)


def run(cfg, problem, plan, policy: str, cache_dir, world=RIGID):
    engine = TrialEngine(problem, CodegenOptions(cache_dir=str(cache_dir)))
    batch = engine.run(plan, policy, sample_worlds(problem, TRIALS, seed=0, world=world))
    out = evaluate_trials(problem, problem.times(), batch.true_states, batch.controls, cfg["scene"]["obstacle_size"])
    return out.failure, batch.nees


@pytest.fixture(scope="module")
def mean_setup(cache_dir):
    return cheap_plan(cache_dir, "mean")


def test_mean_feedback_is_never_worse_than_open_loop_in_rigid_worlds(mean_setup, cache_dir):
    """Measured with the search's plan: success 0.170 with mean feedback against 0.015 open loop."""
    cfg, problem, plan = mean_setup
    fail = {policy: run(cfg, problem, plan, policy, cache_dir)[0] for policy in ("open_loop", "mean_feedback")}
    paired = paired_comparison(fail["mean_feedback"], fail["open_loop"])
    assert fail["mean_feedback"].mean() <= fail["open_loop"].mean(), paired
    assert paired["mcnemar"]["p_two_sided"] < 0.01, paired  # and better, not only no worse


def test_belief_space_agent_beats_certainty_equivalence_in_rigid_worlds(mean_setup, cache_dir):
    """The default policy (mean feedback) in the experiment's worlds: the belief-space plan fails
    less often than the certainty-equivalent plan in the same worlds (McNemar exact p < 0.01;
    measured: success 0.170 against 0.005, p 2e-9, with the search's plans)."""
    cfg, problem, plan = mean_setup
    cfg_ce, problem_ce, plan_ce = cheap_plan(cache_dir, "mean", certainty_equivalent=True)
    belief, _ = run(cfg, problem, plan, "mean_feedback", cache_dir)
    ce, _ = run(cfg_ce, problem_ce, plan_ce, "mean_feedback", cache_dir)
    paired = paired_comparison(belief, ce)
    assert paired["difference"] < 0 and paired["mcnemar"]["p_two_sided"] < 0.01, paired


@pytest.mark.slow
def test_the_expected_noise_filter_is_consistent_and_the_mean_one_is_not(mean_setup, cache_dir):
    """The NEES of 14 uncertain coordinates, averaged over 200 trials and the 41 steps, against its
    expectation 14 for a consistent filter.  Measured (search's plans): E_b[W] 13.3, W(mean) 27.4.
    The claim is consistency to 10% (E_b[W]'s approximation error (docs/model.md) and the process
    noise the still scene does not have make the E_b[W] filter a little conservative); the W(mean)
    filter is overconfident by a factor of ~2."""
    cfg, problem, plan = cheap_plan(cache_dir, "expected")
    _, nees = run(cfg, problem, plan, "mean_feedback", cache_dir)
    assert abs(nees.mean() / 14 - 1) < 0.1, nees.mean()
    cfg, problem, plan = mean_setup
    _, nees = run(cfg, problem, plan, "mean_feedback", cache_dir)
    assert nees.mean() / 14 > 1.5, nees.mean()
