"""The estimator: minimum distance between the data's statistics and the model's (docs/fit.md).

Q(theta) = r' W r, r = s_data - m(theta): s_data the data's statistics (statistics.py), m(theta)
the model's at theta (evaluate.py), W the inverse of the data's bootstrap covariance Sigma shrunk a
little towards its diagonal (a covariance of ~15 statistics from a few subjects is near-singular;
the shrinkage keeps the Cholesky factor well conditioned).  With W close to Sigma^-1, Q is close to
a chi-square, so a rise of 3.84 (chi-square_1 at 0.95) marks the profile interval.

Standard errors: the GMM sandwich V = (G'WG)^-1 G'W Sigma W G (G'WG)^-1 with G = dm/dtheta by
central differences at the estimate (Hansen 1982; Newey and McFadden 1994, thm 3.2), exact for
the weight actually used, whatever the shrinkage.

For one parameter the reported 95% interval is the profile's: the values where Q is within 3.84 of its minimum (with
W the inverse of the whole covariance of r, the data's and the simulated model's, the criterion
difference is ~chi-square_1: Newey and West 1987).  The sandwich's Wald interval is reported beside
it; it linearises the statistics, which the obstacle weight's profile (steep below, flat above)
does not allow.  For two or more, the Wald interval (`reported_interval`).

A parameter is `not determined` when its profile rises by less than 3.84 over its bounds (flat), its
95% interval runs into a bound, or it correlates with another above 0.95 (`identifiability`).
"""
from __future__ import annotations

import math

import numpy as np

CHI2_1_95 = 3.841458820694124  # chi-square quantile, 1 degree of freedom, 0.95
SHRINKAGE = 0.1                # Sigma -> (1 - a) Sigma + a diag(Sigma)
PENALTY_SD = 10.0              # a statistic the model has no value for (a gate never fixated) counts 10 SDs off
MAX_CORRELATION = 0.95


def weight_factor(cov: np.ndarray, n_trials: int, order_first: bool = True) -> np.ndarray:
    """The Cholesky factor L of the shrunk covariance (W = (L L')^-1).  Variances are floored: the
    order's frequency has zero bootstrap variance when every trial has the same order, so it gets
    the binomial variance of (k+1)/(n+2) (the Wilson centre's spirit), the others 1e-12."""
    cov = np.array(cov, dtype=float)
    d = np.diag(cov).copy()
    floor = np.full(d.size, 1e-12)
    n = max(n_trials, 1)
    if order_first:
        floor[0] = (n + 1) / ((n + 2) ** 2 * n)  # p~(1 - p~) / n at p~ = (n+1)/(n+2)
    d = np.maximum(d, floor)
    shrunk = (1 - SHRINKAGE) * cov + SHRINKAGE * np.diag(d)
    np.fill_diagonal(shrunk, np.maximum(np.diag(shrunk), floor))
    return np.linalg.cholesky(shrunk)


def residual(data: np.ndarray, model, cov_diag: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """s_data - m over the statistics kept (`keep`: the data have them and they are fitted); a
    missing model value is PENALTY_SD SDs off.  cov_diag: the kept statistics' variances."""
    m = np.array([np.nan if v is None else v for v in model], dtype=float)[keep]
    r = data[keep] - m
    missing = ~np.isfinite(m)
    r[missing] = PENALTY_SD * np.sqrt(np.maximum(cov_diag[missing], 1e-12))
    return r


def objective(r: np.ndarray, L: np.ndarray) -> float:
    """r' (L L')^-1 r by a triangular solve (no inverse formed)."""
    z = np.linalg.solve(L, r)
    return float(z @ z)


def sandwich(G: np.ndarray, L: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """(G'WG)^-1 G'W Sigma W G (G'WG)^-1 with W = (L L')^-1; G (statistics, parameters)."""
    WG = np.linalg.solve(L.T, np.linalg.solve(L, G))
    A = G.T @ WG
    B = WG.T @ cov @ WG
    Ainv = np.linalg.pinv(A, hermitian=True)
    V = Ainv @ B @ Ainv
    return 0.5 * (V + V.T)  # kept symmetric


def profile(points: np.ndarray, values: np.ndarray, j: int) -> tuple[np.ndarray, np.ndarray]:
    """The profile of parameter j over evaluated points: at each distinct value, the minimum of Q
    over the other parameters (exact on a grid; the grid's own resolution otherwise)."""
    xs = np.unique(np.round(points[:, j], 12))
    return xs, np.array([values[np.isclose(points[:, j], x, rtol=0, atol=1e-12)].min() for x in xs])


def profile_interval(xs: np.ndarray, q: np.ndarray, q_min: float) -> list[float] | None:
    """The range where the profile is within 3.84 of the minimum, by linear interpolation of the
    crossings; None when the profile never rises that far on either side (it runs into a bound)."""
    inside = q - q_min <= CHI2_1_95
    k = np.flatnonzero(inside)
    if k.size == 0:
        return None
    lo_i, hi_i = k[0], k[-1]
    if lo_i == 0 or hi_i == xs.size - 1:
        return None

    def cross(a, b):
        qa, qb = q[a] - q_min - CHI2_1_95, q[b] - q_min - CHI2_1_95
        return float(xs[a] + (xs[b] - xs[a]) * qa / (qa - qb))

    return [cross(lo_i - 1, lo_i), cross(hi_i + 1, hi_i)]


def reported_interval(xs, q, q_min, estimate: float, se: float, bounds, profile: bool) -> list[float] | None:
    """The 95% interval reported: the profile's for one parameter (its ends bisected, runner.
    profile_crossings); for two or more the sandwich's Wald interval, as the profile over a grid of
    5-9 values per parameter cannot place the 3.84 crossing (measured: a 5-point grid's whole
    profile of model.sigma_o lay above Q_min + 3.84).  None when it runs into a bound."""
    if profile:
        return profile_interval(xs, q, q_min)
    lo, hi = estimate - 1.96 * se, estimate + 1.96 * se
    return [float(lo), float(hi)] if np.isfinite(se) and bounds[0] <= lo and hi <= bounds[1] else None


def identifiability(keys, bounds, estimate, se, corr, profiles, q_min) -> dict:
    """Per key: None when determined, else why not (see the module docstring).  The 95% interval is
    the profile's (where Q is within 3.84 of its minimum): the criterion-difference test of
    efficient minimum distance (Newey and West 1987), valid where the sandwich's linearisation is
    not (a profile steep on one side and flat on the other, as the obstacle weight's)."""
    out = {}
    for j, key in enumerate(keys):
        lo, hi = bounds[j]
        xs, q = profiles[key]
        rise = float(np.max(q) - q_min)
        why = None
        if rise < CHI2_1_95:
            why = (f"not determined: flat profile (the objective rises by {rise:.3g} < {CHI2_1_95:.2f} over "
                   f"[{lo:g}, {hi:g}]; the statistics do not depend on {key})")
        elif reported_interval(xs, q, q_min, estimate[j], se[j], bounds[j], len(keys) == 1) is None:
            why = f"not determined: the 95% interval runs into the bounds [{lo:g}, {hi:g}]"
        else:
            others = [keys[k] for k in range(len(keys)) if k != j and abs(corr[j][k]) > MAX_CORRELATION]
            if others:
                why = f"not determined: correlated above {MAX_CORRELATION} with {', '.join(others)}"
        out[key] = why
    return out


def correlation(V: np.ndarray) -> np.ndarray:
    s = np.sqrt(np.maximum(np.diag(V), 0))
    with np.errstate(invalid="ignore", divide="ignore"):
        C = V / np.outer(s, s)
    return np.where(np.isfinite(C), C, math.nan)
