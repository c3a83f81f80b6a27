"""The belief model: the EKF covariance update, the three representations, derivatives."""
import casadi as ca
import numpy as np
import pytest

from eyehand_casadi.pipeline.settings import model_parameters, scene
from eyehand_casadi.model import layout
from eyehand_casadi.model.belief import FullBelief, make_representation
from eyehand_casadi.model.dynamics import mean_step, process_noise_variances
from eyehand_casadi.model.observation import observation_variances
from eyehand_casadi.problem import belief_step, build_problem


def _random_mean(rng):
    s = rng.uniform(0.1, 0.9, layout.NX_MEAN)
    s[layout.K] = rng.uniform(0.0, 1.0)
    return s


def _random_controls(rng, N):
    U = rng.normal(scale=0.01, size=(N, layout.NU))
    U[rng.integers(0, N, 3), 4:6] += rng.normal(scale=0.2, size=(3, 2))  # a few saccades
    return U


def _textbook_kalman(Sigma, Q, W):
    """Predict, gain, Joseph-form update, in plain numpy (observation matrix = identity)."""
    n = Sigma.shape[0]
    F = np.eye(n)  # hands move by their control, the scene is static
    H = F @ Sigma @ F.T + np.diag(Q)  # predicted covariance
    S = H + np.diag(W)  # innovation covariance
    K = H @ np.linalg.inv(S)  # gain
    IK = np.eye(n) - K
    return IK @ H @ IK.T + K @ np.diag(W) @ K.T


def test_covariance_update_equals_textbook_kalman_step(default_cfg):
    params = model_parameters(default_cfg)
    rng = np.random.default_rng(1)
    rep = FullBelief()
    s, P, a = ca.SX.sym("s", 17), ca.SX.sym("P", rep.size), ca.SX.sym("a", 6)
    step = ca.Function("step", [s, P, a], list(belief_step(s, P, a, rep, params)))
    Wfun = ca.Function("W", [s], [observation_variances(s, params)])
    Q = process_noise_variances(params)
    for _ in range(5):
        A = rng.normal(size=(14, 14))
        Sigma = A @ A.T * 1e-4 + np.eye(14) * 1e-6  # a dense, correlated belief
        sm, a_val = _random_mean(rng), rng.normal(scale=0.05, size=6)
        packed = Sigma[np.tril_indices(14)]
        s_next, P_next = step(sm, packed, a_val)
        expected = _textbook_kalman(Sigma, Q, np.array(Wfun(sm)).ravel())
        got = FullBelief.numpy_covariance(np.array(P_next).ravel())
        assert np.allclose(got, expected, rtol=1e-9, atol=1e-15)
        # the mean follows the deterministic dynamics (the innovation vanishes)
        assert np.allclose(np.array(s_next).ravel(), np.array(ca.Function("m", [s, a], [mean_step(s, a, params)])(sm, a_val)).ravel())


@pytest.mark.parametrize("belief", ["isotropic", "diagonal"])
def test_compact_update_equals_textbook_on_diagonal_beliefs(default_cfg, belief):
    params = model_parameters(default_cfg)
    rng = np.random.default_rng(2)
    rep = make_representation(belief)
    s, P, a = ca.SX.sym("s", 17), ca.SX.sym("P", rep.size), ca.SX.sym("a", 6)
    step = ca.Function("step", [s, P, a], [belief_step(s, P, a, rep, params)[1]])
    Wfun = ca.Function("W", [s], [observation_variances(s, params)])
    Q = process_noise_variances(params)
    for _ in range(5):
        v7 = rng.uniform(1e-6, 1e-2, 7)
        var14 = np.repeat(v7, 2)
        sm = _random_mean(rng)
        got = rep.numpy_variances(np.array(step(sm, rep.pack_prior(var14), rng.normal(size=6) * 0.05)).ravel())
        expected = np.diag(_textbook_kalman(np.diag(var14), Q, np.array(Wfun(sm)).ravel()))
        assert np.allclose(got, expected, rtol=1e-12, atol=0)


def test_representations_agree_along_a_rollout(default_cfg):
    params, sc = model_parameters(default_cfg), scene(default_cfg)
    N = 40
    U = _random_controls(np.random.default_rng(3), N)
    out = {}
    for belief in ("isotropic", "diagonal", "full"):
        prob = build_problem(params, sc, N, belief)
        X, cost = prob.ocp.rollout(U)
        out[belief] = (*prob.split(X), cost, X)
    m_iso, v_iso, c_iso, _ = out["isotropic"]
    for belief in ("diagonal", "full"):
        m, v, c, _ = out[belief]
        assert np.max(np.abs(m - m_iso)) <= 1e-12
        assert np.max(np.abs(v - v_iso)) <= 1e-12 * np.max(v_iso)
        assert abs(c - c_iso) <= 1e-12 * abs(c_iso)
    # the variances really change along the rollout (the test is not comparing constants)
    assert np.ptp(v_iso[:, 0]) > 0.1 * v_iso[0, 0] and np.ptp(v_iso[:, 6]) > 0.1 * v_iso[0, 6]
    # a diagonal prior stays exactly diagonal in the full form
    Xfull = out["full"][3]
    for row in Xfull[:: N // 4]:
        S = FullBelief.numpy_covariance(row[17:])
        assert np.count_nonzero(S - np.diag(np.diag(S))) == 0


def _central_difference(fun, x, h):
    x = np.asarray(x, float)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h[i]
        cols.append((np.array(fun(x + e)).ravel() - np.array(fun(x - e)).ravel()) / (2 * h[i]))
    return np.column_stack(cols)


@pytest.mark.parametrize("belief", ["isotropic", "full"])
def test_derivatives_match_central_differences(default_cfg, belief):
    """f_x, f_u, l_x, l_u, lf_x and the Hessian blocks against central differences.

    Step h_i = 1e-6 * max(1, |x_i|) (relative for the variances, which are ~1e-3): the truncation
    error is O(h^2 f''') and the rounding error O(eps |f| / h) ~ 1e-10 |f|, so 1e-5 relative to the
    derivative's scale is far above both and far below any real mistake.  The gaze step stays away
    from a still eye, where the smoothed |a_e| has curvature 1/eps.
    """
    params, sc = model_parameters(default_cfg), scene(default_cfg)
    prob = build_problem(params, sc, 5, belief)
    fn = prob.ocp.functions
    rng = np.random.default_rng(4)
    x = prob.ocp.x0.copy()
    x[:17] = _random_mean(rng)
    # hands close to obstacles, so the obstacle cost (the non-quadratic part) is not negligible
    b1, b3 = layout.OBSTACLES[0], layout.OBSTACLES[2]
    x[layout.HAND1:layout.HAND1 + 2] = x[b1:b1 + 2] + [0.02, 0.01]
    x[layout.HAND2:layout.HAND2 + 2] = x[b3:b3 + 2] + [-0.015, 0.02]
    x[17:] *= rng.uniform(0.5, 2.0, x.size - 17) if belief != "full" else 1.0
    u = rng.normal(scale=0.02, size=6)
    u[4:6] = [0.05, -0.03]
    hx = 1e-6 * np.maximum(1e-3, np.abs(x))
    hu = 1e-6 * np.ones(6)

    def close(a, b):
        scale = max(1e-8, np.max(np.abs(b)))
        return np.max(np.abs(np.asarray(a) - b)) <= 1e-5 * scale

    assert close(fn["f_x"](x, u), _central_difference(lambda z: fn["f"](z, u), x, hx))
    assert close(fn["f_u"](x, u), _central_difference(lambda z: fn["f"](x, z), u, hu))
    assert close(np.array(fn["l_x"](x, u)).T, _central_difference(lambda z: fn["l"](z, u), x, hx))
    assert close(np.array(fn["l_u"](x, u)).T, _central_difference(lambda z: fn["l"](x, z), u, hu))
    assert close(np.array(fn["lf_x"](x)).T, _central_difference(lambda z: fn["lf"](z), x, hx))
    assert close(fn["l_uu"](x, u), _central_difference(lambda z: np.array(fn["l_u"](x, z)), u, hu))
    assert close(fn["l_ux"](x, u), _central_difference(lambda z: np.array(fn["l_u"](z, u)), x, hx))
    lam = rng.normal(size=x.size)
    h_xx, h_uu, h_ux = fn["lagrangian_hessian"](x, u, lam)
    grad_x = lambda z: np.array(fn["f_x"](z, u)).T @ lam + np.array(fn["l_x"](z, u)).ravel()
    grad_u = lambda z: np.array(fn["f_u"](x, z)).T @ lam + np.array(fn["l_u"](x, z)).ravel()
    assert close(h_uu, _central_difference(grad_u, u, hu))
    assert close(h_xx, _central_difference(grad_x, x, hx))
    grad_u_of_x = lambda z: np.array(fn["f_u"](z, u)).T @ lam + np.array(fn["l_u"](z, u)).ravel()
    assert close(h_ux, _central_difference(grad_u_of_x, x, hx))


def test_post_saccadic_delay_blinds_then_recovers(default_cfg):
    """Eq. 7 through the dynamics: a saccade resets k, vision of the fixated element is poor for
    ~mu and good after; eq. 6: an element outside the fovea is seen at about sigma_o."""
    params = model_parameters(default_cfg)
    s = ca.SX.sym("s", 17)
    v = ca.Function("v", [s], [observation_variances(s, params) * params.tau])
    sm = np.full(17, 0.5)
    sm[layout.TARGET:layout.TARGET + 2] = [0.5, 0.5]  # target under the gaze
    sm[layout.OBSTACLES[0]:layout.OBSTACLES[0] + 2] = [0.9, 0.9]  # an obstacle far away
    sm[layout.K] = 0.0
    just_after = np.array(v(sm)).ravel()
    sm[layout.K] = 0.5
    settled = np.array(v(sm)).ravel()
    t_i = 2 * layout.ELEMENT_OF_TARGET
    o_i = 2 * layout.ELEMENT_OF_OBSTACLE[0]
    assert just_after[t_i] > 0.9 * params.delay_amplitude
    assert settled[t_i] < 0.05 * params.sigma_o
    assert abs(settled[o_i] - params.sigma_o) < 0.01 * params.sigma_o


def test_single_derivative_functions_are_batched_over_the_stages(default_cfg):
    params, sc = model_parameters(default_cfg), scene(default_cfg)
    prob = build_problem(params, sc, 6, "isotropic")
    fn = prob.ocp.functions
    U = _random_controls(np.random.default_rng(5), 6)
    X, _ = prob.ocp.rollout(U)
    for name in ("f_x", "f_u", "l_x", "l_u", "l_xx", "l_uu", "l_ux"):
        batched = np.array(fn[f"{name}_map"](X[:-1].T, U.T))
        per_stage = np.hstack([np.array(fn[name](X[k], U[k])) for k in range(6)])
        assert batched.shape == per_stage.shape and np.array_equal(batched, per_stage), name
