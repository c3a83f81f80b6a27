# Uncertain registration (correlated uncertainty, issue 12): target and obstacles share a common uncertain
# offset relative to the hands, as when the display's registration to the hands is uncertain.  Seeing any
# element of the scene tells where all the others are (relative to the hands).
# Half of each scene element's prior variance (the default's 1e-3) is the shared offset.
# Needs the full covariance (belief: full); the search runs on the surrogate (correlations dropped) and
# re-solves its best plans in full, as in rigid_gates.yaml.
# Solve: eyehand-solve --config configs/scenes/scene_offset.yaml
belief: full
horizon:
  tau: 0.04
  N: 75
prior:
  target_variance: 5.0e-4
  obstacle_variance: 5.0e-4
  scene_offset_variance: 5.0e-4
model:
  sigma_c: 7.07e-4
  sigma_scene: 7.07e-4
search:
  surrogate: true
