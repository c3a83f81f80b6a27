"""Tests of the DDP / iLQR solver (eyehand_casadi.solvers.ddp) on small generic problems.

Every reference here is computed independently of the solver: a finite-horizon Riccati recursion
(itself checked against a dense KKT solve), a slow per-stage backward pass from individual CasADi
calls, a per-stage Python rollout, and finite differences of the optimal cost.
"""
from __future__ import annotations

import json
import math

import casadi as ca
import numpy as np
import pytest

from eyehand_casadi.ocp import OptimalControlProblem
from eyehand_casadi.solvers.ddp import (
    STATUSES,
    DDPOptions,
    LagrangianHessian,
    backward_pass,
    ClosedLoopRollout,
    forward_pass,
    solve_ddp,
)

from eyehand_casadi.solvers.callbacks import IterationTable, replay
from problems import (cartpole, lq_data, lq_kkt, lq_problem, nonconvex_problem, pendulum, riccati,
                      sqrt_problem)

METHODS = ("ddp", "ilqr")
ENGINES = ("compiled", "numpy")


@pytest.fixture(params=ENGINES)
def backend(request):
    """Every solve test runs with both DDP engines."""
    return request.param


def solve(backend, prob, U0=None, X0=None, callbacks=(), **options):
    """solve_ddp with `backend`, checking that this engine is the one that ran."""
    res = solve_ddp(prob, U0, X0, DDPOptions(**options), backend=backend, callbacks=callbacks)
    assert res.info["backend"] == backend
    return res


# ------------------------------------------------------------------------------------------------
# Problems
# ------------------------------------------------------------------------------------------------
def _arr(v):
    return np.array(v, dtype=float)


# ------------------------------------------------------------------------------------------------
# LQ: one iteration = Riccati
# ------------------------------------------------------------------------------------------------
def test_riccati_reference_matches_dense_kkt():
    d = lq_data()
    Xr, Ur, _, _ = riccati(d)
    Xk, Uk = lq_kkt(d)
    np.testing.assert_allclose(Ur, Uk, rtol=0, atol=1e-9)
    np.testing.assert_allclose(Xr, Xk, rtol=0, atol=1e-9)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("regularization", ("quu", "vxx"))
def test_lq_one_iteration_equals_riccati(method, regularization, backend):
    d = lq_data()
    prob = lq_problem(d)
    Xr, Ur, Kr, Quus = riccati(d)
    res = solve(backend, prob, method=method, regularization=regularization, max_iterations=1)
    assert res.iterations == 1
    assert res.status == "converged"  # the check after the single step finds k ~ 0
    assert res.info["log"][0]["alpha"] == 1.0
    np.testing.assert_allclose(res.U, Ur, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.X, Xr, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.info["gains"], Kr, rtol=0, atol=1e-9)
    # Certificate: the smallest eigenvalue of the Riccati Quu = R + B^T P B over the stages.
    lam_min = min(np.linalg.eigvalsh(Quu)[0] for Quu in Quus)
    assert res.info["certificate_min_eig_quu"] == pytest.approx(lam_min, rel=1e-9)
    # cost_history: initial cost, cost after the step, and the cost is that of the trajectory.
    assert len(res.cost_history) == 2
    assert res.cost == pytest.approx(prob.trajectory_cost(Xr, Ur), rel=1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_lq_expected_decrease_is_exact_for_a_partial_step(method, backend):
    # The quadratic model is exact for an LQ problem, so actual = -alpha (dV1 + alpha dV2) for
    # every alpha, and a step alpha takes the fraction alpha of the way to the Riccati controls.
    d = lq_data()
    prob = lq_problem(d)
    _, Ur, _, _ = riccati(d)
    res = solve(backend, prob, method=method, alphas=(0.3,), max_iterations=1)
    entry = res.info["log"][0]
    assert entry["accepted"] and entry["alpha"] == 0.3
    assert entry["actual"] == pytest.approx(entry["expected"], rel=1e-9)
    np.testing.assert_allclose(res.U, 0.3 * Ur, rtol=0, atol=1e-9)  # from U0 = 0


# ------------------------------------------------------------------------------------------------
# Backward pass against a slow per-stage reference
# ------------------------------------------------------------------------------------------------
def reference_backward(prob, X, U, mu, method, regularization):
    """Obvious per-stage DDP/iLQR backward pass with individual CasADi calls per stage."""
    fn = prob.functions
    N, nx, nu = prob.N, prob.nx, prob.nu
    Vx = _arr(fn["lf_x"](X[N])).ravel()
    Vxx = _arr(fn["lf_xx"](X[N]))
    out = {key: [None] * N for key in ("Qx", "Qu", "Qxx", "Quu", "Qux", "k", "K")}
    Vxs, Vxxs = [None] * (N + 1), [None] * (N + 1)
    Vxs[N], Vxxs[N] = Vx, Vxx
    for k in reversed(range(N)):
        x, u = X[k], U[k]
        fx, fu = _arr(fn["f_x"](x, u)), _arr(fn["f_u"](x, u))
        lx, lu = _arr(fn["l_x"](x, u)).ravel(), _arr(fn["l_u"](x, u)).ravel()
        if method == "ddp":
            hxx, huu, hux = (_arr(o) for o in fn["lagrangian_hessian"](x, u, Vx))
        else:
            hxx, huu, hux = _arr(fn["l_xx"](x, u)), _arr(fn["l_uu"](x, u)), _arr(fn["l_ux"](x, u))
        Qx = lx + fx.T @ Vx
        Qu = lu + fu.T @ Vx
        Qxx = hxx + fx.T @ Vxx @ fx
        Quu = huu + fu.T @ Vxx @ fu
        Qux = hux + fu.T @ Vxx @ fx
        if regularization == "quu":
            Quu_r, Qux_r = Quu + mu * np.eye(nu), Qux
        else:
            Vr = Vxx + mu * np.eye(nx)
            Quu_r, Qux_r = huu + fu.T @ Vr @ fu, hux + fu.T @ Vr @ fx
        kk = -np.linalg.solve(Quu_r, Qu)
        KK = -np.linalg.solve(Quu_r, Qux_r)
        Vx = Qx + KK.T @ Quu @ kk + KK.T @ Qu + Qux.T @ kk
        Vxx = Qxx + KK.T @ Quu @ KK + KK.T @ Qux + Qux.T @ KK
        for key, val in (("Qx", Qx), ("Qu", Qu), ("Qxx", Qxx), ("Quu", Quu), ("Qux", Qux), ("k", kk), ("K", KK)):
            out[key][k] = val
        Vxs[k], Vxxs[k] = Vx, Vxx
    res = {key: np.array(v) for key, v in out.items()}
    res["Vx"], res["Vxx"] = np.array(Vxs), np.array(Vxxs)
    return res


def _random_trajectory(prob, seed=3, scale=0.5):
    U = scale * np.random.default_rng(seed).normal(size=(prob.N, prob.nu))
    X, _ = prob.rollout(U)
    return X, U


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("regularization,mu", [("quu", 0.0), ("quu", 0.7), ("vxx", 0.7)])
def test_backward_pass_matches_per_stage_reference(method, regularization, mu):
    prob = cartpole()
    X, U = _random_trajectory(prob)
    d = prob.stage_derivatives(X, U)
    t = prob.terminal_derivatives(X[-1])
    H = LagrangianHessian(prob.functions["lagrangian_hessian"], prob.nx, prob.nu)
    bp = backward_pass(d, t["lf_x"], t["lf_xx"], mu, method, regularization,
                       lagrangian_hessian=lambda i, lam: H(X[i], U[i], lam), return_q=True)
    assert bp.ok
    ref = reference_backward(prob, X, U, mu, method, regularization)
    for key in ("Qx", "Qu", "Qxx", "Quu", "Qux"):
        np.testing.assert_allclose(bp.Q[key], ref[key], rtol=0, atol=1e-9, err_msg=key)
    for key, val in (("k", bp.k), ("K", bp.K), ("Vx", bp.Vx), ("Vxx", bp.Vxx)):
        np.testing.assert_allclose(val, ref[key], rtol=0, atol=1e-9, err_msg=key)
    assert np.array_equal(bp.Vxx, bp.Vxx.transpose(0, 2, 1))  # symmetrised at every stage
    dV1 = sum(ref["k"][i] @ ref["Qu"][i] for i in range(prob.N))
    dV2 = sum(0.5 * ref["k"][i] @ ref["Quu"][i] @ ref["k"][i] for i in range(prob.N))
    np.testing.assert_allclose(bp.dV, [dV1, dV2], rtol=1e-10, atol=1e-12)


def test_ddp_and_ilqr_backward_passes_differ_on_the_nonlinear_problem():
    # Guards the test above: on the cart-pole the h terms are not just l's Hessians.
    prob = cartpole()
    X, U = _random_trajectory(prob)
    a = reference_backward(prob, X, U, 0.0, "ddp", "quu")
    b = reference_backward(prob, X, U, 0.0, "ilqr", "quu")
    assert np.abs(a["Quu"] - b["Quu"]).max() > 1e-3
    assert np.abs(a["Qux"] - b["Qux"]).max() > 1e-3


def test_backward_pass_reports_failed_factorisation():
    prob = cartpole()
    X, U = _random_trajectory(prob)
    d = prob.stage_derivatives(X, U)
    d["l_uu"] = -10.0 * np.ones_like(d["l_uu"])  # negative definite at every stage
    t = prob.terminal_derivatives(X[-1])
    bp = backward_pass(d, t["lf_x"], t["lf_xx"], 0.0, "ilqr", "quu")
    assert not bp.ok and bp.failed_stage == prob.N - 1
    bp = backward_pass(d, t["lf_x"], t["lf_xx"], 0.0, "ilqr", "quu", compute_min_eig=True, allow_indefinite=True)
    assert not bp.ok and bp.min_eig_quu < 0 and np.all(np.isfinite(bp.Vx))


def test_lagrangian_hessian_buffer_matches_call():
    prob = cartpole()
    X, U = _random_trajectory(prob)
    H = LagrangianHessian(prob.functions["lagrangian_hessian"], prob.nx, prob.nu)
    lam = np.random.default_rng(0).normal(size=prob.nx)
    for i in (0, 5):
        got = [o.copy() for o in H(X[i], U[i], lam)]
        want = [_arr(o) for o in prob.functions["lagrangian_hessian"](X[i], U[i], lam)]
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, rtol=0, atol=1e-13)


def test_forward_pass_matches_per_stage_rollout():
    prob = cartpole()
    X, U = _random_trajectory(prob)
    rng = np.random.default_rng(1)
    k = rng.normal(size=(prob.N, prob.nu))
    K = 0.3 * rng.normal(size=(prob.N, prob.nu, prob.nx))
    alpha = 0.37
    Xn, Un, J = forward_pass(prob, X, U, k, K, alpha, ClosedLoopRollout(prob))
    # the ordinary-call fallback of the evaluator gives the same
    plain = ClosedLoopRollout(prob)
    plain._eval = None
    Xp, Up, Jp = plain(X, U, k, K, alpha)
    np.testing.assert_allclose(Xp, Xn, rtol=0, atol=1e-14)
    np.testing.assert_allclose(Up, Un, rtol=0, atol=1e-14)
    assert Jp == pytest.approx(J, rel=1e-14)
    x = prob.x0.copy()
    Xr, Ur, Jr = [x], [], 0.0
    for i in range(prob.N):
        u = U[i] + alpha * k[i] + K[i] @ (x - X[i])
        Jr += float(prob.functions["l"](x, u))
        x = _arr(prob.functions["f"](x, u)).ravel()
        Xr.append(x)
        Ur.append(u)
    Jr += float(prob.functions["lf"](x))
    np.testing.assert_allclose(Xn, np.array(Xr), rtol=0, atol=1e-12)
    np.testing.assert_allclose(Un, np.array(Ur), rtol=0, atol=1e-12)
    assert J == pytest.approx(Jr, rel=1e-12)


# ------------------------------------------------------------------------------------------------
# Convergence rates, optimum, costates
# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module", params=ENGINES)
def pendulum_runs(request):
    backend = request.param
    prob = pendulum()
    opts = dict(tol_cost=1e-15, tol_grad=1e-12, tol_expected=1e-16)
    return prob, {m: solve(backend, prob, method=m, **opts) for m in METHODS}


def test_ddp_and_ilqr_reach_the_same_optimum(pendulum_runs):
    _, runs = pendulum_runs
    for r in runs.values():
        assert r.status == "converged", r.info["message"]
        assert r.info["certificate_min_eig_quu"] > 0
    assert abs(runs["ddp"].cost - runs["ilqr"].cost) < 1e-8
    np.testing.assert_allclose(runs["ddp"].U, runs["ilqr"].U, rtol=0, atol=1e-5)


def test_quadratic_convergence_of_ddp_and_linear_of_ilqr(pendulum_runs):
    _, runs = pendulum_runs
    J_star = min(r.cost for r in runs.values())
    noise = 1e-11 * abs(J_star)

    def pairs(r):
        e = np.array(r.cost_history) - J_star
        # consecutive errors once the error is below 2 (J* ~ 5.3, the initial error ~ 35), both
        # above the rounding noise
        return [(a, b) for a, b in zip(e[:-1], e[1:]) if a < 2.0 and b > noise]

    ddp = pairs(runs["ddp"])
    assert len(ddp) >= 2
    for a, b in ddp:
        assert b / a ** 2 < 1e-1  # e_{k+1} <= C e_k^2 (observed C ~ 1e-3)
    assert ddp[-1][1] / ddp[-1][0] < 1e-4  # superlinear: the ratio collapses

    ilqr = pairs(runs["ilqr"])
    assert len(ilqr) >= 5
    rates = np.array([b / a for a, b in ilqr])
    tail = rates[2:]  # skip the transient
    assert np.all(tail > 1e-2) and np.all(tail < 0.5)  # linear, not tending to 0
    assert tail.max() / tail.min() < 2.0  # roughly constant
    assert ilqr[-1][1] / ilqr[-1][0] ** 2 > 1e2  # and certainly not quadratic
    for r in runs.values():
        # Full steps near the optimum, wherever the line search's test means something: once the
        # expected decrease is at the rounding level of J (~1e-16 |J|), actual/expected is noise
        # and which alpha passes depends on the BLAS kernel's summation order, not on the solver.
        near = [g for g in r.info["log"] if g["accepted"] and g["cost"] + g["actual"] - J_star < 2.0
                and g["expected"] > noise]  # steps from an error below 2
        assert len(near) >= 2 and all(g["alpha"] == 1.0 for g in near)


def test_costates_are_adjoints_and_cost_sensitivities(pendulum_runs):
    backend = pendulum_runs[1]["ddp"].info["backend"]
    prob, runs = pendulum_runs
    r = runs["ddp"]
    lam = r.costates
    assert lam.shape == (prob.N + 1, prob.nx)
    d = prob.stage_derivatives(r.X, r.U)
    np.testing.assert_allclose(lam[-1], prob.terminal_derivatives(r.X[-1])["lf_x"], rtol=0, atol=1e-12)
    for k in range(prob.N):
        np.testing.assert_allclose(lam[k], d["l_x"][k] + d["f_x"][k].T @ lam[k + 1], rtol=0, atol=1e-8)
        np.testing.assert_allclose(d["l_u"][k] + d["f_u"][k].T @ lam[k + 1], 0.0, rtol=0, atol=1e-8)
    # lam_0 = dJ*/dx0, by central differences of re-solved problems.
    h = 1e-4
    grad = np.zeros(prob.nx)
    for i in range(prob.nx):
        Js = []
        for s in (1, -1):
            p2 = pendulum()
            p2.x0 = prob.x0 + s * h * np.eye(prob.nx)[i]
            Js.append(solve(backend, p2, U0=r.U).cost)
        grad[i] = (Js[0] - Js[1]) / (2 * h)
    np.testing.assert_allclose(lam[0], grad, rtol=1e-6, atol=1e-6)


# ------------------------------------------------------------------------------------------------
# Warm starts
# ------------------------------------------------------------------------------------------------
def test_feasible_x0_is_the_same_as_u0_alone(backend):
    prob = pendulum()
    U0 = 0.3 * np.ones((prob.N, 1))
    X0, _ = prob.rollout(U0)
    a = solve(backend, prob, U0=U0)
    b = solve(backend, prob, U0=U0, X0=X0)
    assert a.iterations == b.iterations
    np.testing.assert_allclose(a.cost_history, b.cost_history, rtol=1e-12)


def test_infeasible_x0_is_tracked_and_converges(pendulum_runs):
    backend = pendulum_runs[1]["ddp"].info["backend"]
    prob, runs = pendulum_runs
    opt = runs["ddp"]
    rng = np.random.default_rng(5)
    X0 = opt.X + 0.05 * rng.normal(size=opt.X.shape)
    res = solve(backend, prob, U0=opt.U, X0=X0)
    assert res.info["initial_defect"] > 1e-3
    assert res.cost_history[0] == pytest.approx(prob.trajectory_cost(X0, opt.U), rel=1e-12)
    assert res.info["log"][0]["accepted"] and res.info["log"][0]["alpha"] == 1.0
    assert res.status == "converged"
    assert abs(res.cost - opt.cost) < 1e-8
    # The first step: backward pass about (X0, U0), then u = U0 + k + K (x - X0) from x0.
    one = solve(backend, prob, U0=opt.U, X0=X0, max_iterations=1)
    d = prob.stage_derivatives(X0, opt.U)
    t = prob.terminal_derivatives(X0[-1])
    H = LagrangianHessian(prob.functions["lagrangian_hessian"], prob.nx, prob.nu)
    bp = backward_pass(d, t["lf_x"], t["lf_xx"], 0.0, "ddp", "quu",
                       lagrangian_hessian=lambda i, lam: H(X0[i], opt.U[i], lam))
    assert bp.ok
    x = prob.x0.copy()
    Xr = [x]
    for i in range(prob.N):
        x = _arr(prob.functions["f"](x, opt.U[i] + bp.k[i] + bp.K[i] @ (x - X0[i]))).ravel()
        Xr.append(x)
    np.testing.assert_allclose(one.X, np.array(Xr), rtol=0, atol=1e-10)
    # An infeasible guess cheaper than every feasible trajectory (the pendulum already at the
    # target): the first step must be accepted although the cost rises.
    X0 = np.tile([2.0, 0.0], (prob.N + 1, 1))
    X0[0] = prob.x0
    res = solve(backend, prob, U0=np.zeros((prob.N, 1)), X0=X0)
    assert res.info["log"][0]["accepted"] and res.info["log"][0]["actual"] < 0
    assert res.status == "converged" and abs(res.cost - opt.cost) < 1e-8
    # The optimum as a warm start needs no iteration.
    again = solve(backend, prob, U0=opt.U, X0=opt.X)
    assert again.status == "converged" and again.iterations == 0


# ------------------------------------------------------------------------------------------------
# Robustness and statuses
# ------------------------------------------------------------------------------------------------
def _assert_clean(res):
    assert res.status in STATUSES
    assert np.all(np.isfinite(res.X)) and np.all(np.isfinite(res.U)) and math.isfinite(res.cost)
    assert np.all(np.isfinite(res.costates))
    json.dumps(res.info["log"], allow_nan=False)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("regularization", ("quu", "vxx"))
def test_nan_rollouts_are_rejected_steps(method, regularization, backend):
    prob = sqrt_problem()
    res = solve(backend, prob, method=method, regularization=regularization)
    _assert_clean(res)
    assert sum(g["n_nonfinite"] for g in res.info["log"] if "n_nonfinite" in g) > 0  # NaN happened
    assert res.status == "converged"
    assert res.X[-1, 0] == pytest.approx(0.09, abs=0.01)  # sqrt(x_N) close to 0.3


@pytest.mark.parametrize("method", METHODS)
def test_failed_cholesky_raises_lambda_and_recovers(method, backend):
    prob = nonconvex_problem(0.5)
    res = solve(backend, prob, method=method)
    _assert_clean(res)
    assert res.info["log"][0]["n_backward"] > 1  # the first factorisations failed
    assert res.status == "converged"
    assert res.info["certificate_min_eig_quu"] > 0
    assert np.all(np.abs(np.abs(res.U) - 1.0) < 0.1)  # a minimum of (u^2 - 1)^2 + small terms
    # Tassa's schedule: raised from 0 by the failures, lowered after every accepted step.
    log = res.info["log"]
    assert log[0]["lambda"] > 1.0
    for a, b in zip(log[:-1], log[1:]):
        if a["accepted"] and b["n_backward"] == 1:
            assert b["lambda"] < a["lambda"] or b["lambda"] == 0.0
    assert res.info["lambda_final"] < 1e-3 * log[0]["lambda"]


@pytest.mark.parametrize("method", METHODS)
def test_regularization_limit_is_a_status(method, backend):
    prob = nonconvex_problem(0.5)
    res = solve(backend, prob, method=method, lambda_max=1.0)
    _assert_clean(res)
    assert res.status == "regularization_limit"
    assert res.iterations == 0 and res.info["certificate_min_eig_quu"] < 0


@pytest.mark.parametrize("method", METHODS)
def test_saddle_point_ends_in_line_search_failure(method, backend):
    # x0 = 0, u = 0 is stationary but a maximum in u: no step decreases the cost.
    prob = nonconvex_problem(0.0)
    res = solve(backend, prob, method=method)
    _assert_clean(res)
    assert res.status == "line_search_failed"
    assert res.info["certificate_min_eig_quu"] < 0
    res = solve(backend, prob, method=method, max_line_search_failures=2)
    assert res.status == "line_search_failed" and res.iterations == 2


@pytest.mark.parametrize("method", METHODS)
def test_max_iterations_status(method, backend):
    prob = pendulum()
    res = solve(backend, prob, method=method, max_iterations=1)
    _assert_clean(res)
    assert res.status == "max_iterations"
    assert res.iterations == 1 and len(res.cost_history) == 2
    assert res.cost_history[1] < res.cost_history[0]
    X, J = prob.rollout(res.U)
    np.testing.assert_allclose(res.X, X, rtol=0, atol=1e-12)
    assert res.cost == pytest.approx(J, rel=1e-12)


# ------------------------------------------------------------------------------------------------
# Output: table, log, timings
# ------------------------------------------------------------------------------------------------
def test_iteration_table_log_and_timings(backend):
    prob = pendulum()
    lines = []
    res = solve(backend, prob, callbacks=(IterationTable(lines.append),))
    header = [ln for ln in lines if ln.lstrip().startswith("iter")]
    assert header and all(name in header[0] for name in ("cost", "expected", "actual", "alpha", "lambda", "grad", "time"))
    rows = [ln for ln in lines if ln[:5].strip().isdigit()]
    assert [int(ln[:5]) for ln in rows] == list(range(res.iterations + 1))
    assert any("timings" in ln for ln in lines)
    log = res.info["log"]
    assert len(log) == res.iterations
    json.dumps(log, allow_nan=False)  # JSON without NaN
    accepted = [g["cost"] for g in log if g["accepted"]]
    assert [res.cost_history[0]] + accepted == res.cost_history
    # the table's columns are the iterates: cost, alpha and lambda of each row, read back
    cols = [ln.split() for ln in rows]
    assert [float(c[1]) for c in cols] == pytest.approx(res.cost_history, rel=1e-5)
    assert [float(c[4]) for c in cols[1:]] == pytest.approx([g["alpha"] for g in log], rel=1e-2)
    assert [float(c[5]) for c in cols[1:]] == pytest.approx([g["lambda"] for g in log], rel=1e-2, abs=1e-300)
    X, J = prob.rollout(res.U)
    assert res.cost == pytest.approx(J, rel=1e-12) and res.cost_history[-1] == res.cost
    t = res.info["timings"]
    assert t["derivatives"] + t["backward_pass"] + t["forward_pass"] <= t["total"]
    assert t["per_iteration"] == pytest.approx((t["total"] - t["setup"] - t["build"]) / res.iterations, rel=1e-12)
    # Replaying the saved log through the same callback gives the live table's rows.
    replayed = []
    replay(log, res.cost_history, (IterationTable(replayed.append, summary=False),))
    live_rows = [ln for ln in rows if "no acceptable step" not in ln]
    replay_rows = [ln for ln in replayed if ln[:5].strip().isdigit()]
    assert [ln[:-9] for ln in replay_rows[1:]] == [ln[:-9] for ln in live_rows[1:]]  # all but the time column
    assert replay_rows[0].split()[:2] == live_rows[0].split()[:2]


# ------------------------------------------------------------------------------------------------
# The certificate
# ------------------------------------------------------------------------------------------------
def test_certificate_margin_of_lq_is_quu_relative_to_r(backend):
    """LQ: Quu_k = R + B^T P_{k+1} B, so the margin is min_k lambda_min(R^-1/2 Quu_k R^-1/2) >= 1,
    computed here from the Riccati recursion's own Quu."""
    d = lq_data()
    res = solve(backend, lq_problem(d))
    assert res.status == "converged" and res.info["certificate_ok"]
    _, _, _, Quus = riccati(d)
    L = np.linalg.cholesky(d["R"])
    Li = np.linalg.inv(L)
    want = [np.linalg.eigvalsh(Li @ Q @ Li.T)[0] for Q in Quus]
    assert res.info["certificate_margin"] == pytest.approx(min(want), rel=1e-9)
    assert res.info["certificate_margin_stage"] == int(np.argmin(want))
    assert res.info["certificate_margin"] >= 1.0 - 1e-12
    # the smallest eigenvalue of Quu itself is another figure: that of the least weighted control
    assert res.info["certificate_min_eig_quu"] == pytest.approx(min(np.linalg.eigvalsh(Q)[0] for Q in Quus), rel=1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_a_stopping_test_at_an_indefinite_point_is_not_converged(method, backend):
    # x0 = 0, u = 0 is stationary with l_uu = -4: with the gradient test made trivial and counted
    # at any lambda, the solver stops at once, but the certificate says it is no minimum.
    res = solve(backend, nonconvex_problem(0.0), method=method, tol_grad=1e300, lambda_converged=1e300)
    assert res.status == "not_certified" and not res.converged
    assert not res.info["certificate_ok"] and res.info["certificate_min_eig_quu"] < 0
    assert res.info["certificate_margin"] is None  # l_uu itself is indefinite there
    assert "not a certified local minimum" in res.info["message"]
    # the same test at the minimum is a converged, certified solve
    ok = solve(backend, nonconvex_problem(0.5), method=method)
    assert ok.status == "converged" and ok.info["certificate_margin"] > 0
