# eyehand-casadi default configuration: the experiment's scene of figure 1 (Erez et al. 2011).
# Units: positions in scene widths (the scene is the unit square, x to the right, y up),
# time in seconds.  Every key is validated on load; `--set section.key=value` overrides any key.

seed: 0                      # seeds every random choice (search jitter, tests' random guesses, eyehand-simulate's worlds)

horizon:
  tau: 0.02                  # time step (s); the paper does not give it. 20 ms resolves the 150 ms post-saccadic delay in 7 steps
  N: 150                     # steps; N * tau = 3 s, the experiment's movement time (section 5)
  # eyehand-solve refines the search's plans to convergence in the step (docs/convergence.md): the best plan and the near-optimal
  # band re-solved at tau/2, tau/4, ... (N doubled each time) until the leads move by < refine_lead_tol_s and the cost by
  # < refine_cost_tol between the last two levels. 0: the search's step alone (no refinement)
  refine_levels: 3           # at most this many halvings (tau 0.0025 s). Default scene (docs/convergence.md): the reported plan meets the
                             # rule at tau 0.005 (its cost moved 0.07%, its leads < 0.01 s from 0.01), within 0.02% and 0.001 s of tau 0.0025;
                             # the search's best at 0.02 moved 0.42%, 0.19%, 0.10% per halving, its right lead 0.025 s from 0.01 to 0.005
  refine_lead_tol_s: 0.01    # the leads' tolerance between two levels (s)
  refine_cost_tol: 1.0e-3    # the cost's, relative
  refine_carry_within: 3.0e-3 # after a level (not the last), only the band's plans within this of its best cost go to the next
                             # one (level 0's band always goes whole). 1: all (docs/convergence.md, "What it costs")

belief: isotropic            # isotropic (7 variances) | diagonal (14) | full (105, the general EKF); all exact here (docs/model.md)

model:
  # Latency k, time since the last saccade.  paper: eq. 5, k' = tau + k / (1 + alpha_k |a_e|)
  # gaussian: dk/dt = 1 - r k, r = latency_rate (|a_e| / (tau latency_speed))^2, stepped k' = tau + k exp(-r tau)
  latency_model: gaussian    # paper's form keeps DDP regularised at lambda ~1e4 in the saccadic basin and unconverged after 300 iterations (README)
  latency_speed: 0.3         # gaussian: eye speed (scene widths/s) that resets k. Tuned (was 1.0, ~45 deg/s): at 1.0 the eye glided to a
                             # near gate at 0.5 sw/s (k kept, vision kept) instead of a saccade; 0.3 (~13 deg/s) makes every relocation a
                             # saccade. Cost: following a hand (~0.3 sw/s) now blinds, so no smooth pursuit (README, regimes)
  latency_rate: 50.0         # gaussian: decay rate of k (1/s) while the eye moves at latency_speed, so that the reset does
                             # not depend on tau; 50/s = 1/tau at tau 0.02 s, the per-step reset of earlier versions
  alpha_k: 1000.0            # paper's value
  norm_eps: 1.0e-5           # smoothing of |a_e| = sqrt(a.a + eps^2); small so vision settles at a fixation (docs/model.md)
  latency_norm: shifted      # paper: sqrt(a.a+eps^2) | shifted: minus eps, exactly 0 at rest so k grows by tau per still step
  # Process noise, std per sqrt(second): one step adds variance sigma^2 * tau
  sigma_h: 0.001             # hands; not given. Tuned (was 0.02): with 0.02 the gaze waits on each gate until its hand has passed (lead
                             # ~0.02 s) and the hands rush through the gates (1.4x their mean speed); with 0.001 the hands stay known well
                             # enough that the eye need not watch them (paper sec. 4.2: sigma_h > 0 -> the eye follows the hands)
  sigma_c: 0.001             # target and obstacles; not given. Tuned (was 0.01) as the paper says (sec. 5): with 0.005-0.01 the gaze stays on a
                             # gate until its hand passes (lead 0.01-0.03 s); with 0.001 a seen obstacle stays known and the gaze leaves ~0.2 s early
  # Shared offsets (correlated uncertainty; > 0 needs belief: full, a config error otherwise), std per sqrt(second):
  sigma_gate: 0.0            # each gate's two obstacles drift together (a rigid gate), added to sigma_c's independent drift
  sigma_scene: 0.0           # target and obstacles drift together relative to the hands (the display's registration)
  # Eq. 6: foveation g = sigma_o (0.5 + d~ / (2 sqrt(d~^2+1))), d~ = (d - eta) / l_d
  sigma_o: 5.0e-4            # peripheral observation noise density (variance x s); not given. Tuned (was 0.004) with the gate width: a ~1 s
                             # fixation between two obstacles 0.04 apart (g ~ 0.03 sigma_o for each) brings them to std ~0.004, while
                             # peripheral vision alone leaves std ~0.015, too vague to pass between them (the still eye's plan costs ~4x)
  eta: 0.035                 # paper: fovea radius, 7% of the scene width
  l_d: 0.005                 # paper
  distance_eps: 1.0e-4       # smoothing of the gaze-element distance
  # Eq. 7: post-saccadic delay kd = amplitude (0.5 + t~ / (2 sqrt(t~^2+1))), t~ = (mu - k) / l_k
  delay_amplitude: 5.0e-4    # paper's 1000 blinds the eye for the whole trial (docs/model.md); kept equal to sigma_o (was 0.004 = the old sigma_o):
                             # for mu = 150 ms after a saccade vision is no better than peripheral
  mu: 0.150                  # paper (s)
  l_k: 0.030                 # paper (s)
  # Eq. 8: proprioception caps the hands' observation noise
  sigma_p: 1.0e-5            # proprioceptive noise density; not given. Tuned (was 5e-4) with sigma_h: hands known to std ~0.002 without
                             # looking, so passing a gate needs the obstacles seen, not the hand (paper sec. 4.2: small sigma_p -> no pursuit)
  proprioceptive_cap: fusion # fusion: 1/(1/sigma_p + 1/vision), the smooth Bayes-optimal cap | none: vision only
  observation_noise: mean    # W of the belief update (planner and trials' EKF): mean: W at the belief's mean (the paper's EKF) |
                             # expected: E_b[W], eq. 6-8 averaged over the belief (a closed form, docs/model.md): a nearly
                             # consistent filter (NEES 12.9 against 13.7-14.3; mean's 19) and more successes (0.581 against 0.478,
                             # converged step, 1000 rigid worlds), but its plan's leads are 0.04-0.05 s (mean's 0.20 / 0.14 s, the
                             # paper's ~0.2 s) and do not converge in the step by tau 0.0025 s: mean stays the default (docs/model.md)

cost:
  action_weight: 1.0         # scale of a^T M a (eq. 9); the cost is the integral of velocity^T M velocity
  eye_action_weight: 0.01    # paper: M assigns 0.01 to the eye's displacement
  obstacle_weight: 0.05      # w_obs on the expected collision density integrated over time; not given
  obstacle_variance: 8.0e-6  # obstacle size as a variance added to the density so it stays bounded. Tuned (was 4e-4, std 0.02) with the gate:
                             # std 0.003, so a hand midway between two seen obstacles 0.04 apart is ~4 std of the hand-obstacle difference
                             # from each (cheap to pass), with unseen ones (std ~0.015) ~1: seeing a gate is what makes it passable
  obstacle_substeps: 2       # obstacle and gate costs evaluated at this many points per step (guards against tunnelling)
  gate_weight: 1.0           # the task's instruction, pass between your gate's obstacles (a model extension): cost of
                             # the probability, under the belief, that a hand crosses its gate's line outside the two
                             # obstacles (README, the gate cost). 0: eq. 9 alone, and hands go around a gate when cheaper
  target_weight: 1500.0      # w_T on E|hand - target|^2 at the end. Tuned (was 100; the residual is ~0 from ~10 on, sec. 4.1): the weight
                             # also prices the target's variance, i.e. how early the gaze must reach the target; at 100 it stayed on the
                             # second gate until its hand passed (lead 0.03 s), at 500-1500 it leaves 0.15-0.3 s before, as in the paper
  gate_margin: 0.0           # the gate cost's segment keeps this far from each obstacle centre; 0: the centres (the segment
                             # +-0.02 wide); scene.obstacle_size (0.012): the free gap the trials judge (docs/results/closed-loop.md)

scene:
  hand1_start: [0.25, 0.05]  # left hand, bottom. Was [0.35, 0.05]: moved out so that each gate lies on its hand's straight path
  hand2_start: [0.75, 0.05]  # right hand, bottom. Was [0.65, 0.05]
  gaze_start: [0.5, 0.5]     # subjects fixate the screen centre before a trial (section 5)
  target: [0.5, 0.9]         # top centre
  gates:                     # each gate: its two obstacles, side by side; the hand passes between them
    left: [[0.42, 0.7], [0.46, 0.7]]   # reached second (higher up). Was [[0.25, 0.6], [0.35, 0.6]]
    right: [[0.63, 0.4], [0.67, 0.4]]  # reached first, as in figure 1. Was [[0.65, 0.4], [0.75, 0.4]]
    # Gates tuned: 0.04 apart (was 0.1) so one fixation between the obstacles sees both (each 0.02 from the gaze, inside
    # the fovea eta = 0.035; 0.1 apart the gaze fixated each obstacle in turn), midpoints on the straight lines from
    # the hands to the target (nothing in the cost makes a hand pass between its obstacles: an off-path gate is passed
    # outside), the right gate at y 0.4 (hand there at ~1.2 s, time to look first) and the left at 0.7 (~2.3 s, so the
    # gaze can leave it for the target before the hand arrives)
  obstacle_size: 0.012       # obstacle half-width, for drawing and the overlap check (was 0.02; the centres are 0.04 apart)
  k0: 1.0                    # time since the last saccade at the start (s): settled, well past mu

prior:                       # initial belief variances (per coordinate)
  hand_variance: 1.0e-5      # hands known well (proprioception): std 0.003; proprioception brings it to its steady state ~3e-6 in ~1 s
  target_variance: 1.0e-3    # std 0.03: peripheral vision
  obstacle_variance: 1.0e-3  # std 0.03
  gate_offset_variance: 0.0  # variance of an offset shared by each gate's two obstacles (a rigid gate: seeing one obstacle tells
                             # where its partner is); > 0 needs belief: full. configs/scenes/rigid_gates.yaml
  scene_offset_variance: 0.0 # variance of an offset shared by target and obstacles relative to the hands (uncertain registration
                             # of the display); > 0 needs belief: full. configs/scenes/scene_offset.yaml

solver:
  name: ddp                  # ddp | ilqr | ipopt | fatrop
  backend: compiled          # compiled: the whole DDP iteration in generated C (README, Benchmarks) | numpy: the readable reference
  verbose: 1                 # 0 silent, 1 iteration table, 2 more
  # Numerics, with their defaults and meaning in DDPOptions (eyehand_casadi/solvers/common.py), same names:
  # max_iterations, tol_expected, tol_cost, tol_grad, regularization (quu | vxx)

nlp:                         # the multiple-shooting NLP (--solver ipopt|fatrop, eyehand-compare)
  codegen: false             # JIT-compile the NLP's functions to C (3-5 s compile, ~3x faster iterations)
  warm_start: null           # a solution.npz to start from (its controls, states and costates as multipliers)
  # Numerics, with their defaults in NLPOptions (eyehand_casadi/solvers/nlp.py), same names: max_iter, tol,
  # verbose (print the solver's own iteration table)

compare:                     # eyehand-compare: tolerances of the verdict `agree`
  cost_rel: 1.0e-6           # |J_ddp - J_nlp| / max(1, |J_ddp|)
  controls: 1.0e-4           # max |u_ddp - u_nlp|
  states: 1.0e-4             # max |x_ddp - x_nlp|
  kkt_primal: 1.0e-6         # NLP constraint residual at the DDP solution
  kkt_dual: 1.0e-4           # NLP Lagrangian gradient at the DDP solution with its costates as multipliers

search:                      # the outer search for the task's optimum (README, the search): local solvers keep the shape of their guess
  enabled: true
  include_plain: true        # also solve from the still-gaze guess (the trap's basin), for comparison
  orders:                    # stage 1, gaze orders tried; tokens: first_gate, second_gate, left_gate, right_gate, target
    - [first_gate, second_gate, target]
    - [second_gate, first_gate, target]
  lead_times_s: [1.3, 1.0, 0.7]  # stage 1: gaze enters a gate this long before its hand reaches it (on the guess)
  target_delays_s: [-0.3, -0.15, 0.0]  # stage 1: gaze moves to the target this long after the last gate's hand passed
  min_dwell_s: 0.2           # at least this long between two jumps of a guess
  saccade_s: 0.06            # a guess's gaze moves between two points in this long (minimum-jerk), the same at any tau
  routes:                    # stage 2: hand routes [left hand, right hand] tried with the best schedule: through the gate,
    - [through, through]     # straight to the target, or around the gate on its left / right
    - [straight, straight]
    - [left, right]
    - [right, left]
  refine_plans: 1            # stage 3: the jump times of this many best plans (one per order and routes) are optimised.
                             # Was 2: on 23 scenes (12 shipped, default, 10 random) the second plan's pattern search never gave the
                             # reported result (22 the same plan to every digit, one another member of the band, -0.004 %), and cost
                             # ~1/5 of the whole default (docs/convergence.md)
  refine_steps_s: [0.32, 0.16, 0.08, 0.04]  # stage 3: pattern-search steps of a jump time, coarse to fine. Was [..., 0.02]: a step of
                             # one search step tunes the step-quantised timing that the refinement (horizon.refine_levels) re-optimises;
                             # without it the default scene's refined result is the same (docs/convergence.md); without 0.04 too,
                             # scene 04's is 0.13 % dearer. With refine_levels 0, add 0.02 for the single-step search of before
  refine_max_solves: 48      # stage 3: at most this many local solves per plan refined
  init: null                 # a solution.npz (or .npz with controls [N, 6]) added as a start
  surrogate: false           # belief full: run the three stages on the scene with its correlations dropped (isotropic
                             # belief, each coordinate's marginal variance; ~100x cheaper solves), then re-solve its best
                             # plans in the full belief, warm-started (README, correlated uncertainty)
  surrogate_plans: 3         # how many of the surrogate's best plans (one per order and routes) are re-solved in full
  workers: 0                 # processes; 0: all cores
  executor: local            # where the starts run: local (forked processes, `workers`) or dask (the cluster named by
                             # --scheduler or $EYEHAND_SCHEDULER, never by a config: docs/security.md)

simulate:                    # eyehand-simulate: the plan executed in sampled true worlds (README, Closed loop)
  trials: 1000               # trials per planner (belief space and certainty equivalent, in the same worlds and noise)
  policy: gate_feedback      # open_loop: the planned controls replayed | feedback: DDP's local policy u = U + K (b - B) on the
                             # EKF's belief | mean_feedback: the same on the mean only (covariance gains not applied) |
                             # gate_feedback: mean feedback with each hand's reference (and the gaze's while it fixates a gate)
                             # moved with its gate's estimated centre, then the target's (N 40, rigid worlds, 1000 trials: success
                             # 0.456 against mean_feedback 0.179, open loop 0.015) | replan: re-solve from the belief every
                             # replan_every steps (receding horizon), gate_feedback between re-solves (N 40: success 0.195)
  replan_every: 15           # replan: steps between two re-solves (>= 1); 15 = 0.3 s at tau 0.02 (steps of the config's tau: a
                             # refined plan's trials re-solve every replan_every * tau / fine tau steps, the same period). Every 5 (0.1 s) the re-solved
                             # belief plans went around a gate in 43 of 100 trials and the benefit over certainty equivalence
                             # vanished; every 15 or 30 it holds (README, Closed loop)
  workers: 0                 # threads (open_loop, feedback) or processes (replan) for the trials; 0: all cores
  executor: local            # where the trials run: local (this machine, `workers`) or dask (the cluster named by
                             # --scheduler or $EYEHAND_SCHEDULER, never by a config: docs/security.md)

world:                       # the true worlds of the trials (simulation/worlds.py, docs/results/closed-loop.md)
  model: rigid               # rigid: the experiment's gates with a perceptual error, each gate shifted as a whole by one prior
                             # draw, the target by its own (every world passable) | independent: every coordinate drawn from the
                             # prior (21% of the worlds have a pair of overlapping squares) | nominal: the prior mean | scene: world.scene
  drift: false               # false: the true target and obstacles stand still, as on the experiment's screen (sigma_c is the
                             # agent's fading memory; the filter keeps it) | true: they move by sigma_c (eq. 5 as physics).
                             # Measured (N 40, rigid, 200 paired trials): success 0.170 still, 0.175 drifting (docs/results/closed-loop.md)
  prior_scale: 1.0           # the true initial state is drawn with the prior's covariance times this (< 1: a world narrower than
                             # the planner believes, > 1: wider)
  scene: null                # a fixed true scene instead of a sampled one, {target: [x, y], gates: {left: [[x, y], [x, y]],
                             # right: [[x, y], [x, y]]}} (the scene section's form); the hands are still drawn from the prior

recordings:                  # eyehand-data: human (or synthetic) trials beside the model (docs/data.md)
  detection: ivt             # fixations by pymovements' ivt (velocity threshold) | idt (dispersion threshold)
  velocity_threshold_deg_s: 30.0  # ivt: a sample is part of a fixation below this gaze speed; 30 deg/s, the usual human I-VT
                             # value (30-100); the model's own saccades run at >= 0.9 scene widths/s, ~40 deg/s at 45 deg per width
  dispersion_threshold_deg: 1.0  # idt: the largest dispersion (x range + y range) of a fixation's samples
  min_fixation_s: 0.05       # shortest fixation, as the plan analysis (analysis/fixations.py: DEFAULT_MIN_DURATION)
  velocity_method: smooth    # pymovements pos2vel: smooth (Engbert's 5-sample difference) | neighbors | preceding
  rate_tolerance: 0.01       # check: a sample interval may differ from a whole number of periods by this fraction
  scene_margin: 0.1          # check: positions may lie this far (scene widths) outside the unit square (gaze off the scene's edge)
  bootstrap: 2000            # bootstrap resamples (subjects, then trials within each) for the intervals
  confidence: 0.95           # of every interval (Wilson for fractions, percentile bootstrap otherwise)

fit:                         # eyehand-fit: parameters from behaviour (docs/fit.md)
  trials: 0                  # the model's statistics from its plan (0) or from this many closed-loop trials (feedback policy, fixed worlds)
  statistics: [order, right_gate, left_gate, target, hand1, hand2, lead]  # the groups of statistics fitted (docs/fit.md)
  grid: 9                    # points per fitted parameter in the first stage's grid (a 2-parameter fit: 9 x 9)
  max_evaluations: 60        # at most this many evaluations in the local refinement (bounded Nelder-Mead)
  step: 0.02                 # central-difference step of the Jacobian, as a fraction of each parameter's range
  # The tracker's noise on the model's closed-loop trials (trials > 0), as on the data's: the statistics are read through
  # the same measurement (simulated moments simulate the data's whole making); seeded, the same at every evaluation
  gaze_noise_deg: 0.1        # std of the gaze per sample (degrees of visual angle), white; a typical video tracker's precision
  hand_noise: 0.001          # std of each hand's x and y per sample (scene widths)
  search: false              # false: every evaluation's DDP warm-started from the start plan (one solve) | true: the config's whole
                             # search per evaluation (~15-20x the time), refined to convergence in the step as eyehand-solve's
                             # (horizon.refine_levels), where the optimal plan changes shape with the parameter:
                             # model.sigma_c at N 40 (docs/fit.md: warm-started, Q >= 228 everywhere on data made at 0.005; searched, 16 there)
  compile: false             # false: each evaluation on CasADi's virtual machine (its parameters are constants of the generated code,
                             # so a new value is a new library) | true: generated and compiled as codegen says, a library per value
                             # and step in the cache (~5 s each at -O0): faster at N 150 with the search and its refinement (docs/fit.md)
  workers: 0                 # local: spawned processes for the evaluations (0: all cores; 1: in this process; spawned, not forked:
                             # pymovements' polars deadlocks in forked workers); each evaluation's search then runs on one core
  executor: local            # where the evaluations run: local (this process) or dask (the cluster at $EYEHAND_SCHEDULER, in parallel)

# codegen: generated C for the derivatives and the DDP iteration, with its defaults and meaning in CodegenOptions
# (eyehand_casadi/codegen.py), same names: enabled, compile_full.  The compiler, its flags and the cache are not
# config keys (a config is data): $EYEHAND_CC, $EYEHAND_CFLAGS, $EYEHAND_NLP_CFLAGS, $EYEHAND_CACHE_DIR (docs/security.md)

output:
  dir: null                  # null: runs/<config name>-<timestamp>
  figures: true
  formats: [png]             # png and/or pdf
  animate: false             # write the animation (GIF; MP4 when ffmpeg is on PATH and animation_format is mp4)
  animation_format: gif
