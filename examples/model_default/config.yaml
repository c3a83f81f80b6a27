solver:
  max_iterations: 300
  max_wall_s: 600.0
  tol_expected: 1.0e-16
  tol_cost: 1.0e-10
  tol_grad: 1.0e-10
  regularization: quu
  name: ddp
  backend: compiled
  verbose: 1
nlp:
  max_iter: 1000
  max_wall_s: 600.0
  tol: 1.0e-09
  verbose: false
  codegen: false
  warm_start: null
codegen:
  enabled: true
  compile_full: false
seed: 0
horizon:
  tau: 0.005
  N: 600
  refine_levels: 0
  refine_lead_tol_s: 0.01
  refine_cost_tol: 0.001
  refine_carry_within: 0.003
belief: isotropic
model:
  latency_model: gaussian
  latency_speed: 0.3
  latency_rate: 50.0
  alpha_k: 1000.0
  norm_eps: 1.0e-05
  latency_norm: shifted
  sigma_h: 0.001
  sigma_c: 0.001
  sigma_gate: 0.0
  sigma_scene: 0.0
  sigma_o: 0.0005
  eta: 0.035
  l_d: 0.005
  distance_eps: 0.0001
  delay_amplitude: 0.0005
  mu: 0.15
  l_k: 0.03
  sigma_p: 1.0e-05
  proprioceptive_cap: fusion
  observation_noise: mean
cost:
  action_weight: 1.0
  eye_action_weight: 0.01
  obstacle_weight: 0.05
  obstacle_variance: 8.0e-06
  obstacle_substeps: 2
  gate_weight: 1.0
  target_weight: 1500.0
  gate_margin: 0.0
scene:
  hand1_start:
  - 0.25
  - 0.05
  hand2_start:
  - 0.75
  - 0.05
  gaze_start:
  - 0.5
  - 0.5
  target:
  - 0.5
  - 0.9
  gates:
    left:
    - - 0.42
      - 0.7
    - - 0.46
      - 0.7
    right:
    - - 0.63
      - 0.4
    - - 0.67
      - 0.4
  obstacle_size: 0.012
  k0: 1.0
prior:
  hand_variance: 1.0e-05
  target_variance: 0.001
  obstacle_variance: 0.001
  gate_offset_variance: 0.0
  scene_offset_variance: 0.0
compare:
  cost_rel: 1.0e-06
  controls: 0.0001
  states: 0.0001
  kkt_primal: 1.0e-06
  kkt_dual: 0.0001
search:
  enabled: true
  include_plain: true
  orders:
  - - first_gate
    - second_gate
    - target
  - - second_gate
    - first_gate
    - target
  lead_times_s:
  - 1.3
  - 1.0
  - 0.7
  target_delays_s:
  - -0.3
  - -0.15
  - 0.0
  min_dwell_s: 0.2
  saccade_s: 0.06
  routes:
  - - through
    - through
  - - straight
    - straight
  - - left
    - right
  - - right
    - left
  refine_plans: 1
  refine_steps_s:
  - 0.32
  - 0.16
  - 0.08
  - 0.04
  refine_max_solves: 48
  init: null
  surrogate: false
  surrogate_plans: 3
  workers: 0
  executor: local
simulate:
  trials: 1000
  policy: gate_feedback
  replan_every: 60
  workers: 0
  executor: local
world:
  model: rigid
  drift: false
  prior_scale: 1.0
  scene: null
recordings:
  detection: ivt
  velocity_threshold_deg_s: 30.0
  dispersion_threshold_deg: 1.0
  min_fixation_s: 0.05
  velocity_method: smooth
  rate_tolerance: 0.01
  scene_margin: 0.1
  bootstrap: 2000
  confidence: 0.95
fit:
  trials: 0
  statistics:
  - order
  - right_gate
  - left_gate
  - target
  - hand1
  - hand2
  - lead
  grid: 9
  max_evaluations: 60
  step: 0.02
  gaze_noise_deg: 0.1
  hand_noise: 0.001
  search: false
  compile: false
  workers: 0
  executor: local
output:
  dir: /tmp/example/model_default_main
  figures: true
  formats:
  - png
  animate: false
  animation_format: gif
