"""Mean dynamics and process noise of the 17-dimensional state (paper, section 3.1)."""
from __future__ import annotations

import casadi as ca
import numpy as np

from . import layout
from .parameters import ModelParameters


def smooth_norm(v, eps: float):
    """sqrt(v.v + eps^2): a norm with a continuous Hessian at 0 (a second-order solver needs one)."""
    return ca.sqrt(ca.dot(v, v) + eps**2)


def gaze_speed_measure(a_e, p: ModelParameters):
    """|a_e| as eq. 5 uses it.

    "paper": sqrt(a.a + eps^2).  At rest it equals eps, so k settles at tau (1 + alpha eps)/(alpha eps)
    instead of growing (docs/model.md), which forces eps <= 1e-5 and a curvature of ~1e8 at a fixation.
    "shifted": the same minus eps, exactly 0 at rest, so k grows by tau per step of a still eye for
    any eps; a larger eps then keeps the curvature moderate.
    """
    n = smooth_norm(a_e, p.norm_eps)
    if p.latency_norm == "shifted":
        return n - p.norm_eps
    return n


def latency_step(k, a_e, p: ModelParameters):
    """The time since the last saccade after one step.

    "paper" (eq. 5): k' = tau + k / (1 + alpha_k |a_e|), |a_e| smoothed (see gaze_speed_measure).
    Its reset is per step, so the same eye speed resets k differently at another tau.
    "gaussian": the continuous-time reading dk/dt = 1 - r(v) k, with a decay rate that grows with
    the square of the eye speed v = |a_e| / tau, r(v) = latency_rate (v / latency_speed)^2, stepped
    as k' = tau + k exp(-r(v) tau) = tau + k exp(-latency_rate |a_e|^2 / (latency_speed^2 tau)).
    k integrates linearly while the eye is still and drops to ~0 during a saccade, as eq. 5 says,
    but smoothly without an eps and with a bounded curvature in the eye's step (eq. 5's
    alpha_k k / eps ~ 1e8 is what keeps second-order solvers heavily regularised, docs/model.md).
    Because r is a rate, a movement of a given speed and duration decays k by the same factor
    exp(-r T) whatever tau is, so plans converge as tau -> 0; with latency_rate = 1 / tau it is
    the per-step factor exp(-(v / latency_speed)^2) of earlier versions.
    """
    if p.latency_model == "gaussian":
        exponent = p.latency_rate * ca.dot(a_e, a_e) / (p.latency_speed**2 * p.tau)
        return p.tau + k * ca.exp(-exponent)
    return p.tau + k / (1 + p.alpha_k * gaze_speed_measure(a_e, p))


def mean_step(s, a, p: ModelParameters):
    """Eq. 2 and eq. 5: hands and gaze move by their displacement, the scene stays, and the
    latency k follows `latency_step`."""
    k_next = latency_step(s[layout.K], a[4:6], p)
    return ca.vertcat(s[0:6] + a, k_next, s[layout.TARGET:])


def process_noise_variances(p: ModelParameters) -> np.ndarray:
    """Per-step process-noise variance of the 14 uncertain coordinates (diagonal of Q).

    sigma^2 tau per coordinate: sigma_h on the hands, sigma_c on target and obstacles (the paper's
    sigma * xi per step, with sigma read as a rate per sqrt(second) so that Q scales with tau).
    """
    q = [p.sigma_h**2] * 4 + [p.sigma_c**2] * 10
    return np.asarray(q) * p.tau


def process_noise_covariance(p: ModelParameters) -> np.ndarray:
    """Q as a 14 x 14 matrix: the independent variances plus the shared offsets' random walks
    (sigma_gate, sigma_scene; variance sigma^2 tau per step, as above)."""
    return np.diag(process_noise_variances(p)) + layout.shared_offset_covariance(
        p.sigma_gate**2 * p.tau, p.sigma_scene**2 * p.tau)
