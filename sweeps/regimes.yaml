# The parameter regimes of section 4 (configs/regimes/*.yaml) with their references: the default
# config, and scene 03 (gates off the hands' straight paths) for the two obstacle-weight regimes.
#   eyehand-sweep sweeps/regimes.yaml --out runs/regimes
#   eyehand-sweep report runs/regimes --docs                 (the regimes table; rules in studies/regimes.py)
job: solve
configs:
  - ../configs/default.yaml
  - {name: scene_03, path: ../configs/scenes/03_right_first_low_right.yaml}
  - ../configs/regimes/sigma_h_zero.yaml
  - ../configs/regimes/sigma_c_zero.yaml
  - ../configs/regimes/sigma_c_large.yaml
  - ../configs/regimes/sigma_h_pursuit.yaml
  - ../configs/regimes/sigma_h_pursuit_latency.yaml
  - ../configs/regimes/small_sigma_p.yaml
  - ../configs/regimes/small_sigma_o.yaml
  - ../configs/regimes/large_obstacle_weight.yaml
  - ../configs/regimes/small_obstacle_weight.yaml
  - ../configs/regimes/small_target_weight.yaml
report: regimes
