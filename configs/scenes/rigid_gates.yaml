# Rigid gates (correlated uncertainty, issue 12): each gate's two obstacles share a common uncertain
# offset, in the prior and in the process noise, so seeing one obstacle tells where its partner is.
# The total prior variance of each obstacle coordinate is the default's 1e-3 (std 0.03), nine tenths of it
# shared within the gate; the drift likewise (sigma_gate^2 + sigma_c^2 = the default sigma_c^2).
# Needs the full covariance (belief: full; the compact beliefs have no covariances).
# Wide gates (obstacles 0.10 apart, as in the paper's figure 1, midpoints as in the default): one fixation
# between them sees neither obstacle foveally, so where the gaze goes shows what the shared offset is worth.
# A cheaper grid (tau 0.04 s, N 75: still 3 s), and the search on the surrogate (the same scene with its
# correlations dropped, ~100x cheaper per solve) whose best plans are re-solved in the full belief, keep a
# solve at a few tens of seconds on a warm cache (README, correlated uncertainty).
# Solve: eyehand-solve --config configs/scenes/rigid_gates.yaml
# Compare with independent obstacles (same variances): eyehand-sweep sweeps/correlated.yaml (then report)
belief: full
horizon:
  tau: 0.04
  N: 75
model:
  sigma_c: 3.16e-4           # independent drift of each obstacle and the target (std per sqrt(s))
  sigma_gate: 9.49e-4        # shared drift of a gate's two obstacles: sigma_gate^2 = 0.9 * 0.001^2
prior:
  obstacle_variance: 1.0e-4  # independent part of each obstacle coordinate's variance
  gate_offset_variance: 9.0e-4  # shared by the two obstacles of a gate
scene:
  gates:
    left: [[0.39, 0.7], [0.49, 0.7]]
    right: [[0.60, 0.4], [0.70, 0.4]]
search:
  surrogate: true
