"""What the closed-loop trials achieved: per-trial outcomes, their aggregates, the paired comparison.

Notation: T trials of N steps; `true_states` (T, N+1, 17) in layout.STATE_NAMES order, `controls`
(T, N, 6) the displacements applied, `t` (N+1,) s.  Everything is judged on the TRUE world.

Per trial (`evaluate_trials` -> TrialOutcomes):
- collision: a true hand inside a true obstacle's axis-aligned square of half-width
  `obstacle_size` at any time.  Hand and obstacle both move linearly over a step, so their
  difference does too, and the test of each step's segment against the square is exact
  (`segment_enters_square`): a hand that jumps across an obstacle between two steps, both ends
  outside, collides;
- gates: each gate's hand crosses the line through its two true obstacles (oriented towards the
  true target) and passes between their centres at the first crossing (the plan analysis's rule,
  analysis.metrics.gate_crossings, on the true, drifting obstacles); no crossing: a miss;
- terminal error: |true hand - true target| at the end, per hand;
- realised cost: the task's cost on what happened, i.e. the certainty-equivalent running and
  terminal costs (model.costs, certainty_equivalent=True) at the true states and the applied
  controls: the action cost, tau w_obs sum N(h - b; 0, obstacle_variance I), the gate cost of a
  crossing outside the true obstacles (smoothed by the obstacle size alone) and w_T sum |h - T|^2.
  It is the plan's cost with the belief collapsed onto the truth, so it compares the two planners
  in the same worlds; it is not comparable with a belief plan's expected cost, which prices the
  uncertainty itself;
- fixations: analysis.fixations.detect_fixations on the gaze (known exactly), labelled with the
  nearest true scene point at t = 0, and the lead of each gate (analysis.metrics.gaze_leads)
  against the true crossing time.
A trial succeeds when it has no collision and passes both gates; it fails otherwise (a collision
or a miss).

Aggregates: proportions with 95% Wilson intervals, means and SDs, lead-time quantiles, fixation
order frequencies, the NEES against its chi-square band, and for two planners run in the same
worlds the paired 2 x 2 table with McNemar's exact test and Newcombe's interval for the paired
difference.  The statistics are a few lines of math (the binomial tail as exact integers, the
normal quantile from the standard library, the chi-square band of engine.nees_band), so nothing
beyond numpy is needed.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from statistics import NormalDist

import casadi as ca
import numpy as np

from ..analysis.fixations import detect_fixations
from ..analysis.metrics import GATE_NAMES, gaze_leads, label_point, merge_consecutive, scene_points
from ..model import layout
from ..model.costs import running_cost, terminal_cost
from ..problem import EyeHandProblem
from .plans import nees_band

CONFIDENCE = 0.95
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
ORDER_SEPARATOR = " -> "


# ------------------------------------------------------------------------------------------------
# Per trial
# ------------------------------------------------------------------------------------------------
def segment_enters_square(d0: np.ndarray, d1: np.ndarray, half_width: float) -> tuple[np.ndarray, np.ndarray]:
    """Whether the segment d0 -> d1 meets the closed square [-h, h]^2, and where it enters.

    Args:
      d0, d1: (..., 2) the segment's ends (here hand minus obstacle at the two ends of a step).
      half_width: h.
    Returns:
      hits (...,) bool; entry (...,) the segment parameter in [0, 1] at which it enters (NaN
      where it misses).  Liang-Barsky clipping: the parameter range inside each slab
      |d_axis| <= h, intersected over both axes and [0, 1].
    """
    d0, d1 = np.asarray(d0, dtype=float), np.asarray(d1, dtype=float)
    delta = d1 - d0
    lo = np.zeros(d0.shape[:-1])
    hi = np.ones(d0.shape[:-1])
    inside = np.ones(d0.shape[:-1], dtype=bool)
    for axis in (0, 1):
        p, q = delta[..., axis], d0[..., axis]
        moving = p != 0
        safe = np.where(moving, p, 1.0)
        s_a, s_b = (-half_width - q) / safe, (half_width - q) / safe
        lo = np.where(moving, np.maximum(lo, np.minimum(s_a, s_b)), lo)
        hi = np.where(moving, np.minimum(hi, np.maximum(s_a, s_b)), hi)
        inside &= moving | (np.abs(q) <= half_width)  # a segment parallel to the slab stays in or out
    hits = inside & (lo <= hi)
    return hits, np.where(hits, lo, np.nan)


def collisions(t: np.ndarray, true_states: np.ndarray, half_width: float) -> tuple[np.ndarray, np.ndarray]:
    """Per trial: whether a hand enters an obstacle's square on any step, and the first time it does.

    Returns collision (T,) bool and collision_s (T,) (NaN without one).
    """
    X = np.asarray(true_states, dtype=float)
    dt = np.diff(t)
    first = np.full(X.shape[0], np.inf)
    for hand in (layout.HAND1, layout.HAND2):
        for obstacle in layout.OBSTACLES:
            d = X[..., hand:hand + 2] - X[..., obstacle:obstacle + 2]
            hits, entry = segment_enters_square(d[:, :-1], d[:, 1:], half_width)
            times = np.where(hits, t[:-1] + np.nan_to_num(entry) * dt, np.inf)
            first = np.minimum(first, times.min(axis=1))
    hit = np.isfinite(first)
    return hit, np.where(hit, first, np.nan)


def gate_passages(t: np.ndarray, true_states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per trial and gate (layout.GATES order): whether its hand passes between the true obstacles.

    The gate's line runs through its two obstacles, its normal points towards the target; the
    first step on which the hand goes from before the line to on or beyond it is the crossing,
    interpolated linearly, and the hand passes when the crossing lies strictly between the two
    obstacle centres.  Returns passed (T, 2) bool and crossing_s (T, 2) (NaN without a crossing).
    """
    X = np.asarray(true_states, dtype=float)
    T = X.shape[0]
    rows = np.arange(T)
    passed = np.zeros((T, len(layout.GATES)), dtype=bool)
    crossing = np.full((T, len(layout.GATES)), np.nan)
    target = X[..., layout.TARGET:layout.TARGET + 2]
    for g, (_, hand, (ia, ib)) in enumerate(layout.GATES):
        b1, b2, h = X[..., ia:ia + 2], X[..., ib:ib + 2], X[..., hand:hand + 2]
        gap = b2 - b1
        width = np.linalg.norm(gap, axis=-1)
        e = gap / width[..., None]
        n = np.stack([-e[..., 1], e[..., 0]], axis=-1)
        centre = 0.5 * (b1 + b2)
        n *= np.sign(np.sum(n * (target - centre), axis=-1))[..., None]
        across = np.sum(n * (h - centre), axis=-1)  # signed distance from the line, > 0 beyond it
        along = np.sum(e * (h - b1), axis=-1) / width  # 0 at the first obstacle, 1 at the second
        steps = (across[:, :-1] < 0) & (across[:, 1:] >= 0)
        has = steps.any(axis=1)
        k = np.argmax(steps, axis=1)
        a0, a1 = across[rows, k], across[rows, k + 1]
        frac = np.where(has, a0 / np.where(has, a0 - a1, 1.0), 0.0)
        where = along[rows, k] + frac * (along[rows, k + 1] - along[rows, k])
        passed[:, g] = has & (where > 0) & (where < 1)
        crossing[:, g] = np.where(has, t[k] + frac * (t[k + 1] - t[k]), np.nan)
    return passed, crossing


def terminal_errors(true_states: np.ndarray) -> np.ndarray:
    """(T, 2): the distance of each true hand to the true target at the end."""
    end = np.asarray(true_states, dtype=float)[:, -1]
    target = end[:, layout.TARGET:layout.TARGET + 2]
    return np.stack([np.linalg.norm(end[:, h:h + 2] - target, axis=1) for h in (layout.HAND1, layout.HAND2)], axis=1)


def task_cost_functions(problem: EyeHandProblem) -> tuple[ca.Function, ca.Function]:
    """The task's running cost l(s, a) and terminal cost lf(s) on a state s (17) known exactly:
    model.costs with certainty_equivalent=True, which never reads the covariance parameters."""
    s, a = ca.SX.sym("s", layout.NX_MEAN), ca.SX.sym("a", layout.NU)
    P = ca.DM.zeros(problem.representation.size)
    rep, p = problem.representation, problem.params
    l = ca.Function("task_running_cost", [s, a], [running_cost(s, P, a, rep, p, certainty_equivalent=True)])
    lf = ca.Function("task_terminal_cost", [s], [terminal_cost(s, P, rep, p, certainty_equivalent=True)])
    return l, lf


def realised_costs(problem: EyeHandProblem, true_states: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """(T,): the task's cost of each trial's true trajectory and applied controls (module docstring)."""
    X = np.asarray(true_states, dtype=float)
    U = np.asarray(controls, dtype=float)
    T, N = U.shape[:2]
    l, lf = task_cost_functions(problem)
    running = l.map(T * N)(X[:, :-1].reshape(-1, layout.NX_MEAN).T, U.reshape(-1, layout.NU).T)
    terminal = lf.map(T)(X[:, -1].T)
    return np.asarray(running).reshape(T, N).sum(axis=1) + np.asarray(terminal).reshape(T)


def trial_fixations(t: np.ndarray, states: np.ndarray, crossing_s: np.ndarray) -> tuple[list, list, np.ndarray]:
    """Fixations of each trial's gaze, labelled; their order; the lead of each gate.

    Returns fixations (a list per trial of {start_s, end_s, x, y, label}), orders (a list per
    trial of labels, consecutive repeats merged) and lead_s (T, 2) (NaN where undefined).
    """
    fixations, orders = [], []
    lead = np.full((states.shape[0], len(GATE_NAMES)), np.nan)
    for i, X in enumerate(np.asarray(states, dtype=float)):
        points = scene_points(X)
        found, _ = detect_fixations(t, X[:, layout.GAZE:layout.GAZE + 2])
        trial = [{"start_s": f.start_s, "end_s": f.end_s, "x": f.x, "y": f.y,
                  "label": label_point((f.x, f.y), points)[0]} for f in found]
        crossings = {name: {"time_s": None if np.isnan(crossing_s[i, g]) else float(crossing_s[i, g])}
                     for g, name in enumerate(GATE_NAMES)}
        leads = gaze_leads(trial, crossings)
        lead[i] = [np.nan if leads[name]["lead_s"] is None else leads[name]["lead_s"] for name in GATE_NAMES]
        fixations.append(trial)
        orders.append(merge_consecutive(f["label"] for f in trial))
    return fixations, orders, lead


@dataclass
class TrialOutcomes:
    """The outcomes of T trials (module docstring); arrays with the trial first."""

    collision: np.ndarray  # (T,) bool
    collision_s: np.ndarray  # (T,) first time a hand enters an obstacle's square, NaN without
    gates_passed: np.ndarray  # (T, 2) bool, gates in layout.GATES order (left, right)
    gate_crossing_s: np.ndarray  # (T, 2) when each gate's hand crosses its line, NaN without
    terminal_error: np.ndarray  # (T, 2) per hand
    cost: np.ndarray  # (T,) the realised cost
    lead_s: np.ndarray  # (T, 2) gaze leaves the gate this long before its hand crosses, NaN undefined
    fixation_orders: list  # per trial, the labels of its fixations (repeats merged)
    fixations: list  # per trial, [{start_s, end_s, x, y, label}, ...]

    @property
    def success(self) -> np.ndarray:
        """(T,) no collision and both gates passed."""
        return ~self.collision & self.gates_passed.all(axis=1)

    @property
    def failure(self) -> np.ndarray:
        """(T,) a collision or a missed gate."""
        return ~self.success

    def arrays(self, prefix: str) -> dict[str, np.ndarray]:
        """The outcomes as flat arrays for trials.npz, names prefixed (fixations as one row each,
        with the trial they belong to)."""
        rows = [(i, f) for i, trial in enumerate(self.fixations) for f in trial]
        out = {name: getattr(self, name) for name in ("collision", "collision_s", "gates_passed",
                                                      "gate_crossing_s", "terminal_error", "cost", "lead_s")}
        out.update(success=self.success,
                   fixation_order=np.array([ORDER_SEPARATOR.join(o) for o in self.fixation_orders]),
                   fixation_trial=np.array([i for i, _ in rows], dtype=int),
                   fixation_start_s=np.array([f["start_s"] for _, f in rows], dtype=float),
                   fixation_end_s=np.array([f["end_s"] for _, f in rows], dtype=float),
                   fixation_xy=np.array([[f["x"], f["y"]] for _, f in rows], dtype=float).reshape(-1, 2),
                   fixation_label=np.array([f["label"] for _, f in rows], dtype=str))
        return {f"{prefix}_{k}": v for k, v in out.items()}


def evaluate_trials(problem: EyeHandProblem, t: np.ndarray, true_states: np.ndarray, controls: np.ndarray,
                    obstacle_size: float) -> TrialOutcomes:
    """The outcomes of every trial (module docstring); obstacle_size is the squares' half-width."""
    t = np.asarray(t, dtype=float)
    hit, hit_s = collisions(t, true_states, obstacle_size)
    passed, crossing = gate_passages(t, true_states)
    fixations, orders, lead = trial_fixations(t, true_states, crossing)
    return TrialOutcomes(collision=hit, collision_s=hit_s, gates_passed=passed, gate_crossing_s=crossing,
                         terminal_error=terminal_errors(true_states),
                         cost=realised_costs(problem, true_states, controls), lead_s=lead,
                         fixation_orders=orders, fixations=fixations)


# ------------------------------------------------------------------------------------------------
# Statistics
# ------------------------------------------------------------------------------------------------
def normal_quantile(confidence: float = CONFIDENCE) -> float:
    """z with P(|Z| <= z) = confidence (1.959964 for 95%)."""
    return NormalDist().inv_cdf(0.5 + 0.5 * confidence)


def wilson_interval(count: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion count / n (Wilson 1927): the p for which
    |count/n - p| <= z sqrt(p (1 - p) / n), i.e. centre (p^ + z^2/2n) / (1 + z^2/n) and half-width
    z / (1 + z^2/n) sqrt(p^ (1 - p^) / n + z^2 / 4n^2).  Never outside [0, 1], sound at 0 and n."""
    if n <= 0:
        return (math.nan, math.nan)
    z = normal_quantile(confidence)
    p = count / n
    shrink = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / shrink
    half = z / shrink * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    # At count 0 (n) the end is 0 (1) exactly: a rounded ~1e-17 residue must not exclude p itself.
    lo, hi = max(0.0, centre - half), min(1.0, centre + half)
    return (0.0 if count <= 0 else min(p, lo), 1.0 if count >= n else max(p, hi))


def proportion(events: np.ndarray, confidence: float = CONFIDENCE) -> dict:
    """{count, n, p, ci95}: the fraction of True in `events` with its Wilson interval."""
    events = np.asarray(events, dtype=bool)
    count, n = int(events.sum()), int(events.size)
    return {"count": count, "n": n, "p": count / n if n else math.nan, "ci95": list(wilson_interval(count, n, confidence))}


def binomial_half_cdf(k: int, n: int) -> float:
    """P(X <= k) for X ~ Binomial(n, 1/2), summed in exact integers (no underflow for large n)."""
    if k < 0:
        return 0.0
    return min(1.0, sum(math.comb(n, i) for i in range(min(k, n) + 1)) / 2 ** n)


def mcnemar_exact(b: int, c: int) -> dict:
    """McNemar's exact (conditional binomial) test on the discordant pairs of a paired 2 x 2 table.

    b: pairs where the first fails and the second does not; c: the reverse.  Under the null (both
    fail equally often) b ~ Binomial(b + c, 1/2).  p_two_sided = min(1, 2 P(X <= min(b, c)));
    p_one_sided = P(X <= b), the evidence that the first fails LESS often than the second.
    """
    n = b + c
    if n == 0:
        return {"b": b, "c": c, "p_two_sided": 1.0, "p_one_sided": 1.0}
    return {"b": b, "c": c, "p_two_sided": min(1.0, 2 * binomial_half_cdf(min(b, c), n)),
            "p_one_sided": binomial_half_cdf(b, n)}


def newcombe_paired_interval(a: int, b: int, c: int, d: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Newcombe's (1998, method 10) interval for p1 - p2 of paired proportions, p1 = (a + b) / n,
    p2 = (a + c) / n (a: both have the event, b: only the first, c: only the second, d: neither).

    The Wilson intervals of p1 and p2 squared and added, with the correlation phi of the pairs
    (shrunk by n/2 when positive, as Newcombe's continuity correction): good coverage near 0 and 1,
    where the Wald interval fails.
    """
    n = a + b + c + d
    p1, p2 = (a + b) / n, (a + c) / n
    l1, u1 = wilson_interval(a + b, n, confidence)
    l2, u2 = wilson_interval(a + c, n, confidence)
    margins = (a + b) * (c + d) * (a + c) * (b + d)
    phi = 0.0
    if margins > 0:
        det = a * d - b * c
        phi = (det - n / 2) / math.sqrt(margins) if det > n / 2 else (det / math.sqrt(margins) if det < 0 else 0.0)
    diff = p1 - p2
    lower = diff - math.sqrt(max(0.0, (p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2))
    upper = diff + math.sqrt(max(0.0, (p2 - l2) ** 2 - 2 * phi * (p2 - l2) * (u1 - p1) + (u1 - p1) ** 2))
    return (max(-1.0, lower), min(1.0, upper))


def paired_comparison(first: np.ndarray, second: np.ndarray, confidence: float = CONFIDENCE) -> dict:
    """Two planners' events (e.g. failures) in the same worlds: the paired table, the difference of
    the proportions first - second with Newcombe's interval, and McNemar's exact test."""
    x, y = np.asarray(first, dtype=bool), np.asarray(second, dtype=bool)
    a, b, c, d = (int(np.sum(x & y)), int(np.sum(x & ~y)), int(np.sum(~x & y)), int(np.sum(~x & ~y)))
    n = a + b + c + d
    return {"table": {"both": a, "first_only": b, "second_only": c, "neither": d}, "n": n,
            "difference": (b - c) / n if n else math.nan,
            "difference_ci95": list(newcombe_paired_interval(a, b, c, d, confidence)) if n else [math.nan, math.nan],
            "mcnemar": mcnemar_exact(b, c)}


def nees_summary(nees: np.ndarray, dof: int, confidence: float = CONFIDENCE) -> dict:
    """The filter's consistency: the NEES (T, N+1) of a consistent filter is chi-square(dof) at
    every step, so its mean over T trials lies in [chi2_q(lo, T dof), chi2_q(hi, T dof)] / T with
    probability `confidence` at each step (`engine.nees_band`).

    Returns the mean over trials and steps, the band of a per-step mean, the fraction of steps
    whose mean lies in it (about `confidence` for a consistent filter; steps are correlated, so it
    is a description, not a test), and the per-step means.
    """
    nees = np.asarray(nees, dtype=float)
    T = nees.shape[0]
    per_step = nees.mean(axis=0)
    band = list(nees_band(T, dof, confidence))
    inside = (per_step >= band[0]) & (per_step <= band[1])
    return {"dof": dof, "trials": T, "mean": float(per_step.mean()), "band_per_step": band,
            "fraction_of_steps_in_band": float(inside.mean()), "per_step_mean": per_step.tolist()}


def distribution(values: np.ndarray) -> dict:
    """{n, mean, sd, quantiles} of the finite values (NaN marks a value that is undefined)."""
    v = np.asarray(values, dtype=float).reshape(-1)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"n": 0, "mean": None, "sd": None, "quantiles": None}
    return {"n": int(v.size), "mean": float(v.mean()), "sd": float(v.std(ddof=1)) if v.size > 1 else 0.0,
            "quantiles": {f"{q:g}": float(np.quantile(v, q)) for q in QUANTILES}}


def order_frequencies(orders: list) -> list[dict]:
    """The fixation orders seen, most frequent first: {order, count, fraction}."""
    counts = Counter(ORDER_SEPARATOR.join(o) for o in orders)
    n = max(1, len(orders))
    return [{"order": k, "count": v, "fraction": v / n} for k, v in counts.most_common()]


def aggregate(outcomes: TrialOutcomes, nees: np.ndarray | None = None, nees_dof: int = layout.N_UNCERTAIN) -> dict:
    """The aggregates of one planner's trials (module docstring), JSON-friendly."""
    passed = outcomes.gates_passed
    out = {
        "trials": int(outcomes.collision.size),
        "success": proportion(outcomes.success),
        "failure": proportion(outcomes.failure),
        "collision": proportion(outcomes.collision),
        "gate_missed": {name: proportion(~passed[:, g]) for g, name in enumerate(GATE_NAMES)},
        "terminal_error": {h: distribution(outcomes.terminal_error[:, i]) for i, h in enumerate(("hand1", "hand2"))},
        "cost": distribution(outcomes.cost),
        "lead_s": {name: distribution(outcomes.lead_s[:, g]) for g, name in enumerate(GATE_NAMES)},
        "fixation_orders": order_frequencies(outcomes.fixation_orders),
    }
    if nees is not None:
        out["nees"] = nees_summary(nees, nees_dof)
    return out


def compare_planners(first: TrialOutcomes, second: TrialOutcomes, confidence: float = CONFIDENCE) -> dict:
    """Two planners in the same worlds (trial i of both drew the same world and noise): paired
    comparisons of failure, collision and each gate's miss, and the mean paired difference of
    the realised cost with its normal-theory interval."""
    diff = np.asarray(first.cost) - np.asarray(second.cost)
    z = normal_quantile(confidence)
    half = z * diff.std(ddof=1) / math.sqrt(diff.size) if diff.size > 1 else math.nan
    return {
        "failure": paired_comparison(first.failure, second.failure, confidence),
        "collision": paired_comparison(first.collision, second.collision, confidence),
        "gate_missed": {name: paired_comparison(~first.gates_passed[:, g], ~second.gates_passed[:, g], confidence)
                        for g, name in enumerate(GATE_NAMES)},
        "cost_difference": {"mean": float(diff.mean()), "ci95": [float(diff.mean() - half), float(diff.mean() + half)]},
    }
