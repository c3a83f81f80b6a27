"""The model's parameters, in one place, with the units they are meant in.

Units: positions in scene widths (the scene is about the unit square), time in seconds.
Noise parameters are rates, so that plans do not depend on the time step tau (MODEL.md):
- process noise: sigma_h, sigma_c are standard deviations per sqrt(second); one step of length
  tau adds variance sigma^2 * tau (the Brownian scaling Q = tau q^T q of section 2.2);
- observation noise: sigma_o, sigma_p and the post-saccadic amplitude are noise densities
  (variance x second); one step's observation has variance density / tau, so the information
  gathered per second of fixation does not depend on tau.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ModelParameters:
    # Time step (s).
    tau: float
    # Eq. 5: latency k' = tau + k / (1 + alpha_k |a_e|) ("paper"), or the smooth "gaussian" reset.
    latency_model: str = "paper"
    latency_speed: float = 1.0      # gaussian: eye speed (scene widths/s) at which k is reset
    alpha_k: float = 1000.0
    norm_eps: float = 1e-5          # smooth |a_e| = sqrt(a.a + eps^2)
    latency_norm: str = "shifted"   # "paper": sqrt(a.a+eps^2); "shifted": that minus eps (0 at rest)
    # Process noise (std per sqrt(s)).
    sigma_h: float = 0.02
    sigma_c: float = 0.01
    # Eq. 6: foveation.
    sigma_o: float = 0.004
    eta: float = 0.035
    l_d: float = 0.005
    distance_eps: float = 1e-4      # smooth |s_* - s_e|
    # Eq. 7: post-saccadic perceptual delay.
    delay_amplitude: float = 0.004
    mu: float = 0.150
    l_k: float = 0.030
    # Proprioception and how it caps vision for the hands (eq. 8, read as a cap, MODEL.md).
    sigma_p: float = 0.0005
    proprioceptive_cap: str = "fusion"  # "fusion": 1/(1/sigma_p + 1/v); "none": vision only
    # Costs (eq. 9 and the terminal cost), see costs.py for the tau scaling.
    action_weight: float = 1.0
    eye_action_weight: float = 0.01
    obstacle_weight: float = 0.05
    obstacle_variance: float = 4e-4   # fixed obstacle-size variance added to the density
    obstacle_substeps: int = 2
    target_weight: float = 100.0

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
    k0: float = 1.0
    prior_hand_variance: float = 1e-5
    prior_target_variance: float = 1e-3
    prior_obstacle_variance: float = 1e-3
    extra: dict = field(default_factory=dict)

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
