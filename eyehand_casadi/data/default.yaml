# eyehand-casadi default configuration: the experiment's scene of figure 1 (Erez et al. 2011).
# Units: positions in scene widths (the scene is the unit square, x to the right, y up),
# time in seconds.  Every key is validated on load; `--set section.key=value` overrides any key.

seed: 0                      # seeds every random choice (search jitter, tests' random guesses)

horizon:
  tau: 0.02                  # time step (s); the paper does not give it. 20 ms resolves the 150 ms post-saccadic delay in 7 steps
  N: 150                     # steps; N * tau = 3 s, the experiment's movement time (section 5)

belief: isotropic            # isotropic (7 variances) | diagonal (14) | full (105, the general EKF); all exact here (MODEL.md)

model:
  # Latency k, time since the last saccade.  paper: eq. 5, k' = tau + k / (1 + alpha_k |a_e|)
  # gaussian: k' = tau + k exp(-|a_e|^2 / (latency_speed tau)^2), same regimes, bounded curvature
  latency_model: gaussian    # paper's form keeps DDP regularised at lambda ~1e4 in the saccadic basin and unconverged after 300 iterations (README)
  latency_speed: 1.0         # gaussian: eye speed (scene widths/s, ~45 deg/s) that resets k; the saccade threshold of the analysis
  alpha_k: 1000.0            # paper's value
  norm_eps: 1.0e-5           # smoothing of |a_e| = sqrt(a.a + eps^2); small so vision settles at a fixation (MODEL.md)
  latency_norm: shifted      # paper: sqrt(a.a+eps^2) | shifted: minus eps, exactly 0 at rest so k grows by tau per still step
  # Process noise, std per sqrt(second): one step adds variance sigma^2 * tau
  sigma_h: 0.02              # hands; not given by the paper. Chosen so a hand drifts ~0.035 in 3 s unobserved, about a gate half-width
  sigma_c: 0.01              # target and obstacles; not given. Smaller than sigma_h: the scene is static, noise only models memory decay
  # Eq. 6: foveation g = sigma_o (0.5 + d~ / (2 sqrt(d~^2+1))), d~ = (d - eta) / l_d
  sigma_o: 0.004             # peripheral observation noise density (variance x s); not given. Peripheral vision alone leaves obstacle std ~0.02
  eta: 0.035                 # paper: fovea radius, 7% of the scene width
  l_d: 0.005                 # paper
  distance_eps: 1.0e-4       # smoothing of the gaze-element distance
  # Eq. 7: post-saccadic delay kd = amplitude (0.5 + t~ / (2 sqrt(t~^2+1))), t~ = (mu - k) / l_k
  delay_amplitude: 0.004     # paper's 1000 blinds the eye for the whole trial (MODEL.md); on the scale of sigma_o instead
  mu: 0.150                  # paper (s)
  l_k: 0.030                 # paper (s)
  # Eq. 8: proprioception caps the hands' observation noise
  sigma_p: 0.0005            # proprioceptive noise density; not given. Hands are known ~5x better than peripheral vision gives
  proprioceptive_cap: fusion # fusion: 1/(1/sigma_p + 1/vision), the smooth Bayes-optimal cap | none: vision only

cost:
  action_weight: 1.0         # scale of a^T M a (eq. 9); the cost is the integral of velocity^T M velocity
  eye_action_weight: 0.01    # paper: M assigns 0.01 to the eye's displacement
  obstacle_weight: 0.05      # w_obs on the expected collision density integrated over time; not given
  obstacle_variance: 4.0e-4  # obstacle size as a variance (std 0.02) added to the density so it stays bounded
  obstacle_substeps: 2       # obstacle cost evaluated at this many points per step (guards against tunnelling)
  target_weight: 100.0       # w_T on E|hand - target|^2 at the end; large enough that the residual is ~0 (section 4.1)

scene:
  hand1_start: [0.35, 0.05]  # left hand, bottom
  hand2_start: [0.65, 0.05]  # right hand, bottom
  gaze_start: [0.5, 0.5]     # subjects fixate the screen centre before a trial (section 5)
  target: [0.5, 0.9]         # top centre
  gates:                     # each gate: its two obstacles, side by side; the hand passes between them
    left: [[0.25, 0.6], [0.35, 0.6]]   # reached second (higher up)
    right: [[0.65, 0.4], [0.75, 0.4]]  # reached first, as in figure 1
  obstacle_size: 0.02        # obstacle half-width, for drawing and the overlap check
  k0: 1.0                    # time since the last saccade at the start (s): settled, well past mu

prior:                       # initial belief variances (per coordinate)
  hand_variance: 1.0e-5      # hands known well (proprioception)
  target_variance: 1.0e-3    # std 0.03: peripheral vision
  obstacle_variance: 1.0e-3  # std 0.03

solver:
  name: ddp                  # ddp | ilqr | ipopt | fatrop
  max_iterations: 300
  tol_cost: 1.0e-10          # relative cost change
  tol_grad: 1.0e-6           # normalised feed-forward size
  regularization: quu        # quu | vxx (Levenberg-Marquardt)
  verbose: 1                 # 0 silent, 1 iteration table, 2 more

nlp:                         # the multiple-shooting NLP (--solver ipopt|fatrop, eyehand-compare)
  max_iter: 1000             # cold Ipopt needs ~800 iterations in the saccadic basin (README, solver notes)
  tol: 1.0e-9
  codegen: false             # JIT-compile the NLP's functions to C (3-5 s compile, ~3x faster iterations)
  warm_start: null           # a solution.npz to start from (its controls, states and costates as multipliers)
  verbose: false             # print the solver's own iteration table

compare:                     # eyehand-compare: tolerances of the verdict `agree`
  cost_rel: 1.0e-6           # |J_ddp - J_nlp| / max(1, |J_ddp|)
  controls: 1.0e-4           # max |u_ddp - u_nlp|
  states: 1.0e-4             # max |x_ddp - x_nlp|
  kkt_primal: 1.0e-6         # NLP constraint residual at the DDP solution
  kkt_dual: 1.0e-4           # NLP Lagrangian gradient at the DDP solution with its costates as multipliers

search:                      # outer search over gaze schedules (local solvers keep the saccade timing of their guess)
  enabled: true
  include_plain: true        # also solve from the still-gaze guess (the trap's basin), for comparison
  orders:                    # gaze orders tried; tokens: first_gate, second_gate, left_gate, right_gate, target
    - [first_gate, second_gate, target]
    - [second_gate, first_gate, target]
  lead_times_s: [0.6, 0.3]   # gaze enters a gate this long before its hand reaches it (on the guess)
  target_delays_s: [0.1]     # gaze jumps to the target this long after the last gate's hand passed
  min_dwell_s: 0.2           # at least this long between two jumps of a guess
  workers: 0                 # processes; 0: all cores

codegen:
  enabled: true              # generate C for the derivatives, compile and load it back
  compiler: cc
  flags: "-O2"               # measured (README, scripts/codegen_flags.py): -O2 evaluates 1.5x faster than -O1 for about the same compile time
  flags_full: "-O0"          # for belief: full, whose generated file is 31 MB: 2.5 min to compile at -O0, over 15 min at -O1
  cache_dir: null            # null: $XDG_CACHE_HOME/eyehand-casadi or ~/.cache/eyehand-casadi

output:
  dir: null                  # null: runs/<config name>-<timestamp>
  figures: true
  formats: [png]             # png and/or pdf
  animate: false             # write the animation (GIF; MP4 when ffmpeg is on PATH and animation_format is mp4)
  animation_format: gif
