"""State-dependent observation noise (paper, section 3.2, eq. 6-8)."""
from __future__ import annotations

import functools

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
# The algebraic sigmoid of eq. 6 as a mixture of normal CDFs, sigmoid(t) ~ sum_j a_j Phi(t / c_j):
# the sigmoid is the CDF of a Student t with 2 degrees of freedom (scaled), an exact scale mixture of
# normal CDFs; 4 terms fitted once (least squares of log(mixture / sigmoid) on t in [-8, 8], the
# range eq. 6 takes for d >= 0 at eta = 7 l_d): largest relative error 0.81% there.
PROBIT_WEIGHTS = (0.4475875612, 0.3816975919, 0.1363293274, 0.0343855195)
PROBIT_SCALES = (0.5472830679, 1.1084804033, 2.3055026754, 6.5322555239)
QUADRATURE_NODES = 8  # the reference rule's Gauss-Hermite nodes per dimension (tests, scripts/observation_noise_accuracy.py)


def normal_cdf(x, erf):
    """Phi(x) = (1 + erf(x / sqrt 2)) / 2; `erf` is ca.erf (symbolic) or a numpy one."""
    return 0.5 * (1 + erf(x / np.sqrt(2.0)))


def expected_fovea_sigmoid(nu, var, eta: float, l_d: float, erf=ca.erf, sqrt=ca.sqrt, exp=ca.exp, log=ca.log):
    """E[sigmoid((d - eta) / l_d)], d = |x - gaze|, x ~ N(mean, var I_2), nu = |mean - gaze| (eq. 6
    averaged over the belief), in closed form; written once for CasADi and numpy (`erf`, `sqrt`,
    `exp`, `log`).

    (d / sigma)^2 is non-central chi-square with 2 degrees of freedom and non-centrality nu^2 / var:
    Sankaran's transform Y = (d^2 / D)^h, D = E d^2 = nu^2 + 2 var, is nearly normal, N(mu_Y, s_Y^2),
    with h, mu_Y, s_Y in closed form (written here in var and nu so that var -> 0 is finite).  With the
    sigmoid a mixture of Phi(t / c_j), each term is P(d > eta + c_j l_d Z), Z ~ N(0, 1): Y(r) is
    linearised at r*_j, between eta (exact as var / (c_j l_d)^2 -> infinity, the fovea's edge
    sharper than the belief) and the mean distance sqrt(nu^2 + var) (exact as var -> 0, where
    it is eq. 6 at the mean up to the mixture's 0.81%), weighted by var and (c_j l_d)^2:
        E ~ sum_j a_j Phi((mu_Y - Y(r*) - Y'(r*) (eta - r*)) / sqrt(s_Y^2 + Y'(r*)^2 (c_j l_d)^2)).
    Why not quadrature: the fovea's edge (l_d = 0.005) is up to 6x narrower than the belief (std
    0.03), where a Gauss-Hermite rule converges slowly (8 x 8 nodes, 32 evaluations: 10% off) and
    its generated second derivatives cost 15x W(mean)'s DDP iteration; this form is 4 erfs, 1.84x
    W(mean)'s iteration in CPU time at N 150 with its derivatives through its local model
    (`expected_fovea_sigmoid_local`; docs/model.md).
    Largest relative error against the exact (Rice) integral (a fine trapezoid), |nu| in
    [0, 0.12] (scripts/observation_noise_accuracy.py): 0.4% at std 0.001, 1.9% at 0.004, 2.8% at
    0.006, 4.6% at 0.01 (the worst, the element near the gaze), 3.6% at 0.015, 0.8% at 0.03; the
    error is an underestimate, largest at the fovea's centre."""
    D = nu * nu + 2 * var
    B = 2 * (nu * nu + var)
    h = 1 - 2 * D * (3 * nu * nu + 2 * var) / (3 * B * B)
    p = B * var / (D * D)
    m = (h - 1) * (1 - 3 * h)
    mu_Y = 1 + h * p * (h - 1 - 0.5 * (2 - h) * m * p)
    var_Y = 2 * h * h * p * (1 + 0.5 * m * p)
    mean_distance = sqrt(nu * nu + var)
    log_D = log(D)
    total = 0
    for a, c in zip(PROBIT_WEIGHTS, PROBIT_SCALES):
        w = (c * l_d) ** 2
        r = (eta * var + mean_distance * w) / (var + w)
        log_r = log(r)
        # Y = (r^2 / D)^h and its slope 2 h Y / r as exponentials of logs: pow's generated second
        # derivatives take more transcendental calls (the DDP iteration's cost, docs/model.md)
        Y = exp(h * (2 * log_r - log_D))
        slope = 2 * h * exp(h * (2 * log_r - log_D) - log_r)
        total = total + a * normal_cdf((mu_Y - Y - slope * (eta - r)) / sqrt(var_Y + slope * slope * w), erf)
    return total


@functools.lru_cache(maxsize=None)
def _expected_fovea_sigmoid_derivatives(eta: float, l_d: float) -> ca.Function:
    """(nu, var) -> (value, gradient (2), Hessian (2 x 2)) of `expected_fovea_sigmoid`, by
    CasADi's AD in its two scalar arguments (one function per (eta, l_d), built once)."""
    z = ca.SX.sym("z", 2)
    value = expected_fovea_sigmoid(z[0], z[1], eta, l_d)
    hess, grad = ca.hessian(value, z)
    return ca.Function("expected_fovea_sigmoid_derivatives", [z], [value, grad, hess])


def expected_fovea_sigmoid_local(nu, var, nu_bar, var_bar, eta: float, l_d: float):
    """The second-order Taylor polynomial of `expected_fovea_sigmoid` in (nu, var) about
    (nu_bar, var_bar): its value, gradient and Hessian there (AD in the two scalars,
    `_expected_fovea_sigmoid_derivatives`) as the coefficients.

    Why: AD of the belief dynamics f through the closed form's erfs, exps and logs, with every
    node depending on an element's position, the gaze and its variance (and, in lam^T f's Hessian,
    on lam), made the DDP linearisation with E_b[W] 2.3x W(mean)'s (issue 21).  With (nu_bar,
    var_bar) computed from a second copy of the state that is set equal to the first after
    differentiation (local_models.dynamics_derivatives), this polynomial has the closed form's
    value and first two derivatives there, and the closed form is differentiated only in its two
    scalars."""
    value, grad, hess = _expected_fovea_sigmoid_derivatives(float(eta), float(l_d))(ca.vertcat(nu_bar, var_bar))
    d = ca.vertcat(nu - nu_bar, var - var_bar)
    return value + ca.dot(grad, d) + 0.5 * ca.mtimes([d.T, hess, d])


def _element_distance_and_variance(s, variances14, e: int, i: int, p: ModelParameters):
    """nu = |mean - gaze| (smoothed) and the isotropic variance of uncertain element e (state index i)."""
    gaze = s[layout.GAZE:layout.GAZE + 2]
    nu = smooth_norm(s[i:i + 2] - gaze, p.distance_eps)
    return nu, 0.5 * (variances14[2 * e] + variances14[2 * e + 1])


def expected_element_observation_variances(s, variances14, p: ModelParameters, around=None):
    """E_b[v_*]: eq. 8's density of each element averaged over the belief's N(mean, sigma^2 I) of
    its position (gaze and k are known): kd + sigma_o E_b[sigmoid] (`expected_fovea_sigmoid`, a
    closed form), the hands' proprioceptive fusion applied to that expected vision.

    Why: with z = x + e, e ~ N(0, W(x)), the observation noise's covariance given the belief is
    E_b[W(x)], not W(mean); the linear-MMSE update (the EKF's form) uses it, and the filter is
    then consistent where W changes 40x across the fovea's edge, which an element whose position
    is uncertain by 6 l_d straddles (issue 21).  sigma^2 is the mean of the element's x and y
    variances: exact for an isotropic element, which every belief here keeps (F, Q, W and the prior
    are isotropic per element).  The fusion 1 / (1/sigma_p + 1/v) is concave in v, so fusing the
    expected vision overstates E[fusion] (Jensen): measured against Monte Carlo, largest relative
    error over the distance 1.9% at a hand's steady std 0.0017, 2.6% at 0.002, 5.7% at the prior's
    0.003 (the first steps), largest just inside the fovea's edge; proprioception (sigma_p, 50x
    below sigma_o) carries the hands wherever it matters, so no rule is spent on it.

    `around` = (s_bar, variances14_bar): the local model, each element's closed form replaced by
    its second-order Taylor polynomial in (nu, var) about their values at the bar point
    (`expected_fovea_sigmoid_local`): equal, with equal first and second derivatives in (s, var),
    where the bar point is the point itself."""
    kd = saccadic_delay_variance(s[layout.K], p)
    out = []
    for e, (name, i) in enumerate(zip(layout.UNCERTAIN_ELEMENTS, layout.UNCERTAIN_STATE_INDEX)):
        nu, var = _element_distance_and_variance(s, variances14, e, i, p)
        if around is None:
            sig = expected_fovea_sigmoid(nu, var, p.eta, p.l_d)
        else:
            sig = expected_fovea_sigmoid_local(nu, var, *_element_distance_and_variance(*around, e, i, p), p.eta, p.l_d)
        out.append(_element_vision(name, kd, p.sigma_o * sig, p))
    return ca.vertcat(*out)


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


def quadrature_element_observation_variances(s, variances14, p: ModelParameters, n: int = QUADRATURE_NODES):
    """The reference E_b[v_*] by a 2-D Gauss-Hermite rule (the rule model.observation_noise:
    expected used before the closed form; kept as the reference its tests and accuracy script
    compare with): in the frame of nu = mean - gaze, u ~ N(0, I),
    d^2 = (|nu| + sigma u1)^2 + (sigma u2)^2, even in u2 (the folded rule), eq. 8 at every node.
    Largest relative error of the 8 x 8 rule (32 evaluations) against the exact integral: 0.15% at
    sigma 0.002, 1% at 0.006, 6% at 0.015, 10% at 0.03."""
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


def belief_observation_variances(s, variances14, p: ModelParameters, around=None):
    """W of the belief update (eq. 4): at the mean (the paper's, observation_noise "mean") or its
    expectation under the belief (observation_noise "expected"); the 14 per-step variances.
    `around` = (s_bar, variances14_bar): E_b[W]'s local model (`expected_element_observation_variances`);
    W(mean) has none (it is cheap to differentiate) and ignores it."""
    if p.observation_noise == "expected":
        return _per_coordinate(expected_element_observation_variances(s, variances14, p, around), p)
    return observation_variances(s, p)
