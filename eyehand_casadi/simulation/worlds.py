"""True worlds of closed-loop trials and their random streams (issue 10).

A trial's world is its true initial state and the standard-normal draws that drive its process
noise (eq. 2, 5) and its observations (eq. 6-8).  The draws are made once, before any trial runs,
so that two planners (belief space, certainty equivalent) can be executed in the same worlds with
the same streams, and so that no result depends on how trials are split over workers.

Signatures:

    TrialWorlds(x0_true (T, 17), process (T, N, 14), observation (T, N, 14), seed, trial_index (T,));
        .seeds (each trial's SeedSequence), .subset(index), .trials, .N
    sample_worlds(problem, trials, seed, world=None, first=0) -> TrialWorlds   # trials first .. first+T-1
    zero_noise_worlds(problem, trials) -> TrialWorlds
    prior_covariance(problem) -> (14, 14)

Trial i draws from `numpy.random.SeedSequence(seed, spawn_key=(i,))`, the i-th child of
`SeedSequence(seed).spawn(...)`: its world depends only on (seed, i), not on how many trials are
sampled.  Order of the draws: the 14 initial deviations, then process (N, 14), then observation
(N, 14).

`world` (the parsed `world` config section; None or {} = the planner's prior):
- `prior_scale` (float > 0, default 1): the true initial state is drawn from the prior mean with
  covariance prior_scale * Sigma_0 (a world narrower or wider than the planner assumes);
- `scene` (None, a `Scene`, or a mapping {"target": [x, y], "obstacles": [[x, y] x 4]}): a fixed
  true scene: target and obstacles at these positions in every trial, not sampled (the hands still
  are).
Gaze and k are known exactly: their true values are the prior mean's.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..model import layout
from ..model.parameters import Scene
from ..problem import EyeHandProblem

WORLD_KEYS = ("prior_scale", "scene")


@dataclass(frozen=True)
class TrialWorlds:
    """The true worlds of T trials of N steps (stage index second)."""

    x0_true: np.ndarray      # (T, 17) true initial states
    process: np.ndarray      # (T, N, 14) standard-normal process-noise draws, scaled by sqrt(Q)
    observation: np.ndarray  # (T, N, 14) standard-normal observation draws, scaled by sqrt(W(true))
    seed: int | None         # the SeedSequence entropy (None: no random draws, e.g. zero noise)
    trial_index: np.ndarray  # (T,) spawn key of each trial: SeedSequence(seed, spawn_key=(i,))

    @property
    def trials(self) -> int:
        return int(self.x0_true.shape[0])

    @property
    def N(self) -> int:
        return int(self.process.shape[1])

    @property
    def seeds(self) -> list[np.random.SeedSequence] | None:
        """Each trial's SeedSequence(seed, spawn_key=(i,)), None without random draws."""
        if self.seed is None:
            return None
        return [np.random.SeedSequence(self.seed, spawn_key=(int(i),)) for i in self.trial_index]

    def subset(self, index) -> TrialWorlds:
        """The worlds of some trials (a slice or index array), e.g. one chunk."""
        return TrialWorlds(self.x0_true[index], self.process[index], self.observation[index], self.seed,
                           self.trial_index[index])


def prior_covariance(problem: EyeHandProblem) -> np.ndarray:
    """The 14 x 14 prior covariance the planner assumes (with the shared offsets' correlations)."""
    return problem.scene.initial_covariance()


def _matrix_root(S: np.ndarray) -> np.ndarray:
    """A factor R with R R^T = S for a symmetric positive semidefinite S: Cholesky where it exists
    (positive definite), else the symmetric square root from eigh (zero variances, e.g. a known
    element, have no Cholesky factor)."""
    try:
        return np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(0.5 * (S + S.T))
        return V * np.sqrt(np.clip(w, 0.0, None))


def _check_trials(trials) -> int:
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise ValueError(f"trials: expected an integer >= 1, got {trials!r}")
    return int(trials)


def _fixed_scene(scene) -> np.ndarray:
    """The 10 true scene coordinates (target, obstacles 1-4) of a `world.scene`."""
    if isinstance(scene, Scene):
        target, obstacles = scene.target, scene.obstacles
    elif isinstance(scene, Mapping) and set(scene) == {"target", "obstacles"}:
        target, obstacles = scene["target"], scene["obstacles"]
    else:
        raise ValueError("world.scene: expected a Scene or a mapping with keys target and obstacles")
    xy = np.concatenate([np.asarray(target, float).reshape(-1), np.asarray(obstacles, float).reshape(-1)])
    if xy.shape != (10,) or not np.all(np.isfinite(xy)):
        raise ValueError("world.scene: expected target [x, y] and 4 obstacles [x, y], finite numbers")
    return xy


def _world_settings(world) -> tuple[float, np.ndarray | None]:
    world = {} if world is None else world
    if not isinstance(world, Mapping):
        raise ValueError(f"world: expected a mapping with keys {', '.join(WORLD_KEYS)}")
    unknown = sorted(set(world) - set(WORLD_KEYS))
    if unknown:
        raise ValueError(f"world.{unknown[0]}: unknown key; expected one of {', '.join(WORLD_KEYS)}")
    scale = world.get("prior_scale", 1.0)
    scale = 1.0 if scale is None else scale
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"world.prior_scale: expected a number > 0, got {scale!r}")
    scene = world.get("scene")
    return float(scale), None if scene is None else _fixed_scene(scene)


def sample_worlds(problem: EyeHandProblem, trials: int, seed: int, world: Mapping | None = None,
                  first: int = 0) -> TrialWorlds:
    """T true worlds from the planner's prior (or `world`'s variant of it), see the module docstring:
    trials first, ..., first + T - 1 (a chunk of a larger sample is the same as its subset)."""
    trials = _check_trials(trials)
    if isinstance(first, bool) or not isinstance(first, (int, np.integer)) or first < 0:
        raise ValueError(f"first: expected an integer >= 0, got {first!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
    scale, fixed = _world_settings(world)
    N, n_unc = problem.N, layout.N_UNCERTAIN
    root = _matrix_root(scale * prior_covariance(problem))
    mean = problem.scene.initial_mean()
    x0 = np.tile(mean, (trials, 1))
    process = np.empty((trials, N, n_unc))
    observation = np.empty((trials, N, n_unc))
    unc = list(layout.UNCERTAIN_COORDS)
    index = np.arange(first, first + trials)
    for j, i in enumerate(index):
        rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(i),)))
        x0[j, unc] += root @ rng.standard_normal(n_unc)
        process[j] = rng.standard_normal((N, n_unc))
        observation[j] = rng.standard_normal((N, n_unc))
    if fixed is not None:
        x0[:, layout.TARGET:] = fixed
    return TrialWorlds(x0, process, observation, int(seed), index)


def zero_noise_worlds(problem: EyeHandProblem, trials: int = 1) -> TrialWorlds:
    """T worlds without noise: the true state starts at the prior mean and no draw is made, so every
    policy should reproduce the plan."""
    trials = _check_trials(trials)
    N, n_unc = problem.N, layout.N_UNCERTAIN
    x0 = np.tile(problem.scene.initial_mean(), (trials, 1))
    zeros = np.zeros((trials, N, n_unc))
    return TrialWorlds(x0, zeros, zeros.copy(), None, np.arange(trials))
