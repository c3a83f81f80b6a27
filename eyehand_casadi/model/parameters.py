"""The model's parameters, in one place, with the units they are meant in.

Every value comes from the packaged config (eyehand_casadi/data/default.yaml, overridden by the
user's): the dataclasses have no defaults, so there is one home per value.

Units: positions in scene widths (the scene is about the unit square), time in seconds.
Noise parameters are rates, so that plans do not depend on the time step tau (docs/model.md):
- process noise: sigma_h, sigma_c are standard deviations per sqrt(second); one step of length
  tau adds variance sigma^2 * tau (the Brownian scaling Q = tau q^T q of section 2.2);
- observation noise: sigma_o, sigma_p and the post-saccadic amplitude are noise densities
  (variance x second); one step's observation has variance density / tau, so the information
  gathered per second of fixation does not depend on tau.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import layout

# Choice lists of the model's options, defined once (the config schema imports them).
LATENCY_MODELS = ("paper", "gaussian")
LATENCY_NORMS = ("paper", "shifted")
PROPRIOCEPTIVE_CAPS = ("fusion", "none")
OBSERVATION_NOISES = ("mean", "expected")


@dataclass(frozen=True)
class ModelParameters:
    # Time step (s).
    tau: float
    # Eq. 5: latency k' = tau + k / (1 + alpha_k |a_e|) ("paper"), or the smooth "gaussian" reset.
    latency_model: str
    latency_speed: float  # gaussian: eye speed (scene widths/s) at which k decays at latency_rate
    latency_rate: float  # gaussian: decay rate of k (1/s) while the eye moves at latency_speed
    alpha_k: float
    norm_eps: float  # smooth |a_e| = sqrt(a.a + eps^2)
    latency_norm: str  # "paper": sqrt(a.a+eps^2); "shifted": that minus eps (0 at rest)
    # Process noise (std per sqrt(s)).
    sigma_h: float
    sigma_c: float
    # Shared offsets (std per sqrt(s)) of each gate's two obstacles and of the whole scene relative
    # to the hands (correlated process noise; > 0 needs the full belief).
    sigma_gate: float
    sigma_scene: float
    # Eq. 6: foveation.
    sigma_o: float
    eta: float
    l_d: float
    distance_eps: float  # smooth |s_* - s_e|
    # Eq. 7: post-saccadic perceptual delay.
    delay_amplitude: float
    mu: float
    l_k: float
    # Proprioception and how it caps vision for the hands (eq. 8, read as a cap, docs/model.md).
    sigma_p: float
    proprioceptive_cap: str  # "fusion": 1/(1/sigma_p + 1/v); "none": vision only
    # W of the belief update: "mean" W(mean) (the paper's EKF), "expected" E_b[W] (issue 21).
    observation_noise: str
    # Costs (eq. 9 and the terminal cost), see costs.py for the tau scaling.
    action_weight: float
    eye_action_weight: float
    obstacle_weight: float
    obstacle_variance: float  # fixed obstacle-size variance added to the density
    obstacle_substeps: int
    gate_weight: float  # expected cost of crossing a gate's line outside its obstacles
    target_weight: float
    gate_margin: float  # distance from each obstacle centre the gate cost asks a crossing to keep (0: the centres)

    def action_weights(self) -> np.ndarray:
        """Diagonal of M in eq. 9: hands 1, eye 0.01 (paper), times the action weight."""
        e = self.eye_action_weight
        return self.action_weight * np.array([1.0, 1.0, 1.0, 1.0, e, e])


@dataclass(frozen=True)
class Scene:
    """Start positions and the scene's elements (means of the prior), and the prior variances."""

    hand1_start: tuple[float, float]
    hand2_start: tuple[float, float]
    gaze_start: tuple[float, float]
    target: tuple[float, float]
    obstacles: tuple[tuple[float, float], ...]  # 4: left gate (1, 2), right gate (3, 4)
    k0: float
    prior_hand_variance: float
    prior_target_variance: float
    prior_obstacle_variance: float
    # Variances of the shared offsets in the prior (correlations; > 0 needs the full belief).
    prior_gate_offset_variance: float
    prior_scene_offset_variance: float

    def initial_mean(self) -> np.ndarray:
        """The 17-vector of the prior mean, in layout.STATE_NAMES order."""
        m = [*self.hand1_start, *self.hand2_start, *self.gaze_start, self.k0, *self.target]
        for ob in self.obstacles:
            m.extend(ob)
        return np.asarray(m, dtype=float)

    def initial_variances(self) -> np.ndarray:
        """The 14 prior variances, in layout.VARIANCE_NAMES order (isotropic per element)."""
        v = [self.prior_hand_variance] * 4 + [self.prior_target_variance] * 2
        v += [self.prior_obstacle_variance] * 8
        return np.asarray(v, dtype=float)

    def initial_covariance(self) -> np.ndarray:
        """The 14 x 14 prior covariance: the independent variances plus the shared offsets'."""
        return np.diag(self.initial_variances()) + layout.shared_offset_covariance(
            self.prior_gate_offset_variance, self.prior_scene_offset_variance)

    @property
    def correlated(self) -> bool:
        return self.prior_gate_offset_variance > 0 or self.prior_scene_offset_variance > 0
