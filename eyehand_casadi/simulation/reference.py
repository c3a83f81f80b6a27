"""The trial loop in plain numpy: the oracle of the generated trial loop, and the benchmark's
denominator (issue 10).

The same equations as `engine.trial_step`, written again in numpy (vectorised over trials, a
Python loop over steps) without CasADi (only its numeric erf, which numpy lacks):
- true state: eq. 2 and 5 plus process noise R_Q xi (R_Q R_Q^T = Q, the process-noise covariance);
- observation of the 14 uncertain coordinates after the step: z = s_true' + sqrt(W(s_true)) xi,
  W (eq. 6-8) at the TRUE state at the start of the step (the planner's timing: eq. 4 uses W at
  the mean at the start of the step);
- EKF: predict by eq. 2/5 and H = Sigma + Q (F_s = I: the mean dynamics move hands and scene by
  constants), update with the textbook gain K = H (H + W)^-1 on the innovation z - s_pred, W at the
  ESTIMATED mean or its expectation under the belief (model.observation_noise) (eq. 3, 4); the covariance by eq. 4 in the belief's representation.

Signatures:

    NumpyTrialModel(problem, observation_noise_at="true")   # the equations, numpy, for one problem
    numpy_segment(model, x0 (T, 17), b0 (T, nx), U (T|1, n, 6), K (T|1, n, 6, nx), B (T|1, n, nx),
                  process (T, n, 14), observation (T, n, 14))
        -> (X (T, n+1, 17), Bel (T, n+1, nx), Uo (T, n, 6), NEES (T, n+1)), states 0..n
    nees(problem, true_states (.., 17), beliefs (.., nx)) -> (..)

`observation_noise_at="estimate"` (a diagnostic, not the model) draws the observations with W at the
estimated mean, the filter's own assumption: the EKF is then consistent (NEES ~ chi-square 14),
which separates the filter's correctness from the mismatch of W at the true state.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..model import layout
from ..model.belief import _TRIL
from ..model.dynamics import process_noise_covariance
from ..model.observation import expected_fovea_sigmoid
from ..problem import EyeHandProblem

UNC = np.asarray(layout.UNCERTAIN_COORDS)


def process_noise_root(problem: EyeHandProblem) -> np.ndarray:
    """R_Q (14 x 14) with R_Q R_Q^T = Q: diagonal square roots when Q is diagonal (so that the
    generated code can use them elementwise, exactly the same numbers), else Cholesky."""
    Q = process_noise_covariance(problem.params)
    if np.count_nonzero(Q - np.diag(np.diag(Q))) == 0:
        return np.diag(np.sqrt(np.diag(Q)))
    return np.linalg.cholesky(Q)


def _erf(x):
    """erf elementwise on a numpy array (CasADi's, evaluated numerically: numpy has none)."""
    x = np.asarray(x, float)
    return np.asarray(ca.erf(ca.DM(x.ravel()))).reshape(x.shape)


def sigmoid(x):
    """0.5 + x / (2 sqrt(x^2 + 1)), eq. 6 and 7."""
    return 0.5 + x / (2 * np.sqrt(x * x + 1))


class NumpyTrialModel:
    """Eq. 2, 5, 4, 6-8 in numpy for the problem's parameters and belief representation."""

    def __init__(self, problem: EyeHandProblem, observation_noise_at: str = "true"):
        if observation_noise_at not in ("true", "estimate"):
            raise ValueError(f"observation_noise_at: expected true or estimate, got {observation_noise_at!r}")
        self.problem = problem
        self.observation_noise_at = observation_noise_at
        self.p = problem.params
        self.rep = problem.representation.name
        self.Q = process_noise_covariance(self.p)
        self.R_Q = process_noise_root(problem)

    def mean_step(self, s, a):
        """Eq. 2 and 5 on rows s (T, 17), a (T, 6)."""
        p = self.p
        out = s.copy()
        out[:, 0:6] += a
        a_e = a[:, 4:6]
        sq = np.sum(a_e * a_e, axis=1)
        k = s[:, layout.K]
        if p.latency_model == "gaussian":
            out[:, layout.K] = p.tau + k * np.exp(-p.latency_rate * sq / (p.latency_speed ** 2 * p.tau))
        else:
            speed = np.sqrt(sq + p.norm_eps ** 2) - (p.norm_eps if p.latency_norm == "shifted" else 0.0)
            out[:, layout.K] = p.tau + k / (1 + p.alpha_k * speed)
        return out

    def _vision(self, name, kd, d, fovea=None):
        """Eq. 6-8 of one element at distances d (any shape), kd broadcast against it; `fovea`: the
        foveation sigmoid's value in place of eq. 6's at d (its expectation under the belief)."""
        p = self.p
        vision = kd + p.sigma_o * (sigmoid((d - p.eta) / p.l_d) if fovea is None else fovea)
        if name.startswith("hand") and p.proprioceptive_cap == "fusion":
            vision = 1 / (1 / p.sigma_p + 1 / vision)
        return vision

    def observation_variances(self, s, variances=None):
        """W (T, 14), eq. 6-8 with the proprioceptive cap, per step (density / tau): at the states s
        (T, 17), or with `variances` (T, 14) its expectation over N(s, variances), the closed form
        observation.expected_fovea_sigmoid with numpy's operations (model.observation_noise: expected)."""
        p = self.p
        gaze = s[:, layout.GAZE:layout.GAZE + 2]
        kd = p.delay_amplitude * sigmoid((p.mu - s[:, layout.K]) / p.l_k)
        cols = []
        for e, (name, i) in enumerate(zip(layout.UNCERTAIN_ELEMENTS, layout.UNCERTAIN_STATE_INDEX)):
            d = np.sqrt(np.sum((s[:, i:i + 2] - gaze) ** 2, axis=1) + p.distance_eps ** 2)
            if variances is None:
                cols.append(self._vision(name, kd, d))
                continue
            var = 0.5 * (variances[:, 2 * e] + variances[:, 2 * e + 1])
            fovea = expected_fovea_sigmoid(d, var, p.eta, p.l_d, _erf, np.sqrt, np.exp, np.log)
            cols.append(self._vision(name, kd, d, fovea))
        return np.repeat(np.stack(cols, axis=1), 2, axis=1) / p.tau

    def filter_noise(self, s, P):
        """The filter's W (T, 14): at the estimated means, or E_b[W] (model.observation_noise)."""
        if self.p.observation_noise != "expected":
            return self.observation_variances(s)
        return self.observation_variances(s, np.diagonal(self.covariance(P), axis1=1, axis2=2))

    def covariance(self, P):
        """Sigma (T, 14, 14) of belief parameters P (T, size)."""
        T = P.shape[0]
        if self.rep == "full":
            S = np.zeros((T, 14, 14))
            S[:, _TRIL[0], _TRIL[1]] = P
            S[:, _TRIL[1], _TRIL[0]] = P
            return S
        v = P if self.rep == "diagonal" else np.repeat(P, 2, axis=1)
        return np.einsum("ti,ij->tij", v, np.eye(14))

    def filter_update(self, P, W):
        """Eq. 4 and the Kalman gain: (P' (T, size), K (T, 14, 14) or the diagonal gain (T, 14))."""
        if self.rep != "full":
            q = np.diag(self.Q)
            Wr = W if self.rep == "diagonal" else W[:, 0::2]
            H = P + (q if self.rep == "diagonal" else q[0::2])
            gain = H / (H + Wr)
            P_next = H * Wr / (H + Wr)
            return P_next, (gain if self.rep == "diagonal" else np.repeat(gain, 2, axis=1))
        H = self.covariance(P) + self.Q
        S = H + np.einsum("ti,ij->tij", W, np.eye(14))
        K = np.swapaxes(np.linalg.solve(S, H), 1, 2)  # K = H S^-1 (S, H symmetric)
        A = np.eye(14) - K
        new = A @ H @ np.swapaxes(A, 1, 2) + K @ (W[:, :, None] * np.swapaxes(K, 1, 2))  # Joseph form
        new = 0.5 * (new + np.swapaxes(new, 1, 2))
        return new[:, _TRIL[0], _TRIL[1]], K


def numpy_segment(model: NumpyTrialModel, x0, b0, U, K, B, process, observation):
    """n closed-loop steps of T trials, u = U + K (b - B) (see the module docstring)."""
    T, n = process.shape[0], process.shape[1]
    nm = layout.NX_MEAN
    X = np.empty((T, n + 1, nm))
    Bel = np.empty((T, n + 1, b0.shape[1]))
    Uo = np.empty((T, n, layout.NU))
    x, b = np.array(x0, float), np.array(b0, float)
    X[:, 0], Bel[:, 0] = x, b
    for k in range(n):
        u = U[:, k] + np.einsum("tij,tj->ti", K[:, k], b - B[:, k])
        s, P = b[:, :nm], b[:, nm:]
        W_true = model.observation_variances(x if model.observation_noise_at == "true" else b[:, :nm])
        x_next = model.mean_step(x, u)
        x_next[:, UNC] += process[:, k] @ model.R_Q.T
        z = x_next[:, UNC] + np.sqrt(W_true) * observation[:, k]
        s_pred = model.mean_step(s, u)
        P_next, gain = model.filter_update(P, model.filter_noise(s, P))
        innovation = z - s_pred[:, UNC]
        s_pred[:, UNC] += gain * innovation if gain.ndim == 2 else np.einsum("tij,tj->ti", gain, innovation)
        x, b = x_next, np.concatenate([s_pred, P_next], axis=1)
        X[:, k + 1], Bel[:, k + 1], Uo[:, k] = x, b, u
    return X, Bel, Uo, nees(model.problem, X, Bel)


def nees(problem: EyeHandProblem, true_states, beliefs) -> np.ndarray:
    """The normalised estimation error squared e^T Sigma^-1 e of the 14 uncertain coordinates,
    e = true - estimated mean, Sigma the belief's covariance; chi-square with 14 degrees of freedom
    for a consistent filter.  A Cholesky solve for the full covariance (never an inverse)."""
    X = np.asarray(true_states, float)
    Bl = np.asarray(beliefs, float)
    shape = X.shape[:-1]
    e = (X[..., UNC] - Bl[..., UNC]).reshape(-1, layout.N_UNCERTAIN)
    P = Bl[..., layout.NX_MEAN:].reshape(e.shape[0], -1)
    rep = problem.representation.name
    if rep != "full":
        var = P if rep == "diagonal" else np.repeat(P, 2, axis=1)
        return np.sum(e * e / var, axis=1).reshape(shape)
    L = np.linalg.cholesky(NumpyTrialModel(problem).covariance(P))
    y = np.linalg.solve(L, e[:, :, None])[:, :, 0]
    return np.sum(y * y, axis=1).reshape(shape)
