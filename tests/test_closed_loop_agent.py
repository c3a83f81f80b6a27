"""The closed-loop agent of issue 21 at cheap settings (N 40, tau 0.075 s: 3 s), seeded 200-trial
sets of experiment-shaped (rigid, still) worlds: the default policy and feedback on the mean never
worse than open loop, the belief-space agent better than certainty equivalence (McNemar), the
default policy better than mean feedback, the E_b[W] filter consistent (NEES) where the W(mean)
filter is not, and a replan's first step from the trial's belief no longer raising the cost.
Measured figures: docs/results/closed-loop.md."""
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
from eyehand_casadi.simulation.plans import TrialPlan, checked_plan
from eyehand_casadi.simulation.replan import Replanner, default_solver_factory
from eyehand_casadi.solvers.ddp import DDPSolver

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


@pytest.mark.parametrize("policy", ["default", "mean_feedback"])
def test_feedback_policy_is_never_worse_than_open_loop_in_rigid_worlds(mean_setup, cache_dir, policy):
    """Measured with the search's plan: success 0.500 with the default (gate_feedback) and 0.170
    with mean feedback, against 0.015 open loop."""
    cfg, problem, plan = mean_setup
    policy = cfg["simulate"]["policy"] if policy == "default" else policy
    fail = {p: run(cfg, problem, plan, p, cache_dir)[0] for p in ("open_loop", policy)}
    paired = paired_comparison(fail[policy], fail["open_loop"])
    assert fail[policy].mean() <= fail["open_loop"].mean(), paired
    assert paired["mcnemar"]["p_two_sided"] < 0.01, paired  # and better, not only no worse


def test_belief_space_agent_beats_certainty_equivalence_in_rigid_worlds(mean_setup, cache_dir):
    """The default policy in the experiment's worlds: the belief-space plan fails less often than
    the certainty-equivalent plan in the same worlds (McNemar exact p < 0.01; measured with the
    search's plans: success 0.500 against 0.030, 200 trials)."""
    cfg, problem, plan = mean_setup
    policy = cfg["simulate"]["policy"]
    cfg_ce, problem_ce, plan_ce = cheap_plan(cache_dir, "mean", certainty_equivalent=True)
    belief, _ = run(cfg, problem, plan, policy, cache_dir)
    ce, _ = run(cfg_ce, problem_ce, plan_ce, policy, cache_dir)
    paired = paired_comparison(belief, ce)
    assert paired["difference"] < 0 and paired["mcnemar"]["p_two_sided"] < 0.01, paired


def test_the_default_policy_succeeds_more_often_than_mean_feedback(mean_setup, cache_dir):
    """The success claim at cheap settings: the default policy (gate_feedback: each hand's
    reference moved with its gate's estimated centre) succeeds more often than mean feedback in
    the same 200 rigid worlds, McNemar p < 0.01, with both filters (measured with the search's
    plans: W(mean) 0.500 against 0.170, E_b[W] 0.590 against 0.260)."""
    for cfg, problem, plan in (mean_setup, cheap_plan(cache_dir, "expected")):
        policy = cfg["simulate"]["policy"]
        assert policy == "gate_feedback"
        fail = {p: run(cfg, problem, plan, p, cache_dir)[0] for p in (policy, "mean_feedback")}
        paired = paired_comparison(fail[policy], fail["mean_feedback"])
        assert paired["difference"] < 0 and paired["mcnemar"]["p_two_sided"] < 0.01, paired


class RecordingSolver:
    """A DDPSolver that keeps each solve's (U0, X0, result)."""

    def __init__(self, ocp, codegen):
        self.inner = DDPSolver(ocp, codegen=codegen, log=lambda m: None)
        self.problem, self.engine, self.solves = self.inner.problem, self.inner.engine, []

    def solve(self, U0, X0=None):
        res = self.inner.solve(U0, X0)
        self.solves.append((U0, X0, res))
        return res


def test_a_replan_starts_from_a_feasible_rollout_and_its_first_step_does_not_raise_the_cost(mean_setup, cache_dir):
    """Issue 10's note: handed the shifted plan (U0, X0) itself, DDP's first step from a trial's
    belief b != X0[0] was a tracking step accepted at the first finite alpha, whatever its cost
    (0.61 -> 3.65; measured at N 40 in 40 rigid worlds: the first step raised the cost in 89% of
    the re-solves).  The re-solve starts instead from the rollout from b of the policy the trial
    executes: the start is a trajectory from b, each accepted step lowers the cost, and the new
    plan costs no more (in the re-solved problem) than carrying on with the old policy."""
    cfg, problem, plan = mean_setup
    codegen = CodegenOptions(cache_dir=str(cache_dir))
    worlds = sample_worlds(problem, 6, seed=3, world=RIGID)
    batch = TrialEngine(problem, codegen).run(plan, "gate_feedback", worlds)
    solvers = []
    replanner = Replanner(problem, lambda ocp: solvers.append(RecordingSolver(ocp, codegen)) or solvers[-1])
    executing = checked_plan(problem, plan, "replan")
    t0 = 8
    old = TrialPlan(executing.U[t0:], executing.X[t0:], executing.K[t0:])
    for b in batch.beliefs[:, t0]:
        assert np.max(np.abs(b - old.X[0])) > 1e-3  # a belief the plan did not expect
        new, stats = replanner.solve(b, old.U, old.X, old)
        U0, X0, res = solvers[0].solves[-1]
        X_start, J_start = solvers[0].problem.rollout(U0)
        assert X0 is None or np.allclose(X0, X_start)  # a feasible start, from b
        assert np.array_equal(X_start[0], b)
        history = np.asarray(res.cost_history)
        assert history[0] == pytest.approx(J_start, rel=1e-9)
        assert np.all(np.diff(history) <= 1e-12 * np.abs(history[:-1])), history[:4]
        assert stats["status"] != "failed" and np.array_equal(new.X[0], b)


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


def test_replanned_trials_do_not_depend_on_which_trials_ran_before(mean_setup, cache_dir):
    """Issue 21: 1 of 200 replanned trials differed across processes after a line_search_failed
    re-solve.  A trial's re-solves must not depend on the solves its (reused) solvers ran before:
    four rigid worlds in one engine equal each world run alone by a fresh engine, in reverse
    order."""
    cfg, problem, plan = mean_setup
    codegen = CodegenOptions(cache_dir=str(cache_dir))
    factory = default_solver_factory(codegen)
    worlds = sample_worlds(problem, 4, seed=5, world=RIGID)
    together = TrialEngine(problem, codegen, solver_factory=factory).run(plan, "replan", worlds, replan_every=8)
    assert together.info["replan_solves"] == 4 * 4
    for i in reversed(range(4)):
        alone = TrialEngine(problem, codegen, solver_factory=factory).run(plan, "replan", worlds.subset(slice(i, i + 1)),
                                                                         replan_every=8)
        for name in ("true_states", "beliefs", "controls"):
            assert np.array_equal(getattr(alone, name)[0], getattr(together, name)[i]), (i, name)
