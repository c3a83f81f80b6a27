"""E_b[W] (model.observation_noise: expected, issue 21): the belief-averaged observation noise of
eq. 6-8 against an independent Monte Carlo of the same expectation at foveal, edge and peripheral
distances, its limits, and the two paths (CasADi, numpy) that use it agreeing."""
from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from eyehand_casadi.config import load_config
from eyehand_casadi.pipeline.settings import model_parameters
from eyehand_casadi.model import layout
from eyehand_casadi.model.observation import (belief_observation_variances, element_observation_variances,
                                              expected_element_observation_variances)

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


def expected(params, s, std):
    S, V = ca.SX.sym("s", layout.NX_MEAN), ca.SX.sym("v", layout.N_UNCERTAIN)
    fun = ca.Function("E", [S, V], [expected_element_observation_variances(S, V, params)])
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


# The rule's accuracy (8 x 8 Gauss-Hermite, folded) against an adaptive quadrature of the Rice
# integral, measured before this test was written: <= 1% for std <= 0.006 and <= 10% at the
# prior's 0.03, where the fovea's edge (width l_d = 0.005) is much narrower than the belief.
@pytest.mark.parametrize("distance", [0.005, 0.035, 0.045, 0.1], ids=["foveal", "edge", "outside_edge", "peripheral"])
@pytest.mark.parametrize("std, tol", [(0.002, 0.012), (0.006, 0.012), (0.03, 0.12)])
def test_expected_noise_against_monte_carlo(params, distance, std, tol):
    s = state_with(OBSTACLE, (distance, 0.0))
    got = expected(params, s, std)[OBSTACLE]
    mc, se = monte_carlo(params, s, OBSTACLE, std)
    assert abs(got - mc) <= tol * mc + 4 * se, (got, mc, se)


def test_expected_noise_of_a_hand_with_proprioception_against_monte_carlo(params):
    s = state_with(HAND, (0.03, 0.01))
    got = expected(params, s, 0.006)[HAND]
    mc, se = monte_carlo(params, s, HAND, 0.006)
    assert abs(got - mc) <= 0.012 * mc + 4 * se, (got, mc, se)


def test_expected_noise_differs_from_the_mean_where_the_belief_straddles_the_fovea_edge(params):
    """Inside the edge by 0.01 with std 0.015: W(mean) is foveal, the expectation several times
    larger (the 40x contrast of eq. 6 averaged); far in the periphery the two agree; with a
    vanishing variance the expectation is W(mean) (the quadrature's nodes collapse on the mean)."""
    s = state_with(OBSTACLE, (0.025, 0.0))
    assert expected(params, s, 0.015)[OBSTACLE] > 3 * at_mean(params, s)[OBSTACLE]
    far = state_with(OBSTACLE, (0.3, 0.0))
    assert expected(params, far, 0.015)[OBSTACLE] == pytest.approx(at_mean(params, far)[OBSTACLE], rel=1e-3)
    assert np.allclose(expected(params, s, 1e-9), at_mean(params, s), rtol=1e-9, atol=0)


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
