"""E_b[W] (model.observation_noise: expected, issue 21): the belief-averaged observation noise of
eq. 6-8 (a closed form, observation.expected_fovea_sigmoid) against an independent Monte Carlo of the
same expectation at foveal, edge and peripheral distances, against the exact integral and the
reference Gauss-Hermite quadrature within its measured error bounds, its limits, and the two paths
(CasADi, numpy) that use it agreeing."""
from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from eyehand_casadi.config import load_config
from eyehand_casadi.pipeline.settings import model_parameters
from eyehand_casadi.model import layout
from eyehand_casadi.model.observation import (belief_observation_variances, element_observation_variances,
                                              expected_element_observation_variances, expected_fovea_sigmoid,
                                              quadrature_element_observation_variances)

OBSTACLE = layout.UNCERTAIN_ELEMENTS.index("obstacle1")
HAND = layout.UNCERTAIN_ELEMENTS.index("hand2")


@pytest.fixture(scope="module")
def params():
    return dataclasses.replace(model_parameters(load_config(None)), observation_noise="expected")


def state_with(element: int, offset_xy) -> np.ndarray:
    """The default start state with the gaze at (0.5, 0.5), k settled, and `element` at gaze + offset."""
    s = np.zeros(layout.NX_MEAN)
    s[layout.GAZE:layout.GAZE + 2] = 0.5
    s[layout.K] = 1.0
    for e, i in enumerate(layout.UNCERTAIN_STATE_INDEX):
        s[i:i + 2] = (0.9, 0.9)  # every other element far in the periphery
    i = layout.UNCERTAIN_STATE_INDEX[element]
    s[i:i + 2] = 0.5 + np.asarray(offset_xy, float)
    return s


def expected(params, s, std, rule=expected_element_observation_variances):
    S, V = ca.SX.sym("s", layout.NX_MEAN), ca.SX.sym("v", layout.N_UNCERTAIN)
    fun = ca.Function("E", [S, V], [rule(S, V, params)])
    return np.asarray(fun(s, np.full(layout.N_UNCERTAIN, std ** 2))).ravel()


def at_mean(params, s):
    S = ca.SX.sym("s", layout.NX_MEAN)
    return np.asarray(ca.Function("W", [S], [element_observation_variances(S, params)])(s)).ravel()


def monte_carlo(params, s, element, std, n=2_000_000, seed=1):
    """E[v(x)] over x ~ N(mean, std^2 I) of one element, by sampling and eq. 6-8 at each sample
    (written out in numpy, not the quadrature's code): the mean and its standard error."""
    p = params
    rng = np.random.default_rng(seed)
    i = layout.UNCERTAIN_STATE_INDEX[element]
    x = s[i:i + 2] + std * rng.standard_normal((n, 2))
    d = np.sqrt(np.sum((x - s[layout.GAZE:layout.GAZE + 2]) ** 2, axis=1) + p.distance_eps ** 2)
    t = (d - p.eta) / p.l_d
    kt = (p.mu - s[layout.K]) / p.l_k
    v = p.delay_amplitude * (0.5 + kt / (2 * np.sqrt(kt * kt + 1))) + p.sigma_o * (0.5 + t / (2 * np.sqrt(t * t + 1)))
    if layout.UNCERTAIN_ELEMENTS[element].startswith("hand"):
        v = 1 / (1 / p.sigma_p + 1 / v)
    return v.mean(), v.std() / np.sqrt(n)


# The closed form's largest relative error against the exact (Rice) integral over |mean - gaze| in
# [0, 0.12], measured by scripts/observation_noise_accuracy.py before these tests were written:
# 0.70% at std 0.002, 2.84% at 0.006, 4.58% at 0.01, 0.80% at 0.03.  The tolerances are those bounds
# rounded up (and the Monte Carlo's 4 standard errors).
BOUND = {0.002: 0.01, 0.006: 0.03, 0.01: 0.05, 0.03: 0.01}
# A hand: the fusion of the expected vision against E[fusion], measured against Monte Carlo over the
# distance at std 0.002: 2.57% at most (Jensen's gap of the concave fusion; observation.py).
HAND_BOUND = 0.03


@pytest.mark.parametrize("distance", [0.005, 0.035, 0.045, 0.1], ids=["foveal", "edge", "outside_edge", "peripheral"])
@pytest.mark.parametrize("std", [0.002, 0.006, 0.03])
def test_expected_noise_against_monte_carlo(params, distance, std):
    s = state_with(OBSTACLE, (distance, 0.0))
    got = expected(params, s, std)[OBSTACLE]
    mc, se = monte_carlo(params, s, OBSTACLE, std)
    assert abs(got - mc) <= BOUND[std] * mc + 4 * se, (got, mc, se)


def exact_sigmoid_expectation(nu, std, eta, l_d):
    """E[sigmoid((d - eta) / l_d)] for d ~ Rice(nu, std), by the trapezoid rule in polar coordinates
    about the gaze (written here, numpy only): the angular integral is the scaled Bessel function
    (1/pi) int_0^pi exp(z (cos theta - 1)) dtheta, z = r nu / std^2, kept finite by the scaling."""
    r = np.linspace(0.0, nu + 10 * std, 4001)[1:]
    theta = np.linspace(0.0, np.pi, 2001)
    i0e = np.trapezoid(np.exp(np.outer(r * nu / std ** 2, np.cos(theta) - 1)), theta, axis=1) / np.pi
    pdf = r / std ** 2 * np.exp(-(r - nu) ** 2 / (2 * std ** 2)) * i0e
    t = (r - eta) / l_d
    return np.trapezoid(pdf * (0.5 + t / (2 * np.sqrt(t * t + 1))), r) / np.trapezoid(pdf, r)


@pytest.mark.parametrize("std", [0.002, 0.006, 0.01, 0.03])
def test_closed_form_within_its_measured_bound_of_the_exact_integral(params, std):
    nus = np.array([0.0, 0.005, 0.011, 0.02, 0.03, 0.035, 0.04, 0.05, 0.08, 0.12])
    got = expected_fovea_sigmoid(nus, np.full(nus.shape, std ** 2), params.eta, params.l_d,
                                 _erf, np.sqrt, np.exp, np.log)
    ref = np.array([exact_sigmoid_expectation(nu, std, params.eta, params.l_d) for nu in nus])
    assert np.all(np.abs(got / ref - 1) <= BOUND[std]), np.abs(got / ref - 1)


def _erf(x):
    return np.asarray(ca.erf(ca.DM(np.ravel(x)))).reshape(np.shape(x))


@pytest.mark.parametrize("distance", [0.0, 0.02, 0.035, 0.05, 0.1])
def test_closed_form_agrees_with_the_reference_quadrature_where_that_is_converged(params, distance):
    """Against the reference 8 x 8 Gauss-Hermite rule at std 0.002 and 0.004, where the rule is
    within 0.25% of the exact integral: within the closed form's bound plus that."""
    for std, bound in ((0.002, 0.01 + 0.0025), (0.004, 0.02 + 0.0025)):
        s = state_with(OBSTACLE, (distance, 0.0))
        got = expected(params, s, std)[OBSTACLE]
        ref = expected(params, s, std, quadrature_element_observation_variances)[OBSTACLE]
        assert abs(got / ref - 1) <= bound, (std, got, ref)


def test_expected_noise_of_a_hand_with_proprioception_against_monte_carlo(params):
    """A hand (std 0.002, its belief's scale: the prior's 0.003 shrinks under proprioception)
    near the fovea's edge: the fusion of the expected vision against E[fusion] sampled."""
    for offset in ((0.03, 0.01), (0.0, 0.005)):
        s = state_with(HAND, offset)
        got = expected(params, s, 0.002)[HAND]
        mc, se = monte_carlo(params, s, HAND, 0.002)
        assert abs(got - mc) <= HAND_BOUND * mc + 4 * se, (offset, got, mc, se)


def test_expected_noise_differs_from_the_mean_where_the_belief_straddles_the_fovea_edge(params):
    """Inside the edge by 0.01 with std 0.015: W(mean) is foveal, the expectation several times
    larger (the 40x contrast of eq. 6 averaged); far in the periphery the two agree; with a
    vanishing variance the expectation is W(mean) up to the closed form's sigmoid fit."""
    s = state_with(OBSTACLE, (0.025, 0.0))
    assert expected(params, s, 0.015)[OBSTACLE] > 3 * at_mean(params, s)[OBSTACLE]
    far = state_with(OBSTACLE, (0.3, 0.0))
    assert expected(params, far, 0.015)[OBSTACLE] == pytest.approx(at_mean(params, far)[OBSTACLE], rel=1e-3)
    # at a vanishing variance the closed form is eq. 6 at the mean up to its normal-CDF mixture's
    # 0.81% (obstacles and target; the hands' fusion shrinks the difference)
    assert np.allclose(expected(params, s, 1e-9), at_mean(params, s), rtol=0.0081, atol=0)


def test_mean_setting_is_w_at_the_mean_and_the_numpy_reference_agrees(params):
    from eyehand_casadi.problem import build_problem
    from eyehand_casadi.pipeline.settings import scene
    from eyehand_casadi.simulation.reference import NumpyTrialModel

    s = state_with(OBSTACLE, (0.03, 0.01))
    var = np.repeat(np.linspace(1e-6, 1e-3, 7), 2)  # isotropic per element
    S, V = ca.SX.sym("s", layout.NX_MEAN), ca.SX.sym("v", layout.N_UNCERTAIN)
    W = {mode: np.asarray(ca.Function("W", [S, V], [belief_observation_variances(
        S, V, dataclasses.replace(params, observation_noise=mode))])(s, var)).ravel() for mode in ("mean", "expected")}
    assert np.allclose(W["mean"], np.repeat(at_mean(params, s), 2) / params.tau, rtol=1e-13)
    problem = build_problem(params, scene(load_config(None)), 10)
    model = NumpyTrialModel(problem)
    numpy_w = model.observation_variances(s[None], var[None])[0]
    assert np.allclose(numpy_w, W["expected"], rtol=1e-12)
    assert not np.allclose(W["mean"], W["expected"], rtol=1e-2)
