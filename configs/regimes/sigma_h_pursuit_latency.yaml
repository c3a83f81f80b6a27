# Regime (paper, section 4.2): sigma_h > 0 as in sigma_h_pursuit.yaml, and vision kept during slow
# eye movement: latency_speed 1.0 (the value before tuning, ~45 deg/s) instead of 0.3, so that an eye
# following a hand at ~0.3 scene widths/s still sees (with 0.3 it is as blind as in a saccade).
# Paper: "the eye performs smooth pursuit, following each hand along its path as it approaches the
# obstacles."  The baseline of small_sigma_p.yaml.
model:
  sigma_h: 0.01
  sigma_p: 1.0e-4
  latency_speed: 1.0
