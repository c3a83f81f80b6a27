"""State-dependent observation noise (paper, section 3.2, eq. 6-8)."""
from __future__ import annotations

import casadi as ca
import numpy as np

from . import layout
from .dynamics import smooth_norm
from .parameters import ModelParameters


def sigmoid(x):
    """0.5 + x / (2 sqrt(x^2 + 1)): the algebraic sigmoid of eq. 6 and eq. 7, from 0 to 1."""
    return 0.5 + x / (2 * ca.sqrt(x**2 + 1))


def foveation_variance(element_xy, gaze_xy, p: ModelParameters):
    """Eq. 6: g = sigma_o (0.5 + d~ / (2 sqrt(d~^2 + 1))), d~ = (|s_* - s_e| - eta) / l_d.

    Low inside the fovea (radius eta), sigma_o in the periphery.  |.| is smoothed by distance_eps.
    """
    d = smooth_norm(element_xy - gaze_xy, p.distance_eps)
    return p.sigma_o * sigmoid((d - p.eta) / p.l_d)


def saccadic_delay_variance(k, p: ModelParameters):
    """Eq. 7: kd = amplitude (0.5 + t~ / (2 sqrt(t~^2 + 1))), t~ = (mu - k) / l_k.

    The paper's amplitude (1000) blinds the eye for the whole trial because the sigmoid's tail
    decays algebraically (docs/model.md), so the amplitude is a parameter on the scale of sigma_o.
    """
    return p.delay_amplitude * sigmoid((p.mu - k) / p.l_k)


def _element_vision(name: str, kd, g, p: ModelParameters):
    """Eq. 8 for one element: vision kd + g, fused with proprioception for the hands."""
    vision = kd + g
    if name.startswith("hand") and p.proprioceptive_cap == "fusion":
        vision = 1 / (1 / p.sigma_p + 1 / vision)
    return vision


def element_observation_variances(s, p: ModelParameters):
    """Observation noise density (variance x second) of each of the 7 uncertain elements.

    Eq. 8: vision = kd(k) + g(d), isotropic per element.  For the hands, vision is combined with
    proprioception: "fusion" is the Bayes-optimal combination of two independent channels,
    1 / (1/sigma_p + 1/vision), a smooth cap by sigma_p (the text's "capping"; the printed max
    contradicts it, docs/model.md).  d is the distance to the gaze s_e (eq. 8's s_h is a typo).
    """
    gaze = s[layout.GAZE:layout.GAZE + 2]
    kd = saccadic_delay_variance(s[layout.K], p)
    out = []
    for name, i in zip(layout.UNCERTAIN_ELEMENTS, layout.UNCERTAIN_STATE_INDEX):
        out.append(_element_vision(name, kd, foveation_variance(s[i:i + 2], gaze, p), p))
    return ca.vertcat(*out)


def _per_coordinate(v, p: ModelParameters):
    """The 7 element densities as the 14 per-step coordinate variances (density / tau)."""
    return ca.vertcat(*[v[i] for i in range(layout.N_ELEMENTS) for _ in range(2)]) / p.tau


def observation_variances(s, p: ModelParameters):
    """Per-step observation variance of the 14 uncertain coordinates (diagonal of W): density / tau."""
    return _per_coordinate(element_observation_variances(s, p), p)


# ------------------------------------------------------------------------------------------------
# E_b[W]: the observation noise averaged over the belief (model.observation_noise: expected)
# ------------------------------------------------------------------------------------------------
QUADRATURE_NODES = 8  # Gauss-Hermite nodes per dimension (docs/results/closed-loop.md: the accuracy table)


def quadrature_rule(n: int = QUADRATURE_NODES) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 2-D Gauss-Hermite product rule for u ~ N(0, I_2), folded by the symmetry u2 -> -u2:
    (u1 (m,), u2 (m,) >= 0, weights (m,) summing to 1), m = n * n / 2 (n even)."""
    if n % 2:
        raise ValueError(f"quadrature nodes: expected an even number, got {n}")
    x, w = np.polynomial.hermite_e.hermegauss(n)
    w = w / w.sum()
    pos = x > 0
    u1, u2 = np.meshgrid(x, x[pos], indexing="ij")
    weights = np.outer(w, 2 * w[pos])
    return u1.ravel(), u2.ravel(), weights.ravel()


def expected_element_observation_variances(s, variances14, p: ModelParameters, n: int = QUADRATURE_NODES):
    """E_b[v_*]: eq. 8's density of each element averaged over the belief's N(mean, sigma^2 I) of
    its position (gaze and k are known), by a 2-D Gauss-Hermite rule.

    Why: with z = x + e, e ~ N(0, W(x)), the observation noise's covariance given the belief is
    E_b[W(x)], not W(mean); the linear-MMSE update (the EKF's form) uses it, and the filter is
    then consistent where W changes 40x across the fovea's edge, which an element whose position
    is uncertain by 6 l_d straddles (issue 21).  In the frame of nu = mean - gaze, with u ~ N(0, I),
    d^2 = (|nu| + sigma u1)^2 + (sigma u2)^2 (+ distance_eps^2), even in u2 (the folded rule).
    sigma^2 is the mean of the element's x and y variances: exact for an isotropic element, which
    every belief here keeps (F, Q, W and the prior are isotropic per element).  At sigma = 0 the
    value is W(mean) exactly.  Largest relative error of the 8 x 8 rule (32 evaluations after the
    fold) against an adaptive quadrature of the Rice integral over |nu| in [0, 0.12]: 0.15% at
    sigma 0.002 (a hand), 1% at 0.006 (a fixated obstacle), 6% at 0.015, 10% at the prior's 0.03,
    where the fovea's edge (width l_d) is far narrower than the belief; 12 x 12 is no better there
    (10%) at 2.25x the cost."""
    u1, u2, wts = quadrature_rule(n)
    gaze = s[layout.GAZE:layout.GAZE + 2]
    kd = saccadic_delay_variance(s[layout.K], p)
    out = []
    for e, (name, i) in enumerate(zip(layout.UNCERTAIN_ELEMENTS, layout.UNCERTAIN_STATE_INDEX)):
        nu = smooth_norm(s[i:i + 2] - gaze, p.distance_eps)
        sigma = ca.sqrt(0.5 * (variances14[2 * e] + variances14[2 * e + 1]))
        total = 0
        for a, b, w in zip(u1, u2, wts):
            d = ca.sqrt((nu + sigma * a) ** 2 + (sigma * b) ** 2)
            total = total + w * _element_vision(name, kd, p.sigma_o * sigmoid((d - p.eta) / p.l_d), p)
        out.append(total)
    return ca.vertcat(*out)


def belief_observation_variances(s, variances14, p: ModelParameters):
    """W of the belief update (eq. 4): at the mean (the paper's, observation_noise "mean") or its
    expectation under the belief (observation_noise "expected"); the 14 per-step variances."""
    if p.observation_noise == "expected":
        return _per_coordinate(expected_element_observation_variances(s, variances14, p), p)
    return observation_variances(s, p)
