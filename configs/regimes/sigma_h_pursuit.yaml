# Regime (paper, section 4.2): process noise on the hands, sigma_h > 0.
# Paper: "when the hands are subject to process noise, the eye performs smooth pursuit, following
# each hand along its path as it approaches the obstacles."
# The hands drift (sigma_h 0.01 instead of 0.001) and proprioception is weaker (sigma_p 1e-4
# instead of 1e-5), so that seeing a hand is worth something.  The default latency_speed (0.3)
# blinds the eye while it follows a hand; sigma_h_pursuit_latency.yaml lifts that.
model:
  sigma_h: 0.01
  sigma_p: 1.0e-4
