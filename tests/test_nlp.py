"""Multiple-shooting NLP (Ipopt, fatrop), its KKT residuals and the solver comparison.

References are computed independently here: a finite-horizon Riccati recursion for a
linear-quadratic problem, and single shooting over the controls for a nonlinear pendulum.
"""
from __future__ import annotations

import dataclasses
import json
import shutil

import casadi as ca
import numpy as np
import pytest

from eyehand_casadi.ocp import OptimalControlProblem
from eyehand_casadi.solvers.compare import DEFAULT_TOLERANCES, compare_solutions, format_comparison
from eyehand_casadi.codegen import CodegenOptions
from eyehand_casadi.solvers.nlp import NLPOptions, kkt_residuals, solve_nlp
from eyehand_casadi.solvers.result import SolverResult
from problems import LQ, swing_pendulum

SOLVERS = ["ipopt", "fatrop"]


def single_shooting(problem, U_init):
    """Reference: Ipopt over the controls only, states eliminated by a symbolic rollout."""
    N, nu = problem.N, problem.nu
    Uv = ca.SX.sym("U", nu, N)
    xk = ca.DM(problem.x0)
    J = 0
    for k in range(N):
        J += problem.l(xk, Uv[:, k])
        xk = problem.f(xk, Uv[:, k])
    J += problem.lf(xk)
    solver = ca.nlpsol("single_shooting", "ipopt", {"x": ca.vec(Uv), "f": J},
                       {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-12}})
    sol = solver(x0=np.asarray(U_init, float).reshape(N, nu).ravel())  # = vec(U^T), stage-major
    assert solver.stats()["success"]
    U = np.array(sol["x"]).reshape(N, nu)
    X, cost = problem.rollout(U)
    return X, U, cost


@pytest.fixture(scope="module")
def lq():
    return LQ()


@pytest.fixture(scope="module")
def pend():
    return swing_pendulum()


@pytest.fixture(scope="module")
def pend_solutions(pend):
    return {s: solve_nlp(pend, solver=s) for s in SOLVERS}


# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("solver", SOLVERS)
def test_lq_matches_riccati(lq, solver):
    X_ref, U_ref, J_ref, Vx_ref = lq.riccati()
    res = solve_nlp(lq.problem, solver=solver)
    assert res.converged, res.status
    assert res.info["success"]
    assert abs(res.cost - J_ref) <= 1e-6 * max(1.0, abs(J_ref))
    assert np.max(np.abs(res.U - U_ref)) <= 1e-5
    assert np.max(np.abs(res.X - X_ref)) <= 1e-5
    assert res.costates.shape == (lq.N + 1, lq.nx)
    assert np.max(np.abs(res.costates - Vx_ref)) <= 1e-5
    assert res.iterations >= 1 and res.wall_time_s > 0


def test_fatrop_detects_the_stage_structure(lq):
    res = solve_nlp(lq.problem, solver="fatrop")
    s = res.info["fatrop_structure"]
    N, nx, nu = lq.N, lq.nx, lq.nu
    assert s["N"] == N
    assert list(s["nx"]) == [nx] * (N + 1)
    assert list(s["nu"]) == [nu] * N + [0]
    assert list(s["ng"]) == [nx] + [0] * N  # x_0 = x0 is stage 0's only path constraint


def test_riccati_solution_is_kkt_point_in_costate_convention(lq):
    """The convention of kkt_residuals, checked without any NLP solver: Riccati V_x are the lam_k."""
    X, U, _, Vx = lq.riccati()
    kkt = kkt_residuals(lq.problem, X, U, Vx)
    assert kkt["primal"] <= 1e-9
    assert kkt["dual"] <= 1e-9
    flipped = kkt_residuals(lq.problem, X, U, -Vx)
    assert flipped["dual"] > 1e-2


@pytest.mark.parametrize("solver", SOLVERS)
def test_pendulum_matches_single_shooting(pend, pend_solutions, solver):
    X_ref, U_ref, J_ref = single_shooting(pend, np.zeros((pend.N, pend.nu)))
    res = pend_solutions[solver]
    assert res.converged, res.status
    assert abs(res.cost - J_ref) <= 1e-6 * max(1.0, abs(J_ref))
    assert np.max(np.abs(res.U - U_ref)) <= 1e-5
    assert np.max(np.abs(res.X - X_ref)) <= 1e-5
    # The problem is genuinely nonlinear: the final angle is far from the small-angle regime.
    assert X_ref[-1, 0] > 1.5


def test_ipopt_and_fatrop_agree_on_swing_pendulum(pend_solutions):
    a, b = pend_solutions["ipopt"], pend_solutions["fatrop"]
    assert abs(a.cost - b.cost) <= 1e-6 * max(1.0, abs(a.cost))
    assert np.max(np.abs(a.U - b.U)) <= 1e-5
    assert np.max(np.abs(a.costates - b.costates)) <= 1e-5


@pytest.mark.parametrize("solver", SOLVERS)
def test_kkt_residuals_zero_at_solution_nonzero_when_perturbed(pend, pend_solutions, solver):
    res = pend_solutions[solver]
    kkt = kkt_residuals(pend, res.X, res.U, res.costates)
    assert kkt["primal"] <= 1e-8
    assert kkt["dual"] <= 1e-8
    assert len(kkt["primal_per_stage"]) == pend.N + 1
    assert len(kkt["dual_x_per_stage"]) == pend.N + 1
    assert len(kkt["dual_u_per_stage"]) == pend.N

    # Perturb one control, keep the states: the gap after that stage opens, and only that one.
    U = res.U.copy()
    U[5] += 1e-2
    bad = kkt_residuals(pend, res.X, U, res.costates)
    assert bad["primal"] > 1e-4
    assert bad["worst_primal_stage"] == 6
    others = np.delete(np.array(bad["primal_per_stage"]), 6)
    assert np.max(others) <= 1e-8
    # f is affine in u and l_u = dt * 0.05 * u, so only dL/du_5 moves, by exactly dt * 0.05 * 1e-2.
    assert bad["dual"] == pytest.approx(0.1 * 0.05 * 1e-2, rel=1e-4)
    assert bad["worst_dual_stage"] == 5

    # Perturb all controls and roll out: feasible, but no longer stationary.
    U = res.U + 1e-2
    X, _ = pend.rollout(U)
    bad = kkt_residuals(pend, X, U, res.costates)
    assert bad["primal"] <= 1e-10
    assert bad["dual"] > 1e-4


def test_solver_reported_infeasibilities(pend, pend_solutions):
    ip = pend_solutions["ipopt"]
    assert ip.info["infeasibility_source"] == "ipopt"
    assert ip.info["primal_infeasibility"] <= 1e-8
    assert ip.info["dual_infeasibility"] <= 1e-8
    assert len(ip.info["iteration_log"]["obj"]) == ip.iterations + 1
    fa = pend_solutions["fatrop"]
    assert fa.info["primal_infeasibility"] <= 1e-8 and fa.info["dual_infeasibility"] <= 1e-8
    json.dumps(ip.info)  # JSON-friendly
    json.dumps(fa.info)
    # the solvers' own figures agree with the KKT residuals evaluated here at their solutions
    for res in (ip, fa):
        kkt = kkt_residuals(pend, res.X, res.U, res.costates)
        assert kkt["primal"] <= 1e-8 and kkt["dual"] <= 1e-6
    # Ipopt's log: the last objective is the cost of the returned trajectory
    assert ip.info["iteration_log"]["obj"][-1] == pytest.approx(ip.cost, rel=1e-9)


def test_warm_start_with_multipliers(pend, pend_solutions):
    cold = pend_solutions["ipopt"]
    assert cold.iterations > 3  # otherwise the warm-start assertion below would say nothing
    warm = solve_nlp(pend, cold.U, cold.X, solver="ipopt", costates_init=cold.costates)
    assert warm.converged, warm.status
    assert warm.info["warm_start_multipliers"]
    assert warm.iterations <= 3
    # The multipliers arrived in Ipopt's convention: dual infeasibility already ~0 at iteration 0.
    assert warm.info["iteration_log"]["inf_du"][0] <= 1e-6
    assert np.max(np.abs(warm.U - cold.U)) <= 1e-8
    # ... which it is not when they are handed over with the wrong sign.
    wrong = solve_nlp(pend, cold.U, cold.X, solver="ipopt", costates_init=-cold.costates)
    assert wrong.info["iteration_log"]["inf_du"][0] > 1e-3


@pytest.mark.parametrize("solver", SOLVERS)
def test_expanded_sx_transcription_gives_the_same_solution(pend, pend_solutions, solver):
    res = solve_nlp(pend, solver=solver, options=NLPOptions(expand=True))
    assert res.info["expand"] and res.converged
    ref = pend_solutions[solver]
    assert np.max(np.abs(res.U - ref.U)) <= 1e-8
    assert np.max(np.abs(res.costates - ref.costates)) <= 1e-8


@pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="no C compiler")
def test_codegen_jit(lq):
    _, U_ref, J_ref, Vx_ref = lq.riccati()
    res = solve_nlp(lq.problem, solver="ipopt", codegen=CodegenOptions())
    assert res.info["codegen"]
    assert res.converged
    assert abs(res.cost - J_ref) <= 1e-6 * max(1.0, abs(J_ref))
    assert np.max(np.abs(res.U - U_ref)) <= 1e-5
    assert np.max(np.abs(res.costates - Vx_ref)) <= 1e-5


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_compiled_externals_without_derivatives(tmp_path, pend_solutions):
    """problem.functions replaced by compiled externals (no derivative code): the NLP falls back to
    the problem's symbolic f, l, lf and finds the same solution; KKT residuals work too."""
    from eyehand_casadi.codegen import compile_functions
    from eyehand_casadi.ocp import COMPILED_FUNCTIONS

    prob = swing_pendulum(name="pendulum_compiled")
    compiled, info = compile_functions({k: prob.functions[k] for k in COMPILED_FUNCTIONS}, prob.name,
                                       cache_dir=tmp_path, log=lambda m: None)
    if not info.compiled:
        pytest.skip(info.message)
    prob.use_functions(compiled)
    assert prob.functions["f"].is_a("External")
    ref = pend_solutions["ipopt"]
    for solver in SOLVERS:
        res = solve_nlp(prob, solver=solver)
        assert res.converged, res.status
        assert res.info["model_functions"].startswith("problem.f/l/lf")
        assert np.max(np.abs(res.U - ref.U)) <= 1e-8
        assert abs(res.cost - ref.cost) <= 1e-10
    assert kkt_residuals(prob, ref.X, ref.U, ref.costates)["dual"] <= 1e-8


# ------------------------------------------------------------------------------------------------
def _as(res: SolverResult, solver: str, **info) -> SolverResult:
    return dataclasses.replace(res, solver=solver, X=res.X.copy(), U=res.U.copy(),
                               costates=None if res.costates is None else res.costates.copy(),
                               info=dict(info))


def test_compare_agrees_on_same_solution(pend, pend_solutions):
    nlp = pend_solutions["ipopt"]
    ddp = _as(nlp, "ddp", certificate_min_eig_quu=0.25)
    ddp.status = "converged"
    report = compare_solutions(pend, ddp, nlp, DEFAULT_TOLERANCES)
    assert report["agree"], report["reasons"]
    assert report["reasons"] == []
    assert report["cost_rel_diff"] == 0.0 and report["max_abs_du"] == 0.0
    assert report["kkt_at_ddp"]["dual"] <= 1e-8
    assert report["ddp_certificate_min_eig_quu"] == 0.25
    json.dumps(report)
    text = format_comparison(report)
    assert text.splitlines()[-1] == "agree: true"

    # ipopt against fatrop: different solvers, same optimum.
    report = compare_solutions(pend, pend_solutions["fatrop"], nlp)
    assert report["agree"], report["reasons"]


def test_compare_disagrees_on_different_trajectories(pend, pend_solutions):
    nlp = pend_solutions["ipopt"]
    U = nlp.U + 0.05
    X, J = pend.rollout(U)
    other = SolverResult(solver="ddp", X=X, U=U, cost=J, status="converged", iterations=7,
                         wall_time_s=0.01, costates=nlp.costates.copy())
    report = compare_solutions(pend, other, nlp)
    assert not report["agree"]
    text = " | ".join(report["reasons"])
    assert "controls" in text and "states" in text and "kkt_dual" in text
    assert "kkt_primal" not in text  # a rollout is feasible
    assert report["max_abs_du"] == pytest.approx(0.05)
    assert "not a KKT point" in report["note"]
    assert f"{J:.12g}" in report["note"] and f"{nlp.cost:.12g}" in report["note"]
    assert format_comparison(report).splitlines()[-1] == "agree: false"

    # Looser tolerances on everything but the controls still disagree, for the controls only.
    loose = {"cost_rel": 1.0, "states": 10.0, "kkt_dual": 1e3, "controls": 1e-3}
    report = compare_solutions(pend, other, nlp, loose)
    assert not report["agree"]
    assert len(report["reasons"]) == 1 and report["reasons"][0].startswith("controls")


def test_compare_without_costates_skips_kkt(pend, pend_solutions):
    nlp = pend_solutions["ipopt"]
    ddp = _as(nlp, "ddp")
    ddp.costates = None
    report = compare_solutions(pend, ddp, nlp)
    assert report["kkt_at_ddp"] is None
    assert report["agree"]
    assert any("no costates" in w for w in report["warnings"])
    assert "not checked" in format_comparison(report)


@pytest.mark.parametrize("solver", SOLVERS)
def test_verbose_prints_solver_table_silent_otherwise(capfd, solver):
    prob = swing_pendulum(N=5, name="pendulum_verbose")
    solve_nlp(prob, solver=solver)
    out = capfd.readouterr()
    assert out.out.strip() == "" and out.err.strip() == ""
    solve_nlp(prob, solver=solver, options=NLPOptions(verbose=True))
    out = capfd.readouterr().out
    assert "iter" in out and "objective" in out and "inf_pr" in out


def test_compare_reports_different_local_minima():
    """A double well at the end: swinging left or right gives two local minima of different cost."""
    dt = 0.1
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.vertcat(x[0] + dt * x[1], x[1] + dt * (-ca.sin(x[0]) + u[0]))])
    l = ca.Function("l", [x, u], [0.5 * dt * 0.1 * u[0] ** 2])
    lf = ca.Function("lf", [x], [10.0 * (x[0] ** 2 - 1.0) ** 2 + x[1] ** 2])
    prob = OptimalControlProblem(f, l, lf, np.array([0.1, 0.0]), 15, name="double_well")
    right = solve_nlp(prob, np.full((15, 1), 1.0))
    left = solve_nlp(prob, np.full((15, 1), -1.0))
    assert right.converged and left.converged
    assert right.X[-1, 0] > 0.5 and left.X[-1, 0] < -0.5
    report = compare_solutions(prob, right, left)
    assert not report["agree"]
    assert "different local minima" in report["note"]
    assert f"{right.cost:.12g}" in report["note"] and f"{left.cost:.12g}" in report["note"]
    assert format_comparison(report).splitlines()[-1] == "agree: false"
