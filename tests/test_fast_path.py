"""The compiled DDP iteration (eyehand_casadi.solvers.ddp_compiled) against the numpy reference.

The reference is `common.backward_pass` / `ddp.forward_pass` / `solve_ddp(backend="numpy")`; the fast
path must give the same iterates (to 1e-10) and a SolverResult of the same structure.
"""
from __future__ import annotations

import copy

import casadi as ca
import numpy as np
import pytest

from eyehand_casadi.pipeline.settings import run_settings, search_options
from eyehand_casadi.ocp import OptimalControlProblem
from eyehand_casadi.solvers.ddp import ClosedLoopRollout, DDPOptions, solve_ddp
from eyehand_casadi.codegen import CodegenOptions
from eyehand_casadi.solvers.ddp_compiled import build_compiled_iteration

from problems import cartpole, sqrt_problem
from problems import nonconvex_problem as nonconvex
from problems import reference_backward as _reference_backward

TOL = 1e-10


def close(a, b, tol=TOL):
    """max |a - b| <= tol * max(1, max |b|)"""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    err = float(np.max(np.abs(a - b))) if b.size else 0.0
    assert err <= tol * scale, f"max difference {err:.3e} > {tol:.0e} * {scale:.3e}"


# ------------------------------------------------------------------------------------------------
# The default eye-hand problem
# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def eyehand(default_cfg, cache_dir):
    from eyehand_casadi.pipeline import build
    from eyehand_casadi.search import build_starts

    cfg = copy.deepcopy(default_cfg)  # N = 150, tau = 0.02, isotropic: the default problem
    problem, _ = build(run_settings(cfg), lambda m: None)
    codegen = CodegenOptions(cache_dir=str(cache_dir))
    its = {}
    for method, reg in (("ddp", "quu"), ("ilqr", "quu"), ("ddp", "vxx"), ("ilqr", "vxx")):
        its[method, reg] = build_compiled_iteration(problem.ocp, method, reg, codegen, log=lambda m: None)
        assert its[method, reg] is not None, "the compiled iteration could not be built"
    starts = build_starts(problem, search_options(cfg))
    return problem.ocp, starts[1].U0, its, codegen  # a saccadic start


@pytest.mark.parametrize("method", ["ddp", "ilqr"])
def test_backward_pass_equals_reference_incl_failed_factorisations(eyehand, method):
    ocp, U0, compiled, _ = eyehand
    X, _ = ocp.rollout(U0)
    its = {reg: compiled[method, reg] for reg in ("quu", "vxx")}
    for it in its.values():
        if it is not None:
            close(it.linearize(X, U0), X[1:], 1e-13)  # f along a rollout is the rollout
    seen_fail = seen_ok = False
    cases = [(0.0, "quu"), (1e-6, "quu"), (1e3, "quu"), (1e6, "quu")]
    if method == "ddp":
        cases += [(1e-2, "vxx"), (1e4, "vxx"), (1e8, "vxx")]
    for mu, reg in cases:
        ref = _reference_backward(ocp, X, U0, mu, method, reg, compute_min_eig=True)
        got = its[reg].backward(mu, reg, compute_min_eig=True)
        assert got.ok == ref.ok and got.failed_stage == ref.failed_stage, (mu, reg)
        assert got.min_eig_quu == pytest.approx(ref.min_eig_quu, rel=1e-9, abs=1e-9)
        for name in ("k", "K", "Vx", "Vxx", "dV"):
            close(getattr(got, name), getattr(ref, name))
        seen_fail |= not ref.ok
        seen_ok |= ref.ok
    assert seen_fail and seen_ok  # both branches exercised


def test_rollout_equals_reference(eyehand):
    ocp, U0, compiled, _ = eyehand
    X, J = ocp.rollout(U0)
    it = compiled["ddp", "quu"]
    rng = np.random.default_rng(0)
    k = 1e-3 * rng.normal(size=(ocp.N, ocp.nu))
    K = 1e-2 * rng.normal(size=(ocp.N, ocp.nu, ocp.nx))
    for alpha in (1.0, 0.3):
        a = it.rollout(X, U0, k, K, alpha)
        b = ClosedLoopRollout(ocp)(X, U0, k, K, alpha)
        close(a[0], b[0], 1e-13)
        close(a[1], b[1], 1e-13)
        assert a[2] == pytest.approx(b[2], rel=1e-13)
    Xz, Uz, Jz = it.rollout(X, U0, 0 * k, 0 * K, 1.0)  # no step: the same trajectory
    close(Xz, X, 1e-13)
    assert Jz == pytest.approx(J, rel=1e-13)


@pytest.mark.parametrize("method,regularization", [("ddp", "quu"), ("ilqr", "quu"), ("ddp", "vxx")])
def test_solve_gives_the_same_iterates(eyehand, method, regularization):
    ocp, U0, compiled, codegen = eyehand
    n = 8
    runs = {be: solve_ddp(ocp, U0=U0, options=DDPOptions(method=method, regularization=regularization,
                                                          max_iterations=n), backend=be, codegen=codegen)
            for be in ("compiled", "numpy")}
    fast, ref = runs["compiled"], runs["numpy"]
    assert fast.info["backend"] == "compiled" and ref.info["backend"] == "numpy"
    assert fast.iterations == ref.iterations == n and fast.status == ref.status
    # the regularisation was raised after failed factorisations, within the compared iterations
    assert any(e["n_backward"] > 1 for e in ref.info["log"])
    for a, b in zip(fast.info["log"], ref.info["log"]):
        for key in ("iter", "n_backward", "n_forward", "n_nonfinite", "accepted", "alpha"):
            assert a[key] == b[key], key
        for key in ("lambda", "cost", "expected", "actual", "grad"):
            assert a[key] == pytest.approx(b[key], rel=1e-8, abs=1e-12), key
    close(fast.cost_history, ref.cost_history)
    close(fast.X, ref.X)
    close(fast.U, ref.U)
    # Costates, gains and certificate come from the unregularised pass about the final iterate.
    # After 8 iterations that pass is indefinite (least-squares at the failing stages), where a
    # 1e-15 change of X moves V_x by ~1e-7 relative, so they are compared about the same iterate.
    it = compiled[method, regularization]
    it.linearize(ref.X, ref.U)
    a = it.backward(0.0, regularization, compute_min_eig=True, allow_indefinite=True)
    b = _reference_backward(ocp, ref.X, ref.U, 0.0, method, regularization, compute_min_eig=True, allow_indefinite=True)
    assert a.ok == b.ok == ref.info["certificate_ok"]
    close(a.Vx, ref.costates)
    close(a.Vx, b.Vx)
    if ref.info["certificate_ok"]:
        close(a.K, ref.info["gains"])
        close(a.k, ref.info["feedforward"])
    assert a.min_eig_quu == pytest.approx(b.min_eig_quu, rel=1e-9)
    # the same result structure
    assert set(fast.info) == set(ref.info)
    assert set(fast.info["timings"]) == set(ref.info["timings"])
    assert fast.info["timings"]["per_iteration"] < ref.info["timings"]["per_iteration"]


# ------------------------------------------------------------------------------------------------
# Small problems: whole solves, statuses, fallbacks
# ------------------------------------------------------------------------------------------------
CASES = [
    ("cartpole", cartpole, {}),
    ("nonconvex", lambda: nonconvex(0.5), {}),                      # failed Cholesky, recovery
    ("saddle", lambda: nonconvex(0.0), {}),                         # line_search_failed, min eig < 0
    ("reg_limit", lambda: nonconvex(0.5), {"lambda_max": 1.0}),     # regularization_limit
    ("nan", sqrt_problem, {}),                                      # non-finite rollouts rejected
]


@pytest.mark.parametrize("method", ["ddp", "ilqr"])
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_small_problems_whole_solves_agree(case, method, cache_dir):
    _, make, kw = case
    prob = make()
    codegen = CodegenOptions(cache_dir=str(cache_dir))
    runs = {be: solve_ddp(prob, options=DDPOptions(method=method, **kw), backend=be, codegen=codegen)
            for be in ("compiled", "numpy")}
    fast, ref = runs["compiled"], runs["numpy"]
    assert fast.info["backend"] == "compiled"
    assert fast.status == ref.status and fast.iterations == ref.iterations
    assert [e["n_backward"] for e in fast.info["log"]] == [e["n_backward"] for e in ref.info["log"]]
    assert [e["n_nonfinite"] for e in fast.info["log"] if "n_nonfinite" in e] == \
           [e["n_nonfinite"] for e in ref.info["log"] if "n_nonfinite" in e]
    close(fast.cost_history, ref.cost_history, 1e-9)
    close(fast.U, ref.U, 1e-9)
    close(fast.costates, ref.costates, 1e-9)
    assert fast.info["certificate_min_eig_quu"] == pytest.approx(ref.info["certificate_min_eig_quu"], rel=1e-8)
    assert fast.info["certificate_ok"] == ref.info["certificate_ok"]
    for key in ("gains", "feedforward"):
        if ref.info[key] is None:
            assert fast.info[key] is None
        else:
            close(fast.info[key], ref.info[key], 1e-9)


def test_infeasible_warm_start_agrees(cache_dir):
    prob = cartpole()
    codegen = CodegenOptions(cache_dir=str(cache_dir))
    opt = solve_ddp(prob, backend="numpy")
    X0 = opt.X + 0.05 * np.random.default_rng(5).normal(size=opt.X.shape)
    runs = {be: solve_ddp(prob, U0=opt.U, X0=X0, backend=be, codegen=codegen) for be in ("compiled", "numpy")}
    assert runs["compiled"].info["backend"] == "compiled"
    assert runs["compiled"].info["initial_defect"] == pytest.approx(runs["numpy"].info["initial_defect"], rel=1e-12)
    assert runs["compiled"].iterations == runs["numpy"].iterations
    close(runs["compiled"].U, runs["numpy"].U, 1e-9)


def test_problem_without_sx_form_falls_back_to_numpy():
    # an MX model with a linear solve has no SX expansion: the compiled backend is not available
    x = ca.MX.sym("x", 2)
    u = ca.MX.sym("u", 1)
    A = ca.vertcat(ca.horzcat(2 + x[0] ** 2, 0.1), ca.horzcat(0.1, 1.0))
    f = ca.Function("f", [x, u], [x + 0.1 * ca.solve(A, ca.vertcat(x[1], u[0]), "ldl")])
    l = ca.Function("l", [x, u], [ca.sumsqr(x) + u[0] ** 2])
    lf = ca.Function("lf", [x], [10 * ca.sumsqr(x - 1)])
    prob = OptimalControlProblem(f, l, lf, np.array([0.0, 0.0]), 8)
    assert build_compiled_iteration(prob, "ddp") is None
    res = solve_ddp(prob)
    assert res.info["backend"] == "numpy" and res.status == "converged"
    ref = solve_ddp(prob, backend="numpy")
    assert res.cost == ref.cost


def test_backend_option_is_validated():
    with pytest.raises(ValueError, match="backend"):
        solve_ddp(nonconvex(0.5), backend="fortran")
