"""Belief costs (paper, section 3.3, eq. 9, with eq. 1: the expectation under the belief).

Scaling in tau (so that N = 150 and N = 300 give nearly the same plan, docs/model.md):
- action cost a^T M a / tau per step: the displacement a is velocity times tau, so the sum is
  the integral of velocity^T M velocity dt;
- obstacle cost tau * w_obs * E[delta] per step: the integral of the expected density over time;
- gate cost w_gate P(the hand crosses its gate's line outside the obstacles), once per
  crossing (a probability, so it does not scale with tau);
- terminal cost w_T sum_i E|s_hi - s_T|^2, once.

Certainty equivalence (`certainty_equivalent=True`, the baseline of the closed-loop experiment,
paper section 1): the same costs as if the belief means were the truth, i.e. every covariance of
the belief replaced by 0.  Only the obstacle's size (`obstacle_variance`) stays in the obstacle and
gate terms; the terminal cost is the squared distance of the means.  Nothing in the cost then
depends on the covariance, so the eye has no reason to move.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from . import layout
from .belief import BeliefRepresentation
from .parameters import ModelParameters


def action_cost(a, p: ModelParameters):
    """a^T M a / tau, M = action_weight * diag(1, 1, 1, 1, 0.01, 0.01) (eq. 9)."""
    return ca.dot(ca.DM(p.action_weights()), a * a) / p.tau


def gaussian_density_2d(d, S):
    """N(d; 0, S) for a 2-vector d and a 2 x 2 covariance S, evaluated in log space.

    exp(-0.5 d^T S^-1 d - log(2 pi) - 0.5 log det S): the exponent and the normaliser are formed
    separately so that neither the density nor its derivatives overflow or underflow early when
    S is small (a certain hand next to a certain obstacle).
    """
    det = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
    quad = (S[1, 1] * d[0] ** 2 - (S[0, 1] + S[1, 0]) * d[0] * d[1] + S[0, 0] * d[1] ** 2) / det
    return ca.exp(-0.5 * quad - math.log(2 * math.pi) - 0.5 * ca.log(det))


def expected_collision(hand_xy, obstacle_xy, S_pair, p: ModelParameters):
    """E[delta(s_h - s_b)] under the belief: the density of N(m_h - m_b; 0, Sigma_h + Sigma_b).

    A fixed obstacle-size variance is added so that the density stays bounded when both the hand
    and the obstacle are certain (docs/model.md).
    """
    S = S_pair + p.obstacle_variance * ca.DM.eye(2)
    return gaussian_density_2d(hand_xy - obstacle_xy, S)


def pair_covariance(P, i: int, j: int, rep: BeliefRepresentation, certainty_equivalent: bool = False):
    """Cov(s_i - s_j) of uncertain elements i, j under the belief; 0 under certainty equivalence."""
    return ca.DM.zeros(2, 2) if certainty_equivalent else rep.pair_covariance(P, i, j)


def obstacle_cost(s, P, a, rep: BeliefRepresentation, p: ModelParameters, certainty_equivalent: bool = False):
    """tau * w_obs * sum_i sum_j E[delta(s_hi, s_bj)] (eq. 9's second term, in expectation).

    Evaluated at `obstacle_substeps` points along each hand's step (positions s_h + (j/m) a_h,
    weight tau/m each) so that a hand cannot jump over an obstacle between two time steps
    unseen (tunnelling, docs/model.md).  The belief covariance is the one at the start of the step.
    """
    m = max(1, int(p.obstacle_substeps))
    total = 0
    for hand_elem, hand_idx, a_idx in zip(layout.ELEMENT_OF_HAND, (layout.HAND1, layout.HAND2), (0, 2)):
        for ob_elem, ob_idx in zip(layout.ELEMENT_OF_OBSTACLE, layout.OBSTACLES):
            S_pair = pair_covariance(P, hand_elem, ob_elem, rep, certainty_equivalent)
            for j in range(m):
                hand = s[hand_idx:hand_idx + 2] + (j / m) * a[a_idx:a_idx + 2]
                total = total + expected_collision(hand, s[ob_idx:ob_idx + 2], S_pair, p) / m
    return p.tau * p.obstacle_weight * total


def normal_cdf(x):
    """Phi(x) = P(Z <= x) for a standard normal Z.  CasADi has erf but no erfc, so a far lower
    tail is 0 to within 1e-16 (absolute), which is all a cost term needs; its derivative, the
    Gaussian density, is exact."""
    return 0.5 * (1 + ca.erf(x / math.sqrt(2.0)))


_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(10)
_GL_T, _GL_W = 0.5 * (_GL_NODES + 1), 0.5 * _GL_WEIGHTS  # Gauss-Legendre on [0, 1]


def bivariate_normal_orthant(h, k, rho):
    """P(X >= -h, Y >= -k) = Phi_2(h, k; rho) for standard normals X, Y of correlation rho.

    Drezner and Wesolowsky (1990): Phi_2 = Phi(h) Phi(k) + (1 / 2 pi) int_0^asin(rho)
    exp(-(h^2 + k^2 - 2 h k sin t) / (2 cos^2 t)) dt, the integrand smooth for |rho| < 1, by a
    10-node Gauss-Legendre rule (error < 1e-9 for |rho| <= 0.9, checked against an independent
    integral in tests/test_gate_cost.py)."""
    top = ca.asin(rho)
    integral = 0
    for t, w in zip(_GL_T, _GL_W):
        sin_t = ca.sin(top * t)
        integral = integral + w * ca.exp(-(h * h + k * k - 2 * h * k * sin_t) / (2 * (1 - sin_t * sin_t)))
    return normal_cdf(h) * normal_cdf(k) + top * integral / (2 * math.pi)


def _orthant_derivative_function() -> ca.Function:
    """(h, k, rho) -> (gradient, Hessian) of Phi_2(h, k; rho) in closed form: dPhi_2/dh =
    phi(h) Phi((k - rho h) / r), dPhi_2/dk = phi(k) Phi((h - rho k) / r), r = sqrt(1 - rho^2), and
    dPhi_2/drho = phi_2(h, k; rho), the bivariate density (Plackett's identity); the Hessian is
    CasADi's derivative of that gradient in three variables."""
    z = ca.SX.sym("z", 3)
    h, k, rho = z[0], z[1], z[2]
    r2 = 1 - rho * rho
    r = ca.sqrt(r2)
    phi = lambda x: ca.exp(-0.5 * x * x) / math.sqrt(2 * math.pi)  # noqa: E731
    grad = ca.vertcat(phi(h) * normal_cdf((k - rho * h) / r), phi(k) * normal_cdf((h - rho * k) / r),
                      ca.exp(-(h * h - 2 * rho * h * k + k * k) / (2 * r2)) / (2 * math.pi * r))
    return ca.Function("orthant_derivatives", [z], [grad, ca.jacobian(grad, z)])


_ORTHANT_DERIVATIVES = _orthant_derivative_function()


def bivariate_normal_orthant_local(h, k, rho, h0, k0, rho0):
    """The second-order Taylor polynomial of Phi_2 (`bivariate_normal_orthant`) in (h, k, rho)
    about (h0, k0, rho0): the value there by the quadrature, the gradient and Hessian in closed
    form (`_orthant_derivative_function`).

    Why: differentiated twice in the problem's 30 variables, the quadrature's ten nodes made the
    gate cost ~3/4 of every DDP linearisation (the linearize kernel 2.06 ms against 0.75 ms without
    the quadrature at N 150).  With (h0, k0, rho0) computed from a second copy of the variables
    that is set equal to the first after differentiation, this polynomial has the orthant's value
    and first two derivatives there, and the quadrature is not differentiated at all."""
    d = ca.vertcat(h - h0, k - k0, rho - rho0)
    grad, hess = _ORTHANT_DERIVATIVES(ca.vertcat(h0, k0, rho0))
    return bivariate_normal_orthant(h0, k0, rho0) + ca.dot(grad, d) + 0.5 * ca.mtimes([d.T, hess, d])


def _gate_cross_covariance(P, hand: int, first: int, second: int, rep: BeliefRepresentation,
                           certainty_equivalent: bool):
    """The 2 x 2 blocks (Sigma_hh, Sigma_h2 + Sigma_1h - Sigma_12) whose projections give
    Cov(e.(h - b1), e.(b2 - h)) = e^T (Sigma_h2 + Sigma_1h - Sigma_12 - Sigma_hh) e."""
    if certainty_equivalent:
        return ca.DM.zeros(2, 2), ca.DM.zeros(2, 2)
    S = rep.covariance(P)
    block = lambda i, j: S[2 * i:2 * i + 2, 2 * j:2 * j + 2]  # noqa: E731
    return block(hand, hand), block(hand, second) + block(first, hand) - block(first, second)


def _gate_pieces(s, P, a, rep: BeliefRepresentation, p: ModelParameters, certainty_equivalent: bool):
    """Per gate and substep of `gate_cost`: (crossing mass, h, k, rho), the orthant's arguments
    h = X / s_1, k = Y / s_2 and its correlation rho."""
    m = max(1, int(p.obstacle_substeps))
    element_of = dict(zip(layout.OBSTACLES, layout.ELEMENT_OF_OBSTACLE))
    pieces = []
    for hand_elem, a_idx, (_, hand_idx, (ia, ib)) in zip(layout.ELEMENT_OF_HAND, (0, 2), layout.GATES):
        ea, eb = element_of[ia], element_of[ib]
        b1, b2 = s[ia:ia + 2], s[ib:ib + 2]
        gap = b2 - b1
        e = gap / ca.sqrt(ca.dot(gap, gap))
        n = ca.vertcat(-e[1], e[0])
        centre = 0.5 * (b1 + b2)
        target = s[layout.TARGET:layout.TARGET + 2]
        n = n * ca.sign(ca.dot(n, target - centre))  # towards the target (constant along a plan)
        S1 = pair_covariance(P, hand_elem, ea, rep, certainty_equivalent)
        S2 = pair_covariance(P, hand_elem, eb, rep, certainty_equivalent)
        s1 = ca.sqrt(ca.mtimes([e.T, S1, e]) + p.obstacle_variance)
        s2 = ca.sqrt(ca.mtimes([e.T, S2, e]) + p.obstacle_variance)
        sn = ca.sqrt(0.5 * (ca.mtimes([n.T, S1, n]) + ca.mtimes([n.T, S2, n])) + p.obstacle_variance)
        S_hh, S_cross = _gate_cross_covariance(P, hand_elem, ea, eb, rep, certainty_equivalent)
        rho = ca.mtimes([e.T, S_cross - S_hh, e]) / (s1 * s2)
        h0 = s[hand_idx:hand_idx + 2]
        step = a[a_idx:a_idx + 2]
        for j in range(m):
            start, end = h0 + (j / m) * step, h0 + ((j + 1) / m) * step
            mass = normal_cdf(ca.dot(n, end - centre) / sn) - normal_cdf(ca.dot(n, start - centre) / sn)
            mid = 0.5 * (start + end)
            x1, x2 = ca.dot(e, mid - b1), ca.dot(e, b2 - mid)
            if p.gate_margin:  # the free gap between the squares (cost.gate_margin); 0: the centres, the code unchanged
                x1, x2 = x1 - p.gate_margin, x2 - p.gate_margin
            pieces.append((mass, x1 / s1, x2 / s2, rho))
    return pieces


def gate_cost(s, P, a, rep: BeliefRepresentation, p: ModelParameters, certainty_equivalent: bool = False,
              around=None):
    """w_gate * E[hand crosses its gate's line in this step outside the gate] (a model extension).

    The instruction of the experiment (section 5: "passing in between a pair of obstacles") as a
    belief cost.  For the gate with obstacle means b1, b2, let e = (b2 - b1) / |b2 - b1| run along
    the gate and n be the normal towards the target.  Along a hand's step, split into
    `obstacle_substeps` pieces from h0 to h1:

        crossing mass  c = Phi(n.(h1 - c) / s_n) - Phi(n.(h0 - c) / s_n),  c = (b1 + b2) / 2,
        outside        P_out = 1 - P(X >= 0, Y >= 0),  X = e.(h - b1),  Y = e.(b2 - h),  h = (h0 + h1) / 2,
        cost           w_gate * sum over pieces of c * P_out,

    with s_j^2 = e^T Cov(s_h - s_bj) e + obstacle_variance (the hand-obstacle uncertainty along the
    gate, from the belief, plus the obstacle's size as a variance, which keeps the cost smooth when
    both are certain) and, across the gate, the two obstacles' covariances averaged:
    s_n^2 = (n^T Cov(s_h - s_b1) n + n^T Cov(s_h - s_b2) n) / 2 + obstacle_variance.  The crossing masses of a path telescope: they sum to P(the hand ends beyond the
    line) - P(it starts beyond), i.e. 1 for a hand that moves from below the gate to above it, so
    the total is w_gate times the probability, under the belief, that the crossing happens outside
    the segment between the two obstacles: 0 for a hand passing between two well-seen obstacles,
    0.46 for one aimed between two unseen obstacles of the default prior, 1 for a hand going
    around.  With `gate_margin` m > 0 the segment is the one between b1 + m e and b2 - m e (m =
    scene.obstacle_size: the free gap between the squares that the trials' outcomes judge), i.e. X
    and Y are e.(h - b1) - m and e.(b2 - h) - m.  X and Y are jointly normal under the belief (variances s_1^2, s_2^2, covariance
    e^T (Sigma_h2 + Sigma_1h - Sigma_12 - Sigma_hh) e, -e^T Sigma_hh e for the compact beliefs), so
    P(X >= 0, Y >= 0) is a bivariate normal orthant (`bivariate_normal_orthant`): each outcome is
    counted once.  (The sum Phi(-X/s_1) + Phi(-Y/s_2) of earlier versions counted an inverted gate,
    b2 left of b1 beyond the hand, twice: 0.529 for that unseen gate.)  The cost is an event cost, not a rate: it does not scale with tau.

    `around` = (s_bar, P_bar, a_bar): the same cost with each orthant replaced by its second-order
    Taylor polynomial in (h, k, rho) about its value at the bar point (`bivariate_normal_orthant_local`):
    equal to the cost, with equal first and second derivatives in (s, P, a), where the bar point is
    the point itself.  The derivatives the solvers use come from it (`running_cost`).
    """
    pieces = _gate_pieces(s, P, a, rep, p, certainty_equivalent)
    if around is None:
        total = sum(mass * (1 - bivariate_normal_orthant(h, k, rho)) for mass, h, k, rho in pieces)
    else:
        at = _gate_pieces(*around, rep, p, certainty_equivalent)
        total = sum(mass * (1 - bivariate_normal_orthant_local(h, k, rho, h0, k0, rho0))
                    for (mass, h, k, rho), (_, h0, k0, rho0) in zip(pieces, at))
    return p.gate_weight * total


def running_cost(s, P, a, rep: BeliefRepresentation, p: ModelParameters, certainty_equivalent: bool = False,
                 around=None):
    """Eq. 9 (as a cost to minimise) in expectation under the belief (eq. 1), plus the gate cost
    (`gate_cost`, 0 when gate_weight is 0); at the means alone under certainty equivalence.

    `around` = (s_bar, P_bar, a_bar): the local model whose value and first two derivatives at
    the bar point equal the cost's (`gate_cost`); the problem differentiates it (problem.build_problem)."""
    cost = action_cost(a, p) + obstacle_cost(s, P, a, rep, p, certainty_equivalent)
    if p.gate_weight > 0:
        cost = cost + gate_cost(s, P, a, rep, p, certainty_equivalent, around)
    return cost


def terminal_cost(s, P, rep: BeliefRepresentation, p: ModelParameters, certainty_equivalent: bool = False):
    """w_T sum_i E|s_hi - s_T|^2 = w_T sum_i (|m_hi - m_T|^2 + tr Cov(s_hi - s_T)).

    Uncertainty about the hands and the target at the end is itself costly (not so under
    certainty equivalence: the trace is 0).
    """
    total = 0
    target = s[layout.TARGET:layout.TARGET + 2]
    for hand_elem, hand_idx in zip(layout.ELEMENT_OF_HAND, (layout.HAND1, layout.HAND2)):
        d = s[hand_idx:hand_idx + 2] - target
        S = pair_covariance(P, hand_elem, layout.ELEMENT_OF_TARGET, rep, certainty_equivalent)
        total = total + ca.dot(d, d) + ca.trace(S)
    return p.target_weight * total
