"""The closed-loop trial engine (issue 10): the generated trial loop against its plain numpy
reference, the plan reproduced without noise, the EKF's consistency, reproducibility across
workers and chunks, and bad input.

The problem is the default on a coarse grid (conftest's coarse_cfg: tau = 0.04 s, N = 75, as
tests/test_search.py uses, so the compiled derivative library is shared), planned by one DDP solve from a plain (still-gaze) start
and from the first saccadic start of the search.
"""
from __future__ import annotations

import numpy as np
import pytest

from eyehand_casadi.pipeline.settings import model_parameters, run_settings, scene, search_options
from eyehand_casadi.codegen import CodegenOptions
from eyehand_casadi.executors import LocalExecutor
from eyehand_casadi.pipeline import build, ddp_solver
from eyehand_casadi.problem import build_problem
from eyehand_casadi.search import build_starts
from eyehand_casadi.simulation import (TrialPlan, as_plan, mean_plan, nees_band, reference_trials, sample_worlds,
                                       simulate_trials, zero_noise_worlds)
from eyehand_casadi.simulation.engine import TrialEngine, trial_step
from eyehand_casadi.simulation.reference import NumpyTrialModel


@pytest.fixture(scope="module")
def setup(coarse_cfg, cache_dir):
    """(problem, codegen, plain plan, saccadic plan): DDP solutions with their gains."""
    problem, _ = build(run_settings(coarse_cfg), lambda m: None)
    solver = ddp_solver(run_settings(coarse_cfg), problem, echo=lambda m: None)
    starts = {s.stage: s for s in reversed(build_starts(problem, search_options(coarse_cfg)))}
    plans = []
    for stage in ("plain", "schedule"):
        res = solver.solve(starts[stage].U0)
        assert res.converged, stage
        plans.append(as_plan(res))
    assert np.ptp(plans[1].X[:, 4]) > 0.1 and np.ptp(plans[0].X[:, 4]) < 0.01  # the eye moves in one only
    return problem, CodegenOptions(cache_dir=str(cache_dir)), plans[0], plans[1]


def other_belief(coarse_cfg, plan: TrialPlan, belief: str):
    """The problem in another belief representation and the isotropic plan's controls rolled out in
    it, with the isotropic gains on the mean (any gains do for these tests)."""
    problem = build_problem(model_parameters(coarse_cfg), scene(coarse_cfg),
                            coarse_cfg["horizon"]["N"], belief)
    lifted = mean_plan(problem, plan.U, plan.K[:, :, :17])
    assert_close(lifted.X[:, :17], plan.X[:, :17])  # the same mean trajectory in either representation
    return problem, lifted


def assert_close(a, b, tol=1e-10):
    scale = max(1.0, float(np.max(np.abs(b))))
    assert np.max(np.abs(a - b)) <= tol * scale, np.max(np.abs(a - b))


# ------------------------------------------------------------------------------------------------
# Without noise every policy is the plan
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("policy", ["open_loop", "feedback", "gate_feedback"])
def test_without_noise_the_trials_reproduce_the_plan(setup, policy):
    problem, codegen, _, plan = setup
    worlds = zero_noise_worlds(problem, 3)
    for batch in (simulate_trials(problem, plan, policy, worlds, codegen=codegen),
                  reference_trials(problem, plan, policy, worlds)):
        assert batch.true_states.shape == (3, problem.N + 1, 17) and batch.policy == policy
        assert_close(batch.beliefs, np.broadcast_to(plan.X, batch.beliefs.shape))
        assert_close(batch.controls, np.broadcast_to(plan.U, batch.controls.shape))
        assert_close(batch.true_states, np.broadcast_to(plan.X[:, :17], batch.true_states.shape))
        assert np.all(batch.nees == 0.0)


@pytest.mark.parametrize("belief", ["diagonal", "full"])
def test_other_beliefs_reproduce_the_plan_and_match_the_reference(coarse_cfg, setup, belief):
    _, codegen, _, iso_plan = setup
    if belief == "full":  # its generated step has ~30k operations: -O1 compiles it about twice as fast
        codegen = CodegenOptions(cache_dir=codegen.cache_dir, flags="-O1")
    problem, plan = other_belief(coarse_cfg, iso_plan, belief)
    zero = simulate_trials(problem, plan, "feedback", zero_noise_worlds(problem, 2), codegen=codegen)
    assert_close(zero.beliefs, np.broadcast_to(plan.X, zero.beliefs.shape))
    worlds = sample_worlds(problem, 8, seed=5)
    got = simulate_trials(problem, plan, "feedback", worlds, codegen=codegen)
    want = reference_trials(problem, plan, "feedback", worlds)
    for name in ("true_states", "beliefs", "controls", "nees"):
        assert_close(getattr(got, name), getattr(want, name))
    assert np.std(got.true_states[:, -1, 0]) > 1e-4  # the noise acted


# ------------------------------------------------------------------------------------------------
# The generated loop equals the numpy reference
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("policy", ["open_loop", "feedback"])
def test_generated_trials_equal_the_numpy_reference(setup, policy):
    problem, codegen, _, plan = setup
    worlds = sample_worlds(problem, 60, seed=11)
    got = simulate_trials(problem, plan, policy, worlds, codegen=codegen)
    want = reference_trials(problem, plan, policy, worlds)
    for name in ("true_states", "beliefs", "controls", "nees"):
        assert_close(getattr(got, name), getattr(want, name))
    spread = np.std(got.beliefs[:, -1, :17], axis=0)
    assert spread[7] > 1e-3  # the target's estimate differs between trials: observations were used
    if policy == "open_loop":
        assert np.all(got.controls == plan.U)
    else:
        assert np.max(np.abs(got.controls - plan.U)) > 1e-4


def test_the_ekf_step_is_the_textbook_kalman_update(setup):
    """One step of the generated EKF against an independent dense Kalman update (H = I)."""
    problem, _, _, plan = setup
    step = trial_step(problem)
    model = NumpyTrialModel(problem)
    rng = np.random.default_rng(0)
    x = plan.X[10, :17] + np.r_[0.01 * rng.standard_normal(4), 0, 0, 0, 0.02 * rng.standard_normal(10)]
    b, u = plan.X[10], plan.U[10]
    xi_p, xi_o = rng.standard_normal(14), rng.standard_normal(14)
    x1, b1, u1, _ = (np.array(v).ravel() for v in step(x, b, u, np.zeros(6 * b.size), b, xi_p, xi_o))
    unc = np.array([0, 1, 2, 3] + list(range(7, 17)))
    Sigma = np.diag(np.repeat(b[17:], 2))
    Q = model.Q
    W = np.diag(model.observation_variances(b[None, :17])[0])
    x_true = x.copy()
    x_true[:6] += u
    x_true[unc] += np.sqrt(np.diag(Q)) * xi_p  # Q is diagonal here
    z = x_true[unc] + np.sqrt(model.observation_variances(x[None])[0]) * xi_o
    H = Sigma + Q
    gain = H @ np.linalg.inv(H + W)
    mean = b[:17].copy()
    mean[:6] += u
    mean[unc] += gain @ (z - mean[unc])
    assert_close(x1[unc], x_true[unc])
    assert_close(b1[unc], mean[unc])
    assert_close(np.repeat(b1[17:], 2), np.diag((np.eye(14) - gain) @ H))


# ------------------------------------------------------------------------------------------------
# The filter's consistency
# ------------------------------------------------------------------------------------------------
def test_nees_lies_in_its_chi_square_band_while_the_eye_is_still(setup):
    """Gaze fixed at the centre: W at the true and at the estimated state agree, and the trial-average
    NEES at each time lies in its 95% band (at >= 90% of the times; 95% expected)."""
    problem, codegen, plain, _ = setup
    T = 300
    batch = simulate_trials(problem, plain, "feedback", sample_worlds(problem, T, seed=2), codegen=codegen)
    lo, hi = nees_band(T)
    mean = batch.nees.mean(axis=0)
    assert np.mean((mean >= lo) & (mean <= hi)) >= 0.9, (lo, hi, mean)


def test_with_saccades_w_at_the_true_state_makes_the_filter_overconfident(setup):
    """Near a fixation W changes steeply with the distance to the gaze (l_d = 0.005 against a prior
    std of 0.03), so W at the true position differs from the filter's W at its estimate: NEES ends
    far above its band.  Drawn with W at the estimate (the filter's own assumption) the same trials
    are consistent: the filter is right, the world differs from what it assumes."""
    problem, _, _, plan = setup
    T = 300
    worlds = sample_worlds(problem, T, seed=3)
    lo, hi = nees_band(T)
    true_w = reference_trials(problem, plan, "open_loop", worlds).nees.mean(axis=0)
    est_w = reference_trials(problem, plan, "open_loop", worlds, observation_noise_at="estimate").nees.mean(axis=0)
    assert np.mean((est_w >= lo) & (est_w <= hi)) >= 0.9, (lo, hi, est_w)
    assert true_w[-1] > 1.5 * hi


# ------------------------------------------------------------------------------------------------
# Reproducibility and worlds
# ------------------------------------------------------------------------------------------------
def test_results_do_not_depend_on_workers_chunks_or_blocks(setup):
    problem, codegen, _, plan = setup
    worlds = sample_worlds(problem, 70, seed=4)
    base = TrialEngine(problem, codegen, workers=1).run(plan, "feedback", worlds)
    for workers, chunk, block, executor in ((2, None, 50, None), (1, 23, 50, None), (2, 9, 7, None),
                                            (1, 30, 50, LocalExecutor(2))):
        other = TrialEngine(problem, codegen, workers=workers, block=block).run(plan, "feedback", worlds, chunk=chunk,
                                                                               executor=executor)
        for name in ("true_states", "beliefs", "controls", "nees"):
            assert np.array_equal(getattr(other, name), getattr(base, name)), (workers, chunk, block, name)


def test_trial_i_depends_only_on_seed_and_i(setup):
    problem = setup[0]
    a, b = sample_worlds(problem, 5, seed=9), sample_worlds(problem, 3, seed=9)
    for name in ("x0_true", "process", "observation"):
        assert np.array_equal(getattr(a, name)[:3], getattr(b, name))
    assert not np.array_equal(sample_worlds(problem, 3, seed=10).process, b.process)
    assert not np.array_equal(a.process[0], a.process[1])
    again = np.random.default_rng(a.seeds[4])  # trial 4's stream, drawn again from its SeedSequence
    again.standard_normal(14)
    assert np.array_equal(again.standard_normal(a.process[4].shape), a.process[4])
    tail = sample_worlds(problem, 2, seed=9, first=3)  # a chunk drawn by itself (a dask worker's slice)
    assert list(tail.trial_index) == [3, 4]
    for name in ("x0_true", "process", "observation"):
        assert np.array_equal(getattr(tail, name), getattr(a.subset(slice(3, 5)), name))


def test_world_overrides_scale_the_prior_and_fix_the_scene(setup):
    problem = setup[0]
    prior = problem.scene.initial_variances()
    wide = sample_worlds(problem, 2000, seed=1, world={"prior_scale": 4.0})
    dev = wide.x0_true[:, 7:] - problem.scene.initial_mean()[7:]
    assert np.allclose(np.std(dev, axis=0) / np.sqrt(4.0 * prior[4:]), 1.0, atol=0.06)
    scene = {"target": [0.52, 0.88], "obstacles": [[0.3, 0.5], [0.34, 0.5], [0.6, 0.45], [0.64, 0.45]]}
    fixed = sample_worlds(problem, 4, seed=1, world={"scene": scene})
    assert np.all(fixed.x0_true[:, 7:9] == [0.52, 0.88]) and np.all(fixed.x0_true[:, 15:17] == [0.64, 0.45])
    assert np.std(fixed.x0_true[:, 0]) > 0  # the hands are still drawn


# ------------------------------------------------------------------------------------------------
# Bad input
# ------------------------------------------------------------------------------------------------
def test_bad_input_raises_a_one_line_error_naming_the_field(setup):
    problem, codegen, _, plan = setup
    worlds = zero_noise_worlds(problem, 2)
    cases = [
        ("trials", lambda: sample_worlds(problem, 0, seed=1)),
        ("trials", lambda: zero_noise_worlds(problem, -1)),
        ("seed", lambda: sample_worlds(problem, 2, seed=-1)),
        ("world.prior_scale", lambda: sample_worlds(problem, 2, 1, world={"prior_scale": 0})),
        ("world.colour", lambda: sample_worlds(problem, 2, 1, world={"colour": 1})),
        ("world.scene", lambda: sample_worlds(problem, 2, 1, world={"scene": {"target": [0, 1]}})),
        ("replan_every", lambda: simulate_trials(problem, plan, "replan", worlds, replan_every=0)),
        ("policy", lambda: simulate_trials(problem, plan, "closed", worlds)),
        ("workers", lambda: simulate_trials(problem, plan, "feedback", worlds, workers=0)),
        ("chunk", lambda: simulate_trials(problem, plan, "feedback", worlds, chunk=0)),
        ("plan.controls", lambda: simulate_trials(problem, TrialPlan(plan.U[:-1], plan.X, plan.K), "feedback", worlds)),
        ("plan.belief", lambda: simulate_trials(problem, TrialPlan(plan.U, plan.X[:, :20], plan.K), "open_loop", worlds)),
        ("plan.gains", lambda: simulate_trials(problem, TrialPlan(plan.U, plan.X, None), "feedback", worlds)),
        ("plan.gains", lambda: simulate_trials(problem, TrialPlan(plan.U, plan.X, plan.K[:, :3]), "feedback", worlds)),
        ("plan.belief", lambda: simulate_trials(problem, {"controls": plan.U}, "feedback", worlds)),
        ("worlds.process", lambda: simulate_trials(problem, plan, "feedback",
                                                   zero_noise_worlds(build_problem(problem.params, problem.scene, 10),
                                                                     2))),
    ]
    for field, call in cases:
        with pytest.raises(ValueError) as err:
            call()
        msg = str(err.value)
        assert msg.startswith(f"{field}:") and "\n" not in msg, (field, msg)


# ------------------------------------------------------------------------------------------------
# Replanning
# ------------------------------------------------------------------------------------------------
def test_replan_without_noise_reproduces_the_plan_and_with_noise_does_not_depend_on_workers(setup, coarse_cfg):
    """Without noise each re-solve starts at the plan's tail, which is optimal for the remaining
    horizon (Bellman): DDP's stopping test passes at once and the plan comes back to the solver's
    tolerance (here exactly).  With noise the result is the same on 1 and 2 worker processes."""
    from eyehand_casadi.pipeline import ddp_options
    from eyehand_casadi.simulation import default_solver_factory

    problem, codegen, _, plan = setup
    factory = default_solver_factory(codegen, ddp_options(coarse_cfg))
    engine = TrialEngine(problem, codegen, workers=1, solver_factory=factory)
    zero = engine.run(plan, "replan", zero_noise_worlds(problem, 2), replan_every=15)
    assert zero.info["replan_solves"] == 2 * 4 and zero.info["replan_status"] == {"converged": 8}
    assert_close(zero.beliefs, np.broadcast_to(plan.X, zero.beliefs.shape), 1e-8)
    assert_close(zero.controls, np.broadcast_to(plan.U, zero.controls.shape), 1e-8)
    worlds = sample_worlds(problem, 4, seed=6)
    one = engine.run(plan, "replan", worlds, replan_every=15)
    two = TrialEngine(problem, codegen, workers=2, solver_factory=factory).run(plan, "replan", worlds, replan_every=15)
    for name in ("true_states", "beliefs", "controls", "nees"):
        assert np.array_equal(getattr(one, name), getattr(two, name)), name
    assert one.info["replan_solves"] == two.info["replan_solves"] == 4 * 4
    feedback = engine.run(plan, "gate_feedback", worlds)  # replan's policy between re-solves
    assert np.array_equal(feedback.controls[:, :15], one.controls[:, :15])  # the first segment: the plan's policy
    assert np.max(np.abs(feedback.controls[:, 15:] - one.controls[:, 15:])) > 1e-6  # then the new plans'
    never = engine.run(plan, "replan", worlds, replan_every=problem.N)  # no replan within the horizon
    assert never.info["replan_solves"] == 0 and np.array_equal(never.beliefs, feedback.beliefs)
