"""Belief costs (paper, section 3.3, eq. 9, with eq. 1: the expectation under the belief).

Scaling in tau (so that N = 150 and N = 300 give nearly the same plan, docs/model.md):
- action cost a^T M a / tau per step: the displacement a is velocity times tau, so the sum is
  the integral of velocity^T M velocity dt;
- obstacle cost tau * w_obs * E[delta] per step: the integral of the expected density over time;
- terminal cost w_T sum_i E|s_hi - s_T|^2, once.
"""
from __future__ import annotations

import math

import casadi as ca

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


def obstacle_cost(s, P, a, rep: BeliefRepresentation, p: ModelParameters):
    """tau * w_obs * sum_i sum_j E[delta(s_hi, s_bj)] (eq. 9's second term, in expectation).

    Evaluated at `obstacle_substeps` points along each hand's step (positions s_h + (j/m) a_h,
    weight tau/m each) so that a hand cannot jump over an obstacle between two time steps
    unseen (tunnelling, docs/model.md).  The belief covariance is the one at the start of the step.
    """
    m = max(1, int(p.obstacle_substeps))
    total = 0
    for hand_elem, hand_idx, a_idx in zip(layout.ELEMENT_OF_HAND, (layout.HAND1, layout.HAND2), (0, 2)):
        for ob_elem, ob_idx in zip(layout.ELEMENT_OF_OBSTACLE, layout.OBSTACLES):
            S_pair = rep.pair_covariance(P, hand_elem, ob_elem)
            for j in range(m):
                hand = s[hand_idx:hand_idx + 2] + (j / m) * a[a_idx:a_idx + 2]
                total = total + expected_collision(hand, s[ob_idx:ob_idx + 2], S_pair, p) / m
    return p.tau * p.obstacle_weight * total


def running_cost(s, P, a, rep: BeliefRepresentation, p: ModelParameters):
    """Eq. 9 (as a cost to minimise) in expectation under the belief (eq. 1)."""
    return action_cost(a, p) + obstacle_cost(s, P, a, rep, p)


def terminal_cost(s, P, rep: BeliefRepresentation, p: ModelParameters):
    """w_T sum_i E|s_hi - s_T|^2 = w_T sum_i (|m_hi - m_T|^2 + tr Cov(s_hi - s_T)).

    Uncertainty about the hands and the target at the end is itself costly.
    """
    total = 0
    target = s[layout.TARGET:layout.TARGET + 2]
    for hand_elem, hand_idx in zip(layout.ELEMENT_OF_HAND, (layout.HAND1, layout.HAND2)):
        d = s[hand_idx:hand_idx + 2] - target
        S = rep.pair_covariance(P, hand_elem, layout.ELEMENT_OF_TARGET)
        total = total + ca.dot(d, d) + ca.trace(S)
    return p.target_weight * total
