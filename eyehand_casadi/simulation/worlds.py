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
- `model` (WORLD_MODELS; default "independent", or "scene" when a scene is given):
  "independent": the true initial state drawn from the prior N(mean, prior_scale * Sigma_0), each
  obstacle on its own (a gate's squares may overlap or turn);
  "rigid": the experiment's geometry with a perceptual error: each gate's two obstacles shifted
  together by one draw of an obstacle's prior deviation (the first obstacle's draw of the
  independent world: the two models share their streams), the target by its own, the hands as in
  "independent"; every gate keeps its shape (passable), each obstacle's marginal is the prior's;
  "nominal": the true initial state is the prior mean (no initial draw; the noise streams are drawn);
  "scene": a fixed true scene (`scene`), target and obstacles there in every trial, the hands drawn;
- `prior_scale` (float > 0, default 1): the initial draws' covariance is prior_scale times the
  prior's (a world narrower or wider than the planner assumes);
- `scene` (None, a `Scene`, or a mapping {"target": [x, y], "obstacles": [[x, y] x 4]}): the
  scene of model "scene" (and only of it);
- `drift` (bool, default True): the true target and obstacles move by eq. 5's process noise
  (sigma_c, the shared offsets) as the filter assumes; False: they stand still, the process noise
  being the agent's fading memory of where they are (the filter still adds it).  The draws are the
  same either way (the scene's process draws are zeroed), so the two are paired.
Gaze and k are known exactly: their true values are the prior mean's.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..choices import WORLD_MODELS
from ..model import layout
from ..model.parameters import Scene
from ..problem import EyeHandProblem

WORLD_KEYS = ("model", "prior_scale", "scene", "drift")
GATE_PAIRS = ((3, 4), (5, 6))  # uncertain-element indices (obstacle1, obstacle2), (obstacle3, obstacle4)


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


def _world_settings(world) -> tuple[str, float, np.ndarray | None, bool]:
    """(model, prior_scale, the fixed scene's 10 coordinates or None, drift), checked."""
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
    model = world.get("model") or ("independent" if scene is None else "scene")
    if model not in WORLD_MODELS:
        raise ValueError(f"world.model: expected one of {', '.join(WORLD_MODELS)}, got {model!r}")
    if (model == "scene") != (scene is not None):
        raise ValueError("world.scene: expected a scene exactly when world.model is scene"
                         f" (world.model {model}, world.scene {'set' if scene is not None else 'null'})")
    drift = world.get("drift", True)
    if not isinstance(drift, bool):
        raise ValueError(f"world.drift: expected true or false, got {drift!r}")
    return model, float(scale), None if scene is None else _fixed_scene(scene), drift


def initial_deviation(model: str, root: np.ndarray, marginal_sd: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The 14 true deviations from the prior mean of one world from its 14 standard-normal draws z.
    independent: root z (root root^T = the scaled prior covariance); rigid: z of each gate's first
    obstacle moves both (x and y each), scaled by the marginal standard deviations; nominal: 0."""
    if model == "nominal":
        return np.zeros_like(z)
    if model != "rigid":
        return root @ z
    shared = z.copy()
    for first, second in GATE_PAIRS:
        shared[2 * second:2 * second + 2] = z[2 * first:2 * first + 2]
    return marginal_sd * shared


def sample_worlds(problem: EyeHandProblem, trials: int, seed: int, world: Mapping | None = None,
                  first: int = 0) -> TrialWorlds:
    """T true worlds from the planner's prior (or `world`'s variant of it), see the module docstring:
    trials first, ..., first + T - 1 (a chunk of a larger sample is the same as its subset)."""
    trials = _check_trials(trials)
    if isinstance(first, bool) or not isinstance(first, (int, np.integer)) or first < 0:
        raise ValueError(f"first: expected an integer >= 0, got {first!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
    model, scale, fixed, drift = _world_settings(world)
    N, n_unc = problem.N, layout.N_UNCERTAIN
    covariance = scale * prior_covariance(problem)
    root, marginal_sd = _matrix_root(covariance), np.sqrt(np.diag(covariance))
    mean = problem.scene.initial_mean()
    x0 = np.tile(mean, (trials, 1))
    process = np.empty((trials, N, n_unc))
    observation = np.empty((trials, N, n_unc))
    unc = list(layout.UNCERTAIN_COORDS)
    index = np.arange(first, first + trials)
    for j, i in enumerate(index):
        rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(i),)))
        x0[j, unc] += initial_deviation(model, root, marginal_sd, rng.standard_normal(n_unc))
        process[j] = rng.standard_normal((N, n_unc))
        observation[j] = rng.standard_normal((N, n_unc))
    if fixed is not None:
        x0[:, layout.TARGET:] = fixed
    if not drift:
        process[:, :, 4:] = 0.0  # the target and obstacles' coordinates (the hands' are 0-3)
    return TrialWorlds(x0, process, observation, int(seed), index)


def zero_noise_worlds(problem: EyeHandProblem, trials: int = 1) -> TrialWorlds:
    """T worlds without noise: the true state starts at the prior mean and no draw is made, so every
    policy should reproduce the plan."""
    trials = _check_trials(trials)
    N, n_unc = problem.N, layout.N_UNCERTAIN
    x0 = np.tile(problem.scene.initial_mean(), (trials, 1))
    zeros = np.zeros((trials, N, n_unc))
    return TrialWorlds(x0, zeros, zeros.copy(), None, np.arange(trials))
