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
