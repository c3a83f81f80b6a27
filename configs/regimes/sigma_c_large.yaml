# Regime (paper, section 4.2), the counterpart of sigma_c_zero.yaml: process noise on the target and
# obstacles, sigma_c = 0.01 (the value before tuning).
# Paper: "applying process noise to the static scene elements causes the eye's gaze to remain fixed
# on the obstacles until the hand passed through the obstacle pair".
model:
  sigma_c: 0.01              # default 0.001
