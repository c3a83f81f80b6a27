# Regime (paper, section 4.2): no process noise on the hands, sigma_h = 0.
# Paper: "When the hands are not subject to process noise, the eye only looks at the obstacles."
# Everything else is the default config.  Solve all regimes: python scripts/solve_regimes.py
model:
  sigma_h: 0.0               # default 0.001
