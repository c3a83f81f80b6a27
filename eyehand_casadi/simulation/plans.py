"""A plan as the trials execute it (TrialPlan: controls, beliefs, gains), a batch of trials' results
(TrialBatch), and the checks of what the engine is given (see simulation.engine)."""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from statistics import NormalDist

import numpy as np

from ..model import layout
from ..problem import EyeHandProblem
from .worlds import TrialWorlds


NEES_DOF = layout.N_UNCERTAIN
BLOCK_TRIALS = 50  # trials per generated call (the last block is padded)


@dataclass(frozen=True)
class TrialPlan:
    """A plan as the policies use it: controls U (N, 6), beliefs X (N+1, nx), gains K (N, 6, nx)."""

    U: np.ndarray
    X: np.ndarray
    K: np.ndarray | None = None


@dataclass
class TrialBatch:
    """T closed-loop trials of one policy (stage index second)."""

    true_states: np.ndarray  # (T, N+1, 17)
    beliefs: np.ndarray      # (T, N+1, nx): the EKF's mean (17) and covariance parameters
    controls: np.ndarray     # (T, N, 6) applied
    nees: np.ndarray         # (T, N+1) of the 14 uncertain coordinates against the EKF covariance
    policy: str
    nees_dof: int = NEES_DOF
    # replan: replan_status (counts by solver status), replan_solves, replan_iterations,
    # replan_solve_time_s (summed over the solves of all workers)
    info: dict = field(default_factory=dict)


def nees_band(trials: int, dof: int = NEES_DOF, level: float = 0.95) -> tuple[float, float]:
    """The central `level` interval of the trial-average NEES of a consistent filter at one time:
    chi-square(trials * dof) / trials, by the Wilson-Hilferty cube-root normal approximation
    (relative error ~1e-4 at trials * dof >= 100; no scipy)."""
    n = _check_int("trials", trials) * dof
    z = NormalDist().inv_cdf(0.5 + level / 2)
    c = 2.0 / (9.0 * n)
    return tuple(float(n * (1 - c + s * z * math.sqrt(c)) ** 3 / trials) for s in (-1.0, 1.0))


def as_plan(plan) -> TrialPlan:
    """A TrialPlan from a TrialPlan, a solution.npz mapping or a SolverResult."""
    if isinstance(plan, TrialPlan):
        return plan
    if isinstance(plan, Mapping) or hasattr(plan, "files"):  # dict or NpzFile
        keys = set(plan.files) if hasattr(plan, "files") else set(plan)
        for key in ("controls", "belief"):
            if key not in keys:
                raise ValueError(f"plan.{key}: missing (solution.npz has controls, belief, gains)")
        return TrialPlan(np.asarray(plan["controls"], float), np.asarray(plan["belief"], float),
                         np.asarray(plan["gains"], float) if "gains" in keys else None)
    if hasattr(plan, "U") and hasattr(plan, "X"):
        gains = getattr(plan, "info", {}).get("gains")
        return TrialPlan(np.asarray(plan.U, float), np.asarray(plan.X, float),
                         None if gains is None else np.asarray(gains, float))
    raise ValueError("plan: expected a TrialPlan, a solution.npz mapping or a SolverResult")


def mean_plan(problem: EyeHandProblem, U: np.ndarray, K_mean: np.ndarray | None = None) -> TrialPlan:
    """A plan of controls U (N, 6) (e.g. a certainty-equivalent plan on the 17 means) in the
    problem's belief coordinates: X the nominal belief rollout of U (eq. 2, 4, 5), K the gains on
    the mean K_mean (N, 6, 17) and zero on the covariance parameters (None: no gains)."""
    U = np.asarray(U, float)
    X, _ = problem.ocp.rollout(U)
    if K_mean is None:
        return TrialPlan(U, X, None)
    K = np.zeros((problem.N, problem.ocp.nu, problem.ocp.nx))
    K[:, :, :layout.NX_MEAN] = np.asarray(K_mean, float)
    return TrialPlan(U, X, K)


def _check_shape(name: str, a: np.ndarray, shape: tuple):
    if a.shape != shape:
        raise ValueError(f"plan.{name}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"plan.{name}: expected finite numbers")


def checked_plan(problem: EyeHandProblem, plan, policy: str) -> TrialPlan:
    """The plan as float arrays of the problem's shapes; K = 0 for open_loop."""
    plan = as_plan(plan)
    N, nx, nu = problem.N, problem.ocp.nx, problem.ocp.nu
    _check_shape("controls", plan.U, (N, nu))
    _check_shape("belief", plan.X, (N + 1, nx))
    if policy == "open_loop":
        return TrialPlan(plan.U, plan.X, np.zeros((N, nu, nx)))
    if plan.K is None:
        raise ValueError(f"plan.gains: policy {policy} needs the plan's feedback gains (N, 6, nx)")
    _check_shape("gains", plan.K, (N, nu, nx))
    if policy == "mean_feedback":  # the gains on the covariance parameters not applied (engine docstring)
        K = plan.K.copy()
        K[:, :, layout.NX_MEAN:] = 0.0
        return TrialPlan(plan.U, plan.X, K)
    if policy in ("gate_feedback", "replan"):  # replan: between re-solves the newest plan's gate_feedback
        return TrialPlan(plan.U, plan.X, gate_feedback_gains(plan.X, plan.K, problem.params.eta))
    return plan


HAND_ROWS = slice(0, 4)  # the hands' controls (hand1_dx, hand1_dy, hand2_dx, hand2_dy)
GAZE_ROWS = slice(4, 6)  # the gaze's (gaze_dx, gaze_dy)


def plan_crossing_step(X: np.ndarray, hand: int, gate_pair: tuple[int, int]) -> int:
    """The first step k at which the hand of a belief trajectory X (n+1, nx) is on the other side of
    its gate's line (through the two believed obstacle centres) than at step k - 1; 0 when it does
    not cross within X (a plan's tail after the crossing)."""
    ia, ib = gate_pair
    along = X[:, ib:ib + 2] - X[:, ia:ia + 2]
    normal = np.stack([-along[:, 1], along[:, 0]], axis=1)
    side = np.sign(np.sum((X[:, hand:hand + 2] - 0.5 * (X[:, ia:ia + 2] + X[:, ib:ib + 2])) * normal, axis=1))
    changes = np.nonzero(side[:-1] * side[1:] < 0)[0]
    return int(changes[0]) + 1 if changes.size else 0


def gate_feedback_gains(X: np.ndarray, K: np.ndarray, fovea_radius: float) -> np.ndarray:
    """The gains (n, 6, nx) of `gate_feedback` about a plan's beliefs X (n+1, nx) and DDP gains K.

    The costs of eq. 9 that involve a gate (the obstacle density, the gate cost) depend on a hand's
    position relative to that gate's obstacles, the terminal cost on the hand relative to the
    target; so when the believed gate lies d from where the plan believed it, the plan's hand path
    moved by d has the plan's gate costs.  The policy tracks that moved path with the plan's own
    hand gains: u = U + K_mean (s - S) with hand h's deviation taken from S_h + w_k d_k + r_k e_k
    instead of S_h, d_k = (estimated gate centre of s) - (of S_k), e_k the target's estimated
    displacement, w_k = 1 - r_k, r_k = 0 until the plan's crossing k_c and rising linearly to 1
    at the end (the hand goes from its gate to the target).  Linear in s: on the hands' rows the
    obstacle columns become -w_k K_h / 2 each, the target's -r_k K_h (K_h: the hand's columns),
    replacing DDP's tangent gains there, which respond to the obstacle means about the nominal
    belief only (measured: they do not carry a hand to a gate moved by the prior's 0.03 and move
    the hands at 2-5 scene widths/s; docs/results/closed-loop.md).  Likewise the gaze: eq. 6's
    noise depends on the gaze's distance to each element, so while the plan's gaze (at the next
    step) lies within `fovea_radius` (eta) of a gate's centre, its reference moves with that gate
    (the gaze's obstacle columns -K_g / 2 each, K_g its own columns); at other steps the gaze's
    rows keep K_mean.  The covariance gains are zero (as `mean_feedback`)."""
    G = np.array(K, float)
    G[:, :, layout.NX_MEAN:] = 0.0
    n = G.shape[0]
    hand_gains = {hand: G[:, HAND_ROWS, hand:hand + 2].copy() for _, hand, _ in layout.GATES}
    G[:, HAND_ROWS, layout.TARGET:layout.TARGET + 2] = 0.0
    for _, _, pair in layout.GATES:
        for i in pair:
            G[:, HAND_ROWS, i:i + 2] = 0.0
    _gaze_follows_fixated_gates(G, X, fovea_radius)
    k = np.arange(n)
    for _, hand, pair in layout.GATES:
        kc = plan_crossing_step(X, hand, pair)
        r = np.clip((k - kc) / max(n - kc, 1), 0.0, 1.0)[:, None, None]
        Kh = hand_gains[hand]
        for i in pair:
            G[:, HAND_ROWS, i:i + 2] -= 0.5 * (1.0 - r) * Kh
        G[:, HAND_ROWS, layout.TARGET:layout.TARGET + 2] -= r * Kh
    return G


def _check_int(name: str, value, lo: int = 1, allow_none: bool = False):
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name}: expected an integer >= {lo}, got {value!r}")
    return int(value)


def _check_worlds(problem: EyeHandProblem, worlds: TrialWorlds):
    if not isinstance(worlds, TrialWorlds):
        raise ValueError("worlds: expected TrialWorlds (sample_worlds, zero_noise_worlds)")
    T, N = worlds.trials, problem.N
    want = {"x0_true": (T, layout.NX_MEAN), "process": (T, N, layout.N_UNCERTAIN),
            "observation": (T, N, layout.N_UNCERTAIN)}
    for name, shape in want.items():
        if getattr(worlds, name).shape != shape:
            raise ValueError(f"worlds.{name}: expected shape {shape} (N = {N}), got {getattr(worlds, name).shape}")


def _gaze_follows_fixated_gates(G: np.ndarray, X: np.ndarray, fovea_radius: float) -> None:
    """In place: at the steps whose next planned gaze lies within fovea_radius of a gate's centre,
    the gaze's obstacle columns of that gate become -K_g / 2 each (`gate_feedback_gains`)."""
    gaze_gains = G[:, GAZE_ROWS, layout.GAZE:layout.GAZE + 2].copy()
    for _, _, pair in layout.GATES:
        centre = 0.5 * (X[1:, pair[0]:pair[0] + 2] + X[1:, pair[1]:pair[1] + 2])
        fixating = (np.linalg.norm(X[1:, layout.GAZE:layout.GAZE + 2] - centre, axis=1) < fovea_radius)[:, None, None]
        for i in pair:
            G[:, GAZE_ROWS, i:i + 2] = np.where(fixating, -0.5 * gaze_gains, G[:, GAZE_ROWS, i:i + 2])
