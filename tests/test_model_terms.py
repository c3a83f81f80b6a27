"""Every model term against an independent numpy reference, element by element.

The references below are written from the paper's equations (numbers in the docstrings) and the
state layout of the README, not from the package's code: indices are spelled out here (hand 1 at
0:2, hand 2 at 2:4, gaze 4:6, k 6, target 7:9, obstacles 9:17), so a swap in the layout shows.
The parameters are unequal on purpose (sigma_h != sigma_c, sigma_p comparable to vision, hands at
different distances from the gaze, k inside the post-saccadic window, x and y variances unequal),
so that swapping two of them changes a value.
"""
import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

from eyehand_casadi.config import load_config
from eyehand_casadi.pipeline.settings import model_parameters, scene
from eyehand_casadi.model import costs, dynamics, observation
from eyehand_casadi.model.belief import FullBelief, make_representation
from eyehand_casadi.problem import belief_step, build_problem

HAND1, HAND2, GAZE, K, TARGET = slice(0, 2), slice(2, 4), slice(4, 6), 6, slice(7, 9)
OBSTACLES = [slice(9 + 2 * j, 11 + 2 * j) for j in range(4)]
# Order of the 7 uncertain elements in the variance vector: hand1, hand2, target, obstacles 1-4.
ELEMENTS = [HAND1, HAND2, TARGET] + OBSTACLES


@pytest.fixture(scope="module")
def params():
    base = model_parameters(load_config(None))
    return dataclasses.replace(
        base, tau=0.05, sigma_h=0.003, sigma_c=0.0007, sigma_o=6e-4, delay_amplitude=9e-4, mu=0.15, l_k=0.03,
        eta=0.035, l_d=0.005, distance_eps=1e-4, sigma_p=2e-4, proprioceptive_cap="fusion", action_weight=1.3,
        eye_action_weight=0.02, obstacle_weight=0.07, obstacle_variance=3e-5, obstacle_substeps=3,
        target_weight=900.0, gate_margin=0.0, latency_speed=0.4, latency_rate=35.0, alpha_k=800.0, norm_eps=2e-3, gate_weight=0.8,
    )


@pytest.fixture(scope="module")
def state():
    """Gaze near hand 1 (on the slope of the fovea sigmoid), hand 2 farther, k inside the
    post-saccadic window, the target and the obstacles at four other distances."""
    s = np.zeros(17)
    s[GAZE] = [0.40, 0.50]
    s[HAND1] = s[GAZE] + [0.030, 0.002]        # |d| ~ 0.030: inside the fovea, on its slope
    s[HAND2] = s[GAZE] + [0.040, -0.030]       # |d| ~ 0.050: periphery
    s[K] = 0.18                                # k - mu = l_k: on the tail of eq. 7
    s[TARGET] = s[GAZE] + [-0.01, 0.031]       # |d| ~ 0.033: inside the fovea
    for j, off in enumerate(([0.02, 0.03], [0.05, 0.0], [-0.3, 0.2], [0.0, -0.039])):
        s[OBSTACLES[j]] = s[GAZE] + off
    return s


def _sigmoid(x):
    return 0.5 + x / (2.0 * math.sqrt(x * x + 1.0))


def ref_element_noise(s, p, cap="fusion"):
    """Eq. 6-8 per element: kd(k) + g(d), hands fused with proprioception 1/(1/sigma_p + 1/vision)."""
    kd = p.delay_amplitude * _sigmoid((p.mu - s[K]) / p.l_k)
    out = []
    for i, sl in enumerate(ELEMENTS):
        d = math.sqrt(float(np.sum((s[sl] - s[GAZE]) ** 2)) + p.distance_eps ** 2)
        vision = kd + p.sigma_o * _sigmoid((d - p.eta) / p.l_d)
        if i < 2 and cap == "fusion":
            vision = 1.0 / (1.0 / p.sigma_p + 1.0 / vision)
        out.append(vision)
    return np.array(out)


def _eval(expr_fn, *args):
    syms = [ca.SX.sym(f"a{i}", np.size(a)) for i, a in enumerate(args)]
    f = ca.Function("f", syms, [expr_fn(*syms)])
    return np.array(f(*args)).ravel()


@pytest.mark.parametrize("cap", ["fusion", "none"])
def test_observation_noise_per_element(params, state, cap):
    p = dataclasses.replace(params, proprioceptive_cap=cap)
    got = _eval(lambda s: observation.element_observation_variances(s, p), state)
    want = ref_element_noise(state, p, cap)
    assert np.allclose(got, want, rtol=1e-12, atol=0)
    # the state really exercises every part: hands differ, fusion and the delay term matter
    assert abs(want[0] - want[1]) > 0.1 * want[1]
    kd = p.delay_amplitude * _sigmoid((p.mu - state[K]) / p.l_k)
    assert 0.1 * p.delay_amplitude < kd < 0.9 * p.delay_amplitude
    # per coordinate: each element twice, divided by tau (one step's variance)
    per_coord = _eval(lambda s: observation.observation_variances(s, p), state)
    assert np.allclose(per_coord, np.repeat(want, 2) / p.tau, rtol=1e-12, atol=0)


def test_fusion_is_below_both_channels(params, state):
    vision_only = ref_element_noise(state, params, "none")
    fused = _eval(lambda s: observation.element_observation_variances(s, params), state)
    assert np.all(fused[:2] < vision_only[:2]) and np.all(fused[:2] < params.sigma_p)
    assert np.array_equal(fused[2:], _eval(lambda s: observation.element_observation_variances(
        s, dataclasses.replace(params, proprioceptive_cap="none")), state)[2:])


def test_post_saccadic_term_decays_with_k(params, state):
    s = state.copy()
    values = []
    for k in (0.0, params.mu, 1.0):
        s[K] = k
        got = _eval(lambda x: observation.element_observation_variances(x, params), s)
        assert np.allclose(got, ref_element_noise(s, params), rtol=1e-12, atol=0)
        values.append(got[ELEMENTS.index(TARGET)])
    assert values[0] > values[1] > values[2]


def test_process_noise(params):
    q = dynamics.process_noise_variances(params)
    want = np.array([params.sigma_h ** 2] * 4 + [params.sigma_c ** 2] * 10) * params.tau
    assert q.shape == (14,) and np.allclose(q, want, rtol=1e-14, atol=0)


@pytest.mark.parametrize("model, norm", [("gaussian", "shifted"), ("paper", "shifted"), ("paper", "paper")])
def test_mean_step_and_latency(params, state, model, norm):
    p = dataclasses.replace(params, latency_model=model, latency_norm=norm)
    a = np.array([0.011, -0.007, 0.004, 0.013, 0.0, 0.0])
    for a_eye in ([0.6 * p.latency_speed * p.tau, 0.3 * p.latency_speed * p.tau], [3e-4, -2e-4], [0.0, 0.0]):
        a[4:6] = a_eye
        got = _eval(lambda s, u: dynamics.mean_step(s, u, p), state, a)
        speed = float(np.hypot(*a_eye))
        if model == "gaussian":  # dk/dt = 1 - r k, r = latency_rate (v / latency_speed)^2, v = speed / tau
            k_next = p.tau + state[K] * math.exp(-p.latency_rate * (speed / p.tau / p.latency_speed) ** 2 * p.tau)
        else:
            measure = math.sqrt(speed ** 2 + p.norm_eps ** 2) - (p.norm_eps if norm == "shifted" else 0.0)
            k_next = p.tau + state[K] / (1.0 + p.alpha_k * measure)
        want = state.copy()
        want[HAND1] += a[0:2]
        want[HAND2] += a[2:4]
        want[GAZE] += a[4:6]
        want[K] = k_next
        assert np.allclose(got, want, rtol=1e-13, atol=1e-15), (a_eye, got[K], k_next)


def test_action_cost(params):
    a = np.array([0.011, -0.007, 0.004, 0.013, 0.05, -0.03])
    got = _eval(lambda u: costs.action_cost(u, params), a)[0]
    m = params.action_weight * np.array([1, 1, 1, 1, params.eye_action_weight, params.eye_action_weight])
    assert math.isclose(got, float(np.sum(m * a * a)) / params.tau, rel_tol=1e-13)


def _covariance(rng):
    A = rng.normal(size=(14, 14))
    return A @ A.T * 2e-5 + np.diag(rng.uniform(1e-6, 5e-5, 14))


def _gauss2(d, S):
    return math.exp(-0.5 * d @ np.linalg.solve(S, d)) / (2 * math.pi * math.sqrt(np.linalg.det(S)))


def ref_obstacle_cost(s, Sigma, a, p):
    """tau w_obs / m sum_hands sum_obstacles sum_j N(h + (j/m) a_h - b; 0, Cov(h - b) + v_obs I)."""
    m = p.obstacle_substeps
    total = 0.0
    for hi, (hs, ah) in enumerate(((HAND1, a[0:2]), (HAND2, a[2:4]))):
        for bj, bs in enumerate(OBSTACLES):
            e_h, e_b = 2 * hi, 2 * (3 + bj)
            C = (Sigma[e_h:e_h + 2, e_h:e_h + 2] + Sigma[e_b:e_b + 2, e_b:e_b + 2]
                 - Sigma[e_h:e_h + 2, e_b:e_b + 2] - Sigma[e_b:e_b + 2, e_h:e_h + 2])
            S = C + p.obstacle_variance * np.eye(2)
            for j in range(m):
                total += _gauss2(s[hs] + (j / m) * ah - s[bs], S) / m
    return p.tau * p.obstacle_weight * total


def _phi(x):
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))


def _pair(Sigma, ea, eb):
    """Cov(element a - element b) from the 14 x 14 covariance (element indices as in ELEMENTS)."""
    ia, ib = 2 * ea, 2 * eb
    return (Sigma[ia:ia + 2, ia:ia + 2] + Sigma[ib:ib + 2, ib:ib + 2]
            - Sigma[ia:ia + 2, ib:ib + 2] - Sigma[ib:ib + 2, ia:ia + 2])


def _both_nonnegative(mx, vx, my, vy, cxy, nodes=400):
    """P(X >= 0, Y >= 0) for jointly normal X, Y (means mx, my, variances vx, vy, covariance cxy):
    given X = x, Y is normal with mean my + cxy (x - mx) / vx and variance vy - cxy^2 / vx, so the
    probability is a 1-D integral over x >= 0 of a smooth integrand, here by a 400-node
    Gauss-Legendre rule over [0, mx + 12 sd] (independent of the cost's bivariate-normal formula)."""
    sx = math.sqrt(vx)
    lo, hi = max(0.0, mx - 12 * sx), max(0.0, mx + 12 * sx)
    t, w = np.polynomial.legendre.leggauss(nodes)
    x, w = lo + 0.5 * (hi - lo) * (t + 1), 0.5 * (hi - lo) * w
    dens = np.exp(-0.5 * (x - mx) ** 2 / vx) / math.sqrt(2 * math.pi * vx)
    cond_sd = math.sqrt(vy - cxy * cxy / vx)
    f = dens * np.array([_phi((my + cxy * (xi - mx) / vx) / cond_sd) for xi in x])
    return float(f @ w)


def ref_gate_cost(s, Sigma, a, p):
    """w_gate sum over the substeps of each hand's step of P(crossing its gate's line there) x
    P(outside the segment between the two obstacles) = 1 - P(X >= 0, Y >= 0), X = e.(h - b1),
    Y = e.(b2 - h), jointly normal under the belief (costs.gate_cost's docstring)."""
    m = p.obstacle_substeps
    total = 0.0
    for hi, (hs, ah, (ja, jb)) in enumerate(((HAND1, a[0:2], (0, 1)), (HAND2, a[2:4], (2, 3)))):
        b1, b2 = s[OBSTACLES[ja]], s[OBSTACLES[jb]]
        e = (b2 - b1) / np.linalg.norm(b2 - b1)
        n = np.array([-e[1], e[0]])
        c = 0.5 * (b1 + b2)
        if n @ (s[TARGET] - c) < 0:
            n = -n
        C1, C2 = _pair(Sigma, hi, 3 + ja), _pair(Sigma, hi, 3 + jb)
        s1 = math.sqrt(e @ C1 @ e + p.obstacle_variance)
        s2 = math.sqrt(e @ C2 @ e + p.obstacle_variance)
        sn = math.sqrt(0.5 * (n @ C1 @ n + n @ C2 @ n) + p.obstacle_variance)
        for j in range(m):
            start, end = s[hs] + (j / m) * ah, s[hs] + ((j + 1) / m) * ah
            mass = _phi(n @ (end - c) / sn) - _phi(n @ (start - c) / sn)
            mid = 0.5 * (start + end)
            ih, i1, i2 = 2 * hi, 2 * (3 + ja), 2 * (3 + jb)
            block = lambda i, k: Sigma[i:i + 2, k:k + 2]  # noqa: E731
            cxy = e @ (block(ih, i2) + block(i1, ih) - block(i1, i2) - block(ih, ih)) @ e
            total += mass * (1 - _both_nonnegative(e @ (mid - b1), s1 ** 2, e @ (b2 - mid), s2 ** 2, cxy))
    return p.gate_weight * total


def _at_the_gates(state):
    """Both hands stepping across their gate's line: hand 1 between its obstacles, off centre,
    hand 2 just outside its gate (so both factors of the gate cost are far from 0 and 1)."""
    s = state.copy()
    s[OBSTACLES[0]], s[OBSTACLES[1]] = [0.40, 0.60], [0.44, 0.602]
    s[OBSTACLES[2]], s[OBSTACLES[3]] = [0.60, 0.40], [0.64, 0.40]
    s[TARGET] = [0.5, 0.9]
    s[HAND1], s[HAND2] = [0.433, 0.597], [0.642, 0.398]
    return s


@pytest.mark.parametrize("belief", ["full", "diagonal", "isotropic"])
def test_gate_cost(params, state, belief):
    rng = np.random.default_rng(11)
    rep = make_representation(belief)
    Sigma = _covariance(rng) * 0.5
    if belief == "diagonal":
        Sigma = np.diag(np.diag(Sigma))
        P = np.diag(Sigma)
    elif belief == "isotropic":
        v7 = rng.uniform(5e-6, 3e-5, 7)
        Sigma, P = np.diag(np.repeat(v7, 2)), v7
    else:
        P = Sigma[np.tril_indices(14)]
    s = _at_the_gates(state)
    a = np.array([0.003, 0.008, 0.001, 0.006, 0.02, 0.01])
    got = _eval(lambda x, Pp, u: costs.gate_cost(x, Pp, u, rep, params), s, P, a)[0]
    want = ref_gate_cost(s, Sigma, a, params)
    assert math.isclose(got, want, rel_tol=1e-9)
    assert 0.05 * params.gate_weight < want < 1.5 * params.gate_weight  # neither negligible nor saturated


def ref_terminal_cost(s, Sigma, p):
    """w_T sum_i (|m_hi - m_T|^2 + tr Cov(s_hi - s_T))."""
    total = 0.0
    for hi, hs in enumerate((HAND1, HAND2)):
        e_h, e_t = 2 * hi, 4
        C = (Sigma[e_h:e_h + 2, e_h:e_h + 2] + Sigma[e_t:e_t + 2, e_t:e_t + 2]
             - Sigma[e_h:e_h + 2, e_t:e_t + 2] - Sigma[e_t:e_t + 2, e_h:e_h + 2])
        total += float(np.sum((s[hs] - s[TARGET]) ** 2)) + np.trace(C)
    return p.target_weight * total


def _near_obstacles(state):
    """Hands close to obstacles (density far from 0) and the step crossing near one."""
    s = state.copy()
    s[HAND1] = s[OBSTACLES[0]] + [0.004, -0.006]
    s[HAND2] = s[OBSTACLES[3]] + [-0.005, 0.003]
    return s


@pytest.mark.parametrize("belief", ["full", "diagonal", "isotropic"])
def test_collision_density_and_terminal_cost(params, state, belief):
    rng = np.random.default_rng(7)
    rep = make_representation(belief)
    Sigma = _covariance(rng)
    if belief == "diagonal":
        Sigma = np.diag(np.diag(Sigma))  # x and y variances unequal
        P = np.diag(Sigma)
    elif belief == "isotropic":
        v7 = rng.uniform(1e-6, 5e-5, 7)
        Sigma = np.diag(np.repeat(v7, 2))
        P = v7
    else:
        P = Sigma[np.tril_indices(14)]
    s = _near_obstacles(state)
    a = np.array([0.006, 0.009, -0.004, 0.007, 0.02, 0.01])
    got = _eval(lambda x, Pp, u: costs.obstacle_cost(x, Pp, u, rep, params), s, P, a)[0]
    want = ref_obstacle_cost(s, Sigma, a, params)
    assert math.isclose(got, want, rel_tol=1e-10)
    assert want > 1e-3 * params.tau * params.obstacle_weight  # the density is not negligible here
    got_t = _eval(lambda x, Pp: costs.terminal_cost(x, Pp, rep, params), s, P)[0]
    assert math.isclose(got_t, ref_terminal_cost(s, Sigma, params), rel_tol=1e-12)


def test_terminal_cost_counts_the_covariance_traces(params, state):
    """Hands on the target: what is left is w_T times the traces alone."""
    rep = make_representation("diagonal")
    s = state.copy()
    s[HAND1] = s[TARGET]
    s[HAND2] = s[TARGET]
    var = np.linspace(1e-5, 4e-5, 14)
    got = _eval(lambda x, Pp: costs.terminal_cost(x, Pp, rep, params), s, var)[0]
    want = params.target_weight * (var[0:4].sum() + 2 * var[4:6].sum())
    assert math.isclose(got, want, rel_tol=1e-12)


def ref_covariance_step(Sigma, s, p):
    """Eq. 4 with F = I: H = Sigma + Q, Sigma' = H - H (H + W)^-1 H, Q and W from the references."""
    Q = np.diag(np.array([p.sigma_h ** 2] * 4 + [p.sigma_c ** 2] * 10) * p.tau)
    W = np.diag(np.repeat(ref_element_noise(s, p), 2) / p.tau)
    H = Sigma + Q
    return H - H @ np.linalg.solve(H + W, H)


@pytest.mark.parametrize("belief", ["full", "diagonal", "isotropic"])
def test_belief_step_covariance(params, state, belief):
    rng = np.random.default_rng(8)
    rep = make_representation(belief)
    if belief == "full":
        Sigma = _covariance(rng)
        P = Sigma[np.tril_indices(14)]
    elif belief == "diagonal":
        Sigma = np.diag(rng.uniform(1e-6, 5e-5, 14))
        P = np.diag(Sigma)
    else:
        v7 = rng.uniform(1e-6, 5e-5, 7)
        Sigma, P = np.diag(np.repeat(v7, 2)), v7
    a = np.array([0.006, 0.009, -0.004, 0.007, 0.0, 0.0])
    got = _eval(lambda x, Pp, u: belief_step(x, Pp, u, rep, params)[1], state, P, a)
    want = ref_covariance_step(Sigma, state, params)
    if belief == "full":
        got_S = FullBelief.numpy_covariance(got)
        assert np.allclose(got_S, want, rtol=1e-8, atol=1e-14 * np.abs(want).max())
    else:
        assert np.allclose(rep.numpy_variances(got), np.diag(want), rtol=1e-11, atol=0)


def test_problem_functions_compose_the_terms(params, state):
    """f, l and lf of the built problem (diagonal belief) equal the references put together, so the
    packing of the belief vector and the layout of the problem are checked too."""
    sc = scene(load_config(None))
    prob = build_problem(params, sc, 4, "diagonal")
    fn = prob.ocp.functions
    rng = np.random.default_rng(9)
    var = rng.uniform(1e-6, 5e-5, 14)
    s = _at_the_gates(state)
    x = np.concatenate([s, var])
    a = np.array([0.006, 0.009, -0.004, 0.007, 0.02, 0.01])
    m = params.action_weight * np.array([1, 1, 1, 1, params.eye_action_weight, params.eye_action_weight])
    want_l = (float(np.sum(m * a * a)) / params.tau + ref_obstacle_cost(s, np.diag(var), a, params)
              + ref_gate_cost(s, np.diag(var), a, params))
    assert math.isclose(float(fn["l"](x, a)), want_l, rel_tol=1e-10)
    assert math.isclose(float(fn["lf"](x)), ref_terminal_cost(s, np.diag(var), params), rel_tol=1e-12)
    x_next = np.array(fn["f"](x, a)).ravel()
    assert np.allclose(x_next[17:], np.diag(ref_covariance_step(np.diag(var), s, params)), rtol=1e-11, atol=0)
    assert np.allclose(x_next[0:6], s[0:6] + a, rtol=0, atol=1e-15)
    assert np.array_equal(x_next[7:17], s[7:17])
    # the prior: means of the scene in layout order, variances hands / target / obstacles
    x0 = prob.ocp.x0
    assert np.array_equal(x0[HAND1], sc.hand1_start) and np.array_equal(x0[HAND2], sc.hand2_start)
    assert np.array_equal(x0[TARGET], sc.target) and np.array_equal(x0[9:17], np.ravel(sc.obstacles))
    assert np.array_equal(x0[17:], [sc.prior_hand_variance] * 4 + [sc.prior_target_variance] * 2
                          + [sc.prior_obstacle_variance] * 8)
