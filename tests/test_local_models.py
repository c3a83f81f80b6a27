"""The stage cost's derivatives through its local model (local_models, costs.bivariate_normal_orthant_local):
the gate cost's orthant is evaluated at the point and carried as a Taylor polynomial, not differentiated."""
import dataclasses

import casadi as ca
import numpy as np
import pytest

from eyehand_casadi.local_models import cost_derivative_function
from eyehand_casadi.model import layout
from eyehand_casadi.model.costs import _ORTHANT_DERIVATIVES, bivariate_normal_orthant
from eyehand_casadi.pipeline.settings import run_settings
from eyehand_casadi.problem import build_problem


def _orthant_value(h, k, rho, nodes=400):
    """Phi_2 by the same Drezner-Wesolowsky integral on a 400-node rule (converged to rounding)."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    top = np.arcsin(rho)
    s = np.sin(top * 0.5 * (x + 1))
    integral = np.sum(0.5 * w * np.exp(-(h * h + k * k - 2 * h * k * s) / (2 * (1 - s * s))))
    from scipy.special import ndtr
    return float(ndtr(h) * ndtr(k) + top * integral / (2 * np.pi))


@pytest.mark.parametrize("z", [(0.3, -0.7, -0.4), (-2.5, 1.0, 0.6), (4.0, 3.5, -0.85), (0.0, 0.0, 0.0)])
def test_closed_form_orthant_derivatives_match_differences_of_the_integral(z):
    h = 1e-4
    grad, hess = (np.array(v) for v in _ORTHANT_DERIVATIVES(z))
    z = np.array(z)
    val = lambda v: _orthant_value(*v)  # noqa: E731
    e = np.eye(3)
    fd_grad = np.array([(val(z + h * e[i]) - val(z - h * e[i])) / (2 * h) for i in range(3)])
    fd_hess = np.array([[(val(z + h * e[i] + h * e[j]) - val(z + h * e[i] - h * e[j]) - val(z - h * e[i] + h * e[j])
                          + val(z - h * e[i] - h * e[j])) / (4 * h * h) for j in range(3)] for i in range(3)])
    assert np.allclose(grad.ravel(), fd_grad, rtol=1e-6, atol=1e-9)
    assert np.allclose(hess, fd_hess, rtol=1e-4, atol=1e-6)
    zz = ca.SX.sym("z", 3)
    quad = ca.Function("q", [zz], [bivariate_normal_orthant(zz[0], zz[1], zz[2])])
    assert float(quad(z)) == pytest.approx(val(z), abs=1e-9)


def _crossing_points(problem, rng, count):
    """(x, u) with one hand stepping across its gate's line, near or between its obstacles, the
    obstacles moved off their prior means and the variances spread over six orders of magnitude."""
    ocp = problem.ocp
    for _ in range(count):
        x, u = ocp.x0.copy(), rng.normal(0, 0.003, ocp.nu)
        x[layout.NX_MEAN:] *= np.exp(rng.normal(0, 1.5, x.size - layout.NX_MEAN))
        gate = int(rng.integers(0, 2))
        _, hand, (ia, ib) = layout.GATES[gate]
        x[ia:ia + 2] += rng.normal(0, 0.01, 2)
        x[ib:ib + 2] += rng.normal(0, 0.01, 2)
        b1, b2 = x[ia:ia + 2], x[ib:ib + 2]
        e = (b2 - b1) / np.linalg.norm(b2 - b1)
        n = np.array([-e[1], e[0]])
        n = n if np.dot(n, x[layout.TARGET:layout.TARGET + 2] - (b1 + b2) / 2) > 0 else -n
        x[hand:hand + 2] = b1 + rng.uniform(-0.6, 1.6) * (b2 - b1) - n * rng.uniform(0, 0.01)
        u[2 * gate:2 * gate + 2] = n * rng.uniform(0.003, 0.02) + e * rng.normal(0, 0.003)
        yield x, u


@pytest.mark.parametrize("belief", ["isotropic", "diagonal", "full"])
@pytest.mark.parametrize("certainty_equivalent", [False, True])
def test_local_model_gives_the_derivatives_of_the_cost(default_cfg, belief, certainty_equivalent):
    """Gradient and Hessian through the local model against CasADi's AD of the cost itself, where
    the gate cost is large: they differ only by the quadrature's error in the derivatives (the
    local model's are exact), measured here at < 2e-7 of the gate cost's own derivatives."""
    s = run_settings(default_cfg)
    params = dataclasses.replace(s.params, sigma_gate=0.01) if belief == "full" else s.params
    problem = build_problem(params, s.scene, 10, belief, certainty_equivalent=certainty_equivalent)
    no_gate = build_problem(dataclasses.replace(params, gate_weight=0.0), s.scene, 10, belief,
                            certainty_equivalent=certainty_equivalent)
    ocp = problem.ocp
    direct, local = cost_derivative_function(ocp.l), cost_derivative_function(ocp.l, ocp.supplied["l_local"])
    rest = cost_derivative_function(no_gate.ocp.l)
    for x, u in _crossing_points(problem, np.random.default_rng(7), 60):
        (g, H), (gl, Hl), (g0, H0) = ([np.array(v) for v in fn(x, u)] for fn in (direct, local, rest))
        gate_g, gate_H = np.abs(g - g0).max(), np.abs(H - H0).max()
        assert gate_H > 0  # the point exercises the gate cost
        assert np.abs(gl - g).max() <= 2e-7 * gate_g
        assert np.abs(Hl - H).max() <= 2e-7 * gate_H


# ------------------------------------------------------------------------------------------------
# The dynamics' local model (E_b[W]'s closed form carried as its Taylor polynomial in (nu, var))
# ------------------------------------------------------------------------------------------------
REGIMES = {"fovea": (0.0, 0.6), "edge": (0.8, 1.2), "periphery": (2.0, 3.5)}  # element-gaze distance / eta


def _frozen_w_step(problem):
    """f with W evaluated at a second copy of the state (x, u, x_bar) -> x': at x_bar = x its value is
    f's, and its derivatives in (x, u) are f's without every term that runs through W."""
    from eyehand_casadi.model.dynamics import mean_step, process_noise_variances
    from eyehand_casadi.model.observation import belief_observation_variances
    from eyehand_casadi.problem import uncertain_jacobian

    ocp, rep, p, nm = problem.ocp, problem.representation, problem.params, layout.NX_MEAN
    x, u, x_bar = ca.SX.sym("x", ocp.nx), ca.SX.sym("u", ocp.nu), ca.SX.sym("x_bar", ocp.nx)
    W = belief_observation_variances(x_bar[:nm], rep.variances(x_bar[nm:]), p)
    P_next = rep.covariance_update(x[nm:], uncertain_jacobian(p)(x[:nm], u), ca.DM(process_noise_variances(p)), W)
    return ca.Function("frozen_w_step", [x, u, x_bar], [ca.vertcat(mean_step(x[:nm], u, p), P_next)])


def _beliefs_in(problem, regime, rng, count):
    """(x, u, lam): every uncertain element at a distance from the gaze in the regime's band (a
    multiple of the fovea's radius eta, the edge eta +- 0.2 eta = +- 1.4 l_d), in a random direction,
    with standard deviations from 0.001 to 0.03 (the steady hands to the prior's obstacles)."""
    ocp, p = problem.ocp, problem.params
    lo, hi = REGIMES[regime]
    for _ in range(count):
        x = ocp.x0.copy()
        x[layout.GAZE:layout.GAZE + 2] = rng.uniform(0.3, 0.7, 2)
        x[layout.K] = rng.uniform(0.0, 2.0)
        for i in layout.UNCERTAIN_STATE_INDEX:
            angle = rng.uniform(0, 2 * np.pi)
            x[i:i + 2] = x[layout.GAZE:layout.GAZE + 2] + rng.uniform(lo, hi) * p.eta * np.array([np.cos(angle), np.sin(angle)])
        x[layout.NX_MEAN:] = 10 ** rng.uniform(-6, -3, ocp.nx - layout.NX_MEAN)
        yield x, rng.normal(0, 0.003, ocp.nu), rng.normal(0, 1, ocp.nx)


@pytest.mark.parametrize("regime", sorted(REGIMES))
@pytest.mark.parametrize("belief", ["isotropic", "diagonal"])
@pytest.mark.parametrize("certainty_equivalent", [False, True])
def test_dynamics_local_model_gives_the_derivatives_of_f(default_cfg, regime, belief, certainty_equivalent):
    """f's Jacobian and the Hessian of lam^T f through the local model (problem.supplied["f_local"])
    against CasADi's AD of f itself, with E_b[W], every element foveal, at the fovea's edge or
    peripheral: they differ by rounding only, asserted at 1e-8 of the size of the terms through W
    (the part the local model replaces: f's derivatives less those of f with W frozen)."""
    from eyehand_casadi.local_models import dynamics_derivatives

    s = run_settings(default_cfg)
    params = dataclasses.replace(s.params, observation_noise="expected")
    problem = build_problem(params, s.scene, 10, belief, certainty_equivalent=certainty_equivalent)
    ocp = problem.ocp
    x, u, lam, x_bar = (ca.SX.sym(n, k) for n, k in (("x", ocp.nx), ("u", ocp.nu), ("lam", ocp.nx), ("xb", ocp.nx)))
    f_val = ocp.f(x, u)
    frozen = _frozen_w_step(problem)(x, u, x_bar)
    J_frozen, H_frozen = dynamics_derivatives(frozen, x, u, lam)
    J_frozen, H_frozen = ca.substitute([J_frozen, H_frozen], [x_bar], [x])
    parts = ca.Function("parts", [x, u, lam], [ca.densify(e) for e in (
        *dynamics_derivatives(f_val, x, u, lam), *dynamics_derivatives(f_val, x, u, lam, ocp.supplied["f_local"]),
        J_frozen, H_frozen)])
    for xv, uv, lv in _beliefs_in(problem, regime, np.random.default_rng(11), 12):
        J, H, J_local, H_local, J_rest, H_rest = (np.array(v) for v in parts(xv, uv, lv))
        w_J, w_H = np.abs(J - J_rest).max(), np.abs(H - H_rest).max()  # the size of the terms through W
        assert w_J > 0 and w_H > 0  # the point exercises them
        # each entry: 1e-8 of the W terms' size, plus 1e-12 of the entry for the rounding of the terms
        # that do not run through W (both sides compute them, by different AD graphs)
        assert np.all(np.abs(J_local - J) <= 1e-8 * w_J + 1e-12 * np.abs(J))
        assert np.all(np.abs(H_local - H) <= 1e-8 * w_H + 1e-12 * np.abs(H))


def test_the_local_model_is_supplied_where_f_has_the_closed_form(default_cfg):
    """f_local with E_b[W] on the compact beliefs; none with W(mean) (cheap to differentiate) or
    on the full belief (its own supplied f_jacobian / f_hessian)."""
    s = run_settings(default_cfg)
    expected = dataclasses.replace(s.params, observation_noise="expected")
    assert "f_local" in build_problem(expected, s.scene, 5, "isotropic").ocp.supplied
    assert "f_local" not in build_problem(dataclasses.replace(s.params, observation_noise="mean"), s.scene, 5).ocp.supplied
    full = build_problem(dataclasses.replace(expected, sigma_gate=0.01), s.scene, 5, "full").ocp.supplied
    assert "f_local" not in full and "f_hessian" in full


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
def test_solves_with_and_without_the_dynamics_local_model_agree(default_cfg, backend):
    """The DDP solve with E_b[W] at N 40 from the search's first saccadic start, with f's
    derivatives through the local model and by CasADi's AD of f: the same cost (to 1e-8 relative)
    and iterations within 1 (the two differ by rounding in the derivatives).  `compiled`: the
    generated iteration (solvers.kernels); `numpy`: the reference DDP on ocp.derivative_functions."""
    from eyehand_casadi.config import load_config
    from eyehand_casadi.ocp import OptimalControlProblem
    from eyehand_casadi.pipeline.settings import search_options
    from eyehand_casadi.search import build_starts
    from eyehand_casadi.solvers.ddp import solve_ddp

    cfg = load_config(None, ["model.observation_noise=expected", "horizon.N=40", "horizon.tau=0.075"])
    s = run_settings(cfg)
    problem = build_problem(s.params, s.scene, s.N, s.belief)
    ocp = problem.ocp
    direct = OptimalControlProblem(ocp.f, ocp.l, ocp.lf, ocp.x0, ocp.N, name=ocp.name + "_direct",
                                   supplied={k: v for k, v in ocp.supplied.items() if k != "f_local"})
    start = next(st for st in build_starts(problem, search_options(cfg)) if st.stage == "schedule")
    res = [solve_ddp(p, start.U0, None, s.ddp, backend, s.codegen) for p in (ocp, direct)]
    assert all(r.info["backend"] == backend for r in res)
    assert res[0].iterations > 5  # a real solve, not a first-iteration stop
    assert res[0].cost == pytest.approx(res[1].cost, rel=1e-8)
    assert abs(res[0].iterations - res[1].iterations) <= 1
