# Regime (paper, section 4.2): no process noise on the target and the obstacles, sigma_c = 0.
# Paper: "when the obstacles are not subject to noise, the eye's gaze shifts preemptively (before
# the hand reaches the obstacles), as the required disambiguation took place and there is no risk
# of accumulating new uncertainty."  Compare with sigma_c_large.yaml.
model:
  sigma_c: 0.0               # default 0.001
