"""State-dependent observation noise (paper, section 3.2, eq. 6-8)."""
from __future__ import annotations

import casadi as ca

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
        vision = kd + foveation_variance(s[i:i + 2], gaze, p)
        if name.startswith("hand") and p.proprioceptive_cap == "fusion":
            vision = 1 / (1 / p.sigma_p + 1 / vision)
        out.append(vision)
    return ca.vertcat(*out)


def observation_variances(s, p: ModelParameters):
    """Per-step observation variance of the 14 uncertain coordinates (diagonal of W): density / tau."""
    v = element_observation_variances(s, p)
    return ca.vertcat(*[v[i] for i in range(layout.N_ELEMENTS) for _ in range(2)]) / p.tau
