"""The full covariance belief: correlated scenes, closed-form derivatives of eq. 4, the compiled
iteration on it, and the NLP cross-check (issue 12).

The problem is a rigid-gate scene with an uncertain registration too (both shared offsets, prior
and process noise) on a coarse grid (tau = 0.075 s, N = 40) to keep CI short.
"""
from __future__ import annotations

import copy

import casadi as ca
import numpy as np
import pytest

from eyehand_casadi.pipeline.settings import model_parameters, run_settings, scene, search_options
from eyehand_casadi.config import ConfigError, load_config
from eyehand_casadi.model import layout
from eyehand_casadi.model.belief import FullBelief
from eyehand_casadi.model.dynamics import process_noise_covariance
from eyehand_casadi.model.observation import observation_variances
from eyehand_casadi.ocp import derivative_functions
from eyehand_casadi.problem import build_problem
from eyehand_casadi.pipeline import codegen_options, ddp_solver, nlp_options
from eyehand_casadi.solvers.ddp import ClosedLoopRollout, DDPOptions, solve_ddp
from eyehand_casadi.solvers.ddp_compiled import build_compiled_iteration

from problems import reference_backward

CORRELATED = ["belief=full", "horizon.tau=0.075", "horizon.N=40",
              "prior.obstacle_variance=1e-4", "prior.gate_offset_variance=6e-4", "prior.scene_offset_variance=3e-4",
              "model.sigma_c=3e-4", "model.sigma_gate=8e-4", "model.sigma_scene=5e-4"]
TOL = 1e-10


def close(a, b, tol=TOL):
    """max |a - b| <= tol * max(1, max |b|)"""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    scale = max(1.0, float(np.max(np.abs(b))))
    err = float(np.max(np.abs(a - b)))
    assert err <= tol * scale, f"max difference {err:.3e} > {tol:.0e} * {scale:.3e}"


def _textbook_kalman(Sigma, Q, W):
    """Predict, gain, Joseph-form update on dense matrices (observation matrix = identity)."""
    n = Sigma.shape[0]
    H = Sigma + Q  # F_s = I: hands move by their control, the scene is static
    S = H + np.diag(W)
    K = H @ np.linalg.inv(S)
    IK = np.eye(n) - K
    return IK @ H @ IK.T + K @ np.diag(W) @ K.T


def _dense_point(rng, ocp):
    """A belief with a dense, correlated covariance and a random mean."""
    x = ocp.x0.copy()
    x[:17] += rng.normal(scale=0.03, size=17)
    x[layout.K] = rng.uniform(0.05, 0.5)
    A = rng.normal(size=(14, 14))
    x[17:] = FullBelief().pack_covariance(A @ A.T * 1e-4 + np.eye(14) * 1e-6)
    u = rng.normal(scale=0.02, size=6)
    u[4:6] = [0.05, -0.03]
    return x, u


@pytest.fixture(scope="module")
def cfg(cache_dir):
    c = load_config(None, CORRELATED + ["solver.verbose=0"])
    return c


@pytest.fixture(scope="module")
def problem(cfg):
    from eyehand_casadi.pipeline import build

    prob, _ = build(run_settings(copy.deepcopy(cfg)), lambda m: None)
    return prob


@pytest.fixture(scope="module")
def start(problem, cfg):
    from eyehand_casadi.search import build_starts

    return build_starts(problem, search_options(cfg))[1].U0  # a saccadic start


def test_shared_offsets_correlate_prior_and_process_noise(problem, cfg):
    S0 = FullBelief.numpy_covariance(problem.ocp.x0[17:])
    pr = cfg["prior"]
    ob = [2 * e for e in layout.ELEMENT_OF_OBSTACLE]  # x coordinate of each obstacle
    t = 2 * layout.ELEMENT_OF_TARGET
    # partners of a gate share both offsets; obstacles of different gates, and target and obstacle, the scene's
    assert S0[ob[0], ob[1]] == pytest.approx(pr["gate_offset_variance"] + pr["scene_offset_variance"], rel=1e-15)
    assert S0[ob[0], ob[2]] == pytest.approx(pr["scene_offset_variance"], rel=1e-15)
    assert S0[t, ob[3]] == pytest.approx(pr["scene_offset_variance"], rel=1e-15)
    assert S0[0, ob[0]] == 0 and S0[ob[0], ob[0] + 1] == 0  # hands independent; x and y independent
    Q = process_noise_covariance(problem.params)
    assert Q[ob[2], ob[3]] == pytest.approx((cfg["model"]["sigma_gate"] ** 2 + cfg["model"]["sigma_scene"] ** 2)
                                            * cfg["horizon"]["tau"], rel=1e-12)
    assert np.linalg.eigvalsh(S0).min() > 0 and np.linalg.eigvalsh(Q).min() >= 0


def test_covariance_step_equals_textbook_kalman_with_correlations(problem):
    """One step of the problem's f (the MX form the NLP uses and the compiled kernels call) against a
    textbook Kalman step on the same dense matrices, with the correlated process noise."""
    ocp = problem.ocp
    s = ca.SX.sym("s", 17)
    Wfun = ca.Function("W", [s], [observation_variances(s, problem.params)])
    Q = process_noise_covariance(problem.params)
    assert np.count_nonzero(Q - np.diag(np.diag(Q))) > 0  # the test is about correlations
    rng = np.random.default_rng(1)
    for _ in range(5):
        x, u = _dense_point(rng, ocp)
        Sigma = FullBelief.numpy_covariance(x[17:])
        expected = _textbook_kalman(Sigma, Q, np.array(Wfun(x[:17])).ravel())
        got = FullBelief.numpy_covariance(np.array(ocp.functions["f"](x, u)).ravel()[17:])
        assert np.allclose(got, expected, rtol=1e-9, atol=1e-15)


def test_closed_form_derivatives_equal_casadi_ad(problem):
    """The supplied f_x, f_u and Hessian of lam^T f + l (closed forms of eq. 4's derivatives and the
    chain rule) against CasADi's matrix-level AD of the same f, at dense correlated beliefs."""
    ocp = problem.ocp
    ad = derivative_functions(ocp.f, ocp.l, ocp.lf)  # no supplied derivatives: CasADi's AD
    got = ocp.functions
    rng = np.random.default_rng(2)
    for _ in range(3):
        x, u = _dense_point(rng, ocp)
        lam = rng.normal(size=ocp.nx) * np.r_[np.ones(17), 1e3 * np.ones(ocp.nx - 17)]
        for name in ("f_x", "f_u"):
            close(got[name](x, u), ad[name](x, u), 1e-12)
        for a, b in zip(got["lagrangian_hessian"](x, u, lam), ad["lagrangian_hessian"](x, u, lam)):
            close(a, b, 1e-12)


@pytest.mark.parametrize("method,regularization", [("ddp", "quu"), ("ilqr", "quu"), ("ddp", "vxx")])
def test_compiled_backward_pass_and_rollout_equal_reference(problem, start, cfg, method, regularization):
    ocp = problem.ocp
    it = build_compiled_iteration(ocp, method, regularization, codegen_options(cfg), log=lambda m: None)
    assert it is not None and it.layout.n_xu == (ocp.nx + ocp.nu if method == "ddp" else 0)
    X, _ = ocp.rollout(start)
    close(it.linearize(X, start), X[1:], 1e-13)
    seen_fail = seen_ok = False
    for mu in ((0.0, 1e-3, 1e3, 1e6) if regularization == "quu" else (1e-2, 1e4, 1e8)):
        ref = reference_backward(ocp, X, start, mu, method, regularization)
        got = it.backward(mu, regularization)
        assert got.ok == ref.ok and got.failed_stage == ref.failed_stage, mu
        for name in ("k", "K", "Vx", "Vxx", "dV"):
            close(getattr(got, name), getattr(ref, name))
        seen_fail |= not ref.ok
        seen_ok |= ref.ok
    assert seen_ok
    if method == "ddp" and regularization == "quu":
        assert seen_fail  # the unregularised pass fails at this start: both branches ran
    rng = np.random.default_rng(0)
    k = 1e-3 * rng.normal(size=(ocp.N, ocp.nu))
    K = 1e-2 * rng.normal(size=(ocp.N, ocp.nu, ocp.nx))
    a = it.rollout(X, start, k, K, 0.5)
    b = ClosedLoopRollout(ocp)(X, start, k, K, 0.5)
    close(a[0], b[0], 1e-13)
    assert a[2] == pytest.approx(b[2], rel=1e-13)


def test_compiled_solve_gives_the_reference_iterates(problem, start, cfg):
    ocp = problem.ocp
    n = 3
    runs = {be: solve_ddp(ocp, U0=start, options=DDPOptions(max_iterations=n), backend=be, codegen=codegen_options(cfg))
            for be in ("compiled", "numpy")}
    fast, ref = runs["compiled"], runs["numpy"]
    assert fast.info["backend"] == "compiled" and ref.info["backend"] == "numpy"
    assert fast.iterations == ref.iterations == n
    for a, b in zip(fast.info["log"], ref.info["log"]):
        for key in ("n_backward", "n_forward", "accepted", "alpha"):
            assert a[key] == b[key], key
        for key in ("lambda", "cost", "expected"):
            assert a[key] == pytest.approx(b[key], rel=1e-8, abs=1e-12), key
    close(fast.X, ref.X, 1e-9)
    close(fast.U, ref.U, 1e-9)


@pytest.fixture(scope="module")
def solved(problem, start, cfg):
    return ddp_solver(run_settings(cfg), problem, echo=lambda m: None, warn=lambda m: None).solve(start)


def test_covariance_stays_positive_definite_along_a_solve(solved, problem):
    assert solved.status == "converged" and solved.info["backend"] == "compiled"
    ob = [2 * e for e in layout.ELEMENT_OF_OBSTACLE]
    eig_min, corr = np.inf, []
    for x in solved.X:
        S = FullBelief.numpy_covariance(x[17:])
        eig_min = min(eig_min, np.linalg.eigvalsh(S).min())
        corr.append(S[ob[0], ob[1]] / np.sqrt(S[ob[0], ob[0]] * S[ob[1], ob[1]]))
    assert eig_min > 0
    # the correlations are alive along the solve: partners start strongly correlated, and looking at
    # the gate (which measures both) lowers the correlation without removing it
    assert corr[0] > 0.8 and min(corr) > 0 and min(corr) < 0.5 * corr[0]


def test_nlp_polished_from_ddp_agrees_on_the_full_form(solved, problem, cfg):
    """Ipopt on the multiple-shooting NLP (CasADi's own second derivatives of the MX f), warm
    started at the DDP solution: it agrees, and the DDP solution is a KKT point."""
    from eyehand_casadi.solvers.compare import compare_solutions
    from eyehand_casadi.solvers.nlp import solve_nlp

    polish = solve_nlp(problem.ocp, solved.U, solved.X, solver="ipopt", costates_init=solved.costates,
                       options=nlp_options(cfg))
    rep = compare_solutions(problem.ocp, solved, polish, dict(cfg["compare"]))
    assert rep["kkt_at_ddp"]["primal"] <= cfg["compare"]["kkt_primal"]
    assert rep["kkt_at_ddp"]["dual"] <= cfg["compare"]["kkt_dual"]
    assert rep["agree"], rep["reasons"]


@pytest.mark.parametrize("key", ["prior.gate_offset_variance=1e-4", "model.sigma_scene=0.001"])
def test_shared_offsets_need_the_full_belief(key, default_cfg):
    with pytest.raises(ConfigError) as e:
        load_config(None, ["belief=diagonal", key])
    msg = str(e.value)
    assert msg.startswith(key.split("=")[0] + ": ") and "needs belief full" in msg and "\n" not in msg
    load_config(None, ["belief=full", key])  # accepted with the full belief
    params = model_parameters(load_config(None, ["belief=full", "model.sigma_gate=0.001"]))
    with pytest.raises(ValueError, match="use 'full'"):
        build_problem(params, scene(default_cfg), 5, "isotropic")
