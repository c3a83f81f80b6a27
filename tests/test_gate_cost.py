"""The gate cost (the task's instruction as a belief cost) and the continuous-time latency."""
import copy
import math

import casadi as ca
import numpy as np
import pytest

from eyehand_casadi.pipeline.settings import model_parameters
from eyehand_casadi.model import layout
from eyehand_casadi.model.belief import make_representation
from eyehand_casadi.model.costs import action_cost, gate_cost, obstacle_cost, running_cost
from eyehand_casadi.model.dynamics import latency_step


def _phi(x):
    return 0.5 * (1 + math.erf(x / math.sqrt(2)))


def _inside_probability(t, vt, beta1, v1, beta2, v2, nodes=4001):
    """P(beta1 <= T <= beta2) for independent T ~ N(t, vt), beta_j ~ N(beta_j, v_j): the hand's
    coordinate along the gate between its two obstacles' (each with its size variance), by
    conditioning on T (given T the two obstacles are independent) and a fine trapezoid rule over
    +-10 sd of T: an integral independent of the cost's bivariate-normal formula."""
    x = t + math.sqrt(vt) * np.linspace(-10, 10, nodes)
    dens = np.exp(-0.5 * ((x - t) ** 2) / vt) / math.sqrt(2 * math.pi * vt)
    phi = np.vectorize(_phi)
    f = dens * phi((x - beta1) / math.sqrt(v1)) * phi((beta2 - x) / math.sqrt(v2))
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(x)))


def _gate_cost_reference(mean, var, a, p):
    """The gate cost in plain python, from the definition in `gate_cost`'s docstring (the outside
    probability by `_inside_probability`), with isotropic variances per element (var: 7 element
    variances) and horizontal or tilted gates."""
    m = max(1, p.obstacle_substeps)
    total = 0.0
    for hand, (ia, ib), (ea, eb), ai in ((layout.HAND1, (9, 11), (3, 4), 0), (layout.HAND2, (13, 15), (5, 6), 2)):
        b1, b2 = mean[ia:ia + 2], mean[ib:ib + 2]
        e = (b2 - b1) / np.linalg.norm(b2 - b1)
        n = np.array([-e[1], e[0]])
        c = 0.5 * (b1 + b2)
        if n @ (mean[7:9] - c) < 0:
            n = -n
        v1 = var[0 if hand == layout.HAND1 else 1] + var[ea] + p.obstacle_variance
        v2 = var[0 if hand == layout.HAND1 else 1] + var[eb] + p.obstacle_variance
        vn = 0.5 * (v1 + v2)
        h0, step = mean[hand:hand + 2], a[ai:ai + 2]
        for j in range(m):
            p0, p1 = h0 + j / m * step, h0 + (j + 1) / m * step
            mass = _phi(n @ (p1 - c) / math.sqrt(vn)) - _phi(n @ (p0 - c) / math.sqrt(vn))
            mid = 0.5 * (p0 + p1)
            vh = var[0 if hand == layout.HAND1 else 1]
            out = 1 - _inside_probability(e @ mid, vh, e @ b1, v1 - vh, e @ b2, v2 - vh)
            total += mass * out
    return p.gate_weight * total


@pytest.fixture(scope="module")
def gate_fn(default_cfg):
    params = model_parameters(default_cfg)
    rep = make_representation("isotropic")
    s, P, a = ca.SX.sym("s", 17), ca.SX.sym("P", rep.size), ca.SX.sym("a", 6)
    return params, ca.Function("gate", [s, P, a], [gate_cost(s, P, a, rep, params)])


def test_gate_cost_equals_an_independent_reference(gate_fn):
    params, fn = gate_fn
    rng = np.random.default_rng(3)
    for _ in range(20):
        mean = rng.uniform(0.1, 0.9, 17)
        mean[7:9] = [0.5, 0.95]                       # target above the gates
        mean[11] = mean[9] + rng.uniform(0.03, 0.08)  # second obstacle right of the first ...
        mean[12] = mean[10] + rng.uniform(-0.02, 0.02)  # ... the gate slightly tilted
        mean[15], mean[16] = mean[13] + 0.05, mean[14]
        var = rng.uniform(1e-6, 1e-3, 7)
        a = rng.normal(scale=0.05, size=6)
        got = float(fn(mean, var, a))
        assert got == pytest.approx(_gate_cost_reference(mean, var, a, params), rel=1e-8, abs=1e-13)


def _crossing_cost(fn, hand_x, var, n_steps=20):
    """Gate cost summed along a vertical path of the left hand from y 0.4 to 1.0 through the left
    gate's line (y 0.7), at x = hand_x; the right hand stays below its gate."""
    mean = np.zeros(17)
    mean[7:9] = [0.5, 0.9]
    mean[9:13] = [0.42, 0.7, 0.46, 0.7]   # left gate, midpoint x 0.44
    mean[13:17] = [0.63, 0.4, 0.67, 0.4]
    mean[2:4] = [0.65, 0.1]
    total = 0.0
    for k in range(n_steps):
        mean[0:2] = [hand_x, 0.4 + 0.6 * k / n_steps]
        a = np.array([0.0, 0.6 / n_steps, 0, 0, 0, 0])
        total += float(fn(mean, var, a))
    return total


def test_gate_cost_is_the_probability_of_missing_the_gate(gate_fn):
    params, fn = gate_fn
    w = params.gate_weight
    certain = np.full(7, 1e-9)
    # between two certain obstacles: no cost; around the gate: the whole weight, once
    assert _crossing_cost(fn, 0.44, certain) < 1e-9 * w
    assert _crossing_cost(fn, 0.30, certain) == pytest.approx(w, rel=1e-6)
    assert _crossing_cost(fn, 0.55, certain) == pytest.approx(w, rel=1e-6)
    # unseen obstacles (the prior's variance 1e-3): aiming at the midpoint misses with probability
    # 1 - P(b1 <= h <= b2), each outcome once (the sum of the two tails, 2 Phi(-0.02 / s), counts
    # an inverted gate twice: 0.53 against 0.46)
    var = np.full(7, 1e-3)
    var[0] = 1e-5
    v = 1e-3 + params.obstacle_variance
    outside = 1 - _inside_probability(0.44, 1e-5, 0.42, v, 0.46, v)
    assert _crossing_cost(fn, 0.44, var) == pytest.approx(w * outside, rel=1e-3)
    assert 0.45 < outside < 0.47 and 2 * _phi(-0.02 / math.sqrt(1e-5 + v)) > 0.52
    # the crossing masses telescope: the step count does not matter
    assert _crossing_cost(fn, 0.30, certain, 7) == pytest.approx(_crossing_cost(fn, 0.30, certain, 40), rel=1e-9)


def test_zero_gate_weight_is_eq9_alone(default_cfg):
    params = model_parameters(copy.deepcopy(default_cfg) | {"cost": dict(default_cfg["cost"], gate_weight=0.0)})
    rep = make_representation("isotropic")
    s, P, a = ca.SX.sym("s", 17), ca.SX.sym("P", rep.size), ca.SX.sym("a", 6)
    diff = ca.Function("d", [s, P, a], [running_cost(s, P, a, rep, params) - action_cost(a, params)
                                         - obstacle_cost(s, P, a, rep, params)])
    rng = np.random.default_rng(0)
    total = ca.Function("l", [s, P, a], [running_cost(s, P, a, rep, params)])
    for _ in range(5):
        args = rng.uniform(0, 1, 17), rng.uniform(1e-6, 1e-3, 7), rng.normal(size=6)
        assert abs(float(diff(*args))) <= 1e-15 * float(total(*args))


def test_latency_decay_is_a_rate_independent_of_tau(default_cfg):
    """An eye moving at a fixed speed for a fixed time decays k by exp(-rate T (v / v_k)^2)
    whatever the step; a still eye's k grows by tau a step."""
    speed, T = 0.2, 0.08
    finals = []
    for tau in (0.04, 0.02, 0.01, 0.005):
        cfg = copy.deepcopy(default_cfg)
        cfg["horizon"]["tau"] = tau
        p = model_parameters(cfg)
        k = 1.0
        for _ in range(int(round(T / tau))):
            k = float(latency_step(ca.DM(k), ca.DM([speed * tau, 0.0]), p)) - tau  # the decay alone
        finals.append(k)
        assert float(latency_step(ca.DM(0.3), ca.DM([0.0, 0.0]), p)) == pytest.approx(0.3 + tau, abs=1e-15)
    p = model_parameters(default_cfg)
    expected = math.exp(-p.latency_rate * T * (speed / p.latency_speed) ** 2)
    assert finals[-1] == pytest.approx(expected, rel=1e-12)
    assert max(finals) - min(finals) < 1e-12

