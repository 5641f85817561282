# Unknown field (issue 10): the estimator is told neither the amplitude, the spread nor
# the background, nor whether the source moves; guidance is scale-free (README "Scale-free
# guidance" and "Unknown fields", docs/BENCHMARKS.md part 6; its "Session 5: moving
# sources" says why the bank is mixed (IMM) and its velocity bounded).  EKF with the fixed zigzag:
# the particle bank (filter particle) found every stationary source the EKF bank lost in
# session 7's probe (18 of 18 runs: amplitude x0.25, x0.5, x4, far start) but lost every
# moving source tried (0 of 8) at about 10x the wall time (docs/BENCHMARKS.md part 6,
# "Session 7: three more estimators").  The source below is only what the batch simulator
# simulates (switch it with --set source.motion=... or the paper files' source block); the
# true field is truth.* (default: the model's prior means), e.g. --set truth.amplitude=24.
# ROS 2 params file: read by every node (--ros-args --params-file) and by the batch
# simulator (python -m srcseek_ros batch --params ...).  Nested keys become dotted
# parameter names (field.sigma, ...).  "paper" = stated in the paper; "ours" = a choice
# the paper leaves open, documented here and in docs/BENCHMARKS.md.
/**:
  ros__parameters:
    field:                     # the model's scale and noise; the world is truth.* (default
                               # = these), the estimator estimates A, sigma and b from the
                               # priors under estimator.*
      amplitude: 12.0          # paper: A
      sigma: 14.0              # paper: sigma (m)
      noise_variance: 0.01     # paper: R
      noise_bias: 0.0          # paper: mu_v = 0 in the runs
    source:
      motion: stationary       # paper: case (1)
      start: [23.0, 23.0]      # paper: s0 (m)
      speed: 0.0
      heading: 0.0
      turn_rate: 0.0
    agent:
      start: [0.0, 0.0, 0.0]   # ours: x0 = (0, 0) m, heading +x (paper: unstated)
      speed: 0.6               # paper: u (m/s)
      turn_rate: 0.6           # paper: omega (rad/s), loop radius 1 m
      initial_turn: 1          # ours: initial loop turns left (paper: unstated)
    estimator:
      filter: extended         # paper: EKF; unscented = UKF, particle = particle filter
                               # (docs/BENCHMARKS.md, part 5)
      backend: fast            # ours: EKF arithmetic in plain floats (= filterpy's to
                               # rounding); filterpy = filterpy's ExtendedKalmanFilter
      ukf_alpha: 1.0           # ours: UKF sigma-point spread (unscented only)
      pf_particles: 2000       # ours: particle count (particle only)
      pf_seed: 0               # ours: seed of the particle draws (particle only)
      pf_kernel: fused         # ours: particle arithmetic, the reference filter to rounding
                               # (position-only state, field known); reference = as before
      pf_normals: box_muller   # ours: normals from uniforms (angle in float32, 1e-7 rad);
                               # ziggurat = numpy's standard_normal, as before (BENCHMARKS 3a)
      pf_noise_every: 1        # ours: process noise every k predicts, one draw of their
                               # variance; 1 = every predict (particle only; BENCHMARKS 3a)
      model: bank              # stationary / random walk / constant velocity, weighted by
                               # their likelihoods (core/bank.py)
      bank_mixing: imm         # IMM: each member restarts from the mixture before each
                               # predict.  Without it (none) a losing member keeps its own
                               # estimate and its floored weight drags the mixture: on a
                               # moving source the stationary member stays behind, pulls
                               # the mean ~0.5 m back and adds tens of m^2 to tr(P)
      bank_stationary_noise: 1.0e-5  # stationary model's random walk (m^2/s)
      bank_cv_noise: 1.0e-5    # constant-velocity model's white acceleration (m^2/s^3);
                               # 1e-4 let the velocity run away with IMM (docs part 6, S5)
      bank_max_speed: 0.3      # (m/s) half the agent's speed: a constant-velocity member
                               # faster than this is a runaway (the velocity along the line
                               # of sight takes up the range error while the agent closes
                               # in), reset to zero; paper straight source, seed 6: lost
                               # 59 m out without, 0.14 m with
      bank_switch_rate: 0.003  # model probabilities leak at this rate (1/s), with the
                               # turning members below (alone, 0.003 lost circular
                               # amplitude x 0.5 98 -> 89 %: docs part 6, Session 16)
      bank_turn_rate: 0.01     # (rad/s) adds members turning left and right at that rate
                               # (core/bank.py).  With switch rate 0.003 and the two stop
                               # settings below, the whole matrix at 100 seeds: 3,663 ->
                               # 3,803 of 3,900 runs, cells at 95 % or more 32 -> 35 of 39,
                               # circular sigma x 2 49 -> 99 %, no met goal lost; and the
                               # still source stops (judged stationary) in 782 of 1,300
                               # runs, not 92 (docs part 6, Session 19)
      bank_floor: 0.01         # least probability of any model
      position_reset_sigmas: 5.0  # a position estimate more than 5 sigma (70 m) from an
                               # agent whose readings show a signal restarts from the prior
                               # at the agent (core/position_check.py).  Part 6, 100 seeds:
                               # estimates ending > 100 m off 127 -> 1 of 3,900 runs, success
                               # 3,653 -> 3,673, paper cases unchanged (docs part 6, Session 15)
      amplitude:               # A: estimated as log A
        mode: estimated
        prior_mean: 12.0       # field units
        prior_sd: 1.0          # sd of log A (a factor e either way)
        process_noise: 1.0e-5  # (1/s) so the filter never freezes on A
      sigma:                   # sigma: estimated as log sigma
        mode: estimated
        prior_mean: 14.0       # m
        prior_sd: 0.5          # sd of log sigma
        process_noise: 1.0e-5  # (1/s)
      background:              # b: estimated, linear
        mode: estimated
        prior_mean: 0.0        # field units
        prior_sd: 1.0          # field units
        process_noise: 1.0e-5  # (field units^2/s)
      anisotropy:              # the spread's shape (e1, e2): M = exp([[e1, e2], [e2, -e1]])
        mode: known            # / sigma^2.  Off: estimated (10 seeds, part 6 world) it takes
                               # the anisotropic truth (sigma_x = 2 sigma_y) from 70 / 50 %
                               # to 100 / 90 % (straight / circular), matched cells unchanged,
                               # but loses 7 runs of 60 in amplitude x 0.5 / x 4 and sigma x
                               # 0.5 (straight x 0.5: median error 0.69 -> 13.65 m; docs part
                               # 6, Session 8).  With this file (50 seeds, Session 20):
                               # anisotropic 82 / 90 -> 98 / 100 %, amplitude x 0.25, x 0.5
                               # and x 4 lose up to 10 points.  selected (both side by
                               # side, the one the readings favour published; Session 23,
                               # 20 seeds a cell): 773 of 780 runs against 758, every cell
                               # at 95 % or more, but its shaped estimate can walk off
                               # along a ridge through the path.  With the gate
                               # (select_gate_sigmas 2, Session 24, 100 seeds): no walk-off,
                               # elongated 98 / 97 %, weak circle 97 %; the other 32 cells
                               # at 100 seeds first
        prior_sd: 0.5          # estimated: sd of e1, e2 (zero mean)
        process_noise: 1.0e-5  # (1/s)
      initial_estimate: [15.0, 15.0]  # paper: s_hat0 (m)
      initial_variance: 30.0   # paper: P0 = 30 I
      initial_velocity_variance: 0.01  # constant-velocity model: sd 0.1 m/s.  With 0.04 the
                               # early position corrections pass for velocity and IMM
                               # mixing hands the error to every member (test_core_bank_imm)
      process_noise: 0.01      # ours: q (m^2/s), Q = 1e-3 I per 0.1 s step (paper: unstated)
      max_step_m: 0.0          # ours: off
      gate_sigma: 0.0          # ours: no innovation gate in the paper scenario
      weak_signal_sigma: 2.0   # skip samples whose reading and prediction are both below
                               # 2 noise sd above the background: the position estimate
                               # does not run away while there is no signal
      iterations: 1            # the EKF; > 1 = iterated EKF.  Off: it cured the amplitude's
                               # first-second collapse at x0.5 but lost matched seeds (docs
                               # part 6, Session 6)
      consistency_sigma: 0.0   # off: the bias reset changed which x0.5 seeds fail, not
                               # how many (Session 6)
      linearisation_noise: 0.0  # off: R + w 0.5 tr(G P G P) (the EKF's dropped second-order
                               # term).  w 1 takes the far start to 100 % on the stationary
                               # and circular sources (10 seeds), but block all loses 13 of
                               # 30 sigma x 0.5 runs; block field lifts circular sigma x 2
                               # from 50 to 90 % (20 seeds: 55 to 80 %) but drops straight
                               # sigma x 0.5 from 90 to 50 % (docs part 6, Session 9)
      linearisation_block: all  # all: position, log A, log sigma; field: log A, log sigma
    guidance:
      strategy: joint          # issue 10: d_joint with the scale-free blend below
      lambda_mode: scaled      # ours: lambda = tr(P)-free of units: c s^2 / (tr(P) + c s^2)
      lambda_c: 1.0            # dimensionless with lambda_mode scaled
      scale: sigma             # s = the estimated spread (m)
      info_direction: d_optimal  # grad log det(P^-1 + J): uses the covariance's shape
      switching: zigzag        # ours: bounded zigzag; "literal" is the paper's rule
      zigzag_angle_deg: 60.0   # ours: heading passes d by 60 deg before switching (lost);
                               # it advances at sin(60)/(pi/3) = 0.83 u, so a 0.1 m/s source
                               # caps arrival at 1.33x the straight-line time (45 deg: 1.21x,
                               # but the bearing estimate suffers: docs part 6, Session 5)
      aim: estimate            # lead = the collision course with the velocity across the
                               # line of sight: no arrival gain at 60 deg (2 seeds a case)
      lead_max_deg: 30.0       # aim lead only
      zigzag_width: fixed      # EKF: fixed (its P collapses early; README); adaptive with the PF
      zigzag_min_deg: 20.0     #   by tr(P) / (tr(P) + zigzag_c s^2)
      zigzag_c: 0.05           # dimensionless
                               # zigzag_width bearing (by the estimate's bearing sd): 1.10 /
                               # 1.47 / 1.34x, worse terminal error (docs part 6, Session 6)
                               # zigzag_width slope (by the heading error against the
                               # readings' slope) with min 40, zigzag_bearing_deg 30 and
                               # slope_window_loops 4: 1.07 / 1.27 / 1.29x, 100 % and 0.19 /
                               # 0.25 / 0.57 m on the paper cases (10 seeds), but with
                               # readings on it still loses 21 runs for 16 won in 24 cells x
                               # motions (anisotropic straight 70 -> 40 %), so not used;
                               # adding slope_near 0.15 keeps 1.27 / 1.29x (20 seeds) and
                               # cures the amplitude x4 loss, not checked on every cell
                               # (docs part 6, Sessions 8 and 10)
                               # with slope_width_near: latched as well (the slope
                               # narrows the zigzag on the approach only): 1.07 / 1.27 /
                               # 1.29x, 100 / 99 / 98 % (100 seeds), the matrix at 20 seeds
                               # 993 of 1,020 against 997, the narrow field losing 5: not
                               # adopted yet (docs part 6, Session 21)
      min_turn_deg: 0.0        # literal rule only
      initial_loop: arc        # no full initial loop: switch at the first switching point
      initial_arc_deg: 0.0     # arc only: turn before the first switching point (deg)
      stop_rule: auto          # stop on a source judged stationary and found, track others
      stop_patience: 5         # loops without a new best loop mean (the found test)
      stationary_probability: 0.9  # judged stationary above this (motion bank) ...
      stationary_speed: 0.02   # ... or |v| below this (m/s) and
      stationary_chi2: 5.991   # ... v^T C^-1 v below this (95 %, 2 dof)
      found_slope_chi2: 13.8   # ... and the readings of the last two loops show no slope
                               # (plane fit; chi-square 2 dof, 99.9 %) implying a peak
                               # farther than found_radius: the estimate, wrong but where
                               # the agent circles, stopped 12 of 120 stationary runs 3-21 m
                               # out (docs part 6, Session 7)
      found_radius: 2.0        # loop radii (m here); d = sigma^2 |slope| / (z - b)
      found_level_sigma: 3.0   # ... and the loop just closed reads no lower than the best
                               # loop mean by more than a loop 2 loop radii from the believed
                               # peak can, plus 3 standard errors: the weak field's stop 3-5 m
                               # out after passing the source (docs part 6, Session 18)
      resume_sigma: 5.0        # a stop is watched: held still, readings that fall by 5
                               # standard errors (blocks of resume_window) mean the source
                               # moves, and guidance seeks again.  The bank judges a moving
                               # source stationary in about 4 % of runs; held still there,
                               # the source left the agent: 91 runs won back, none lost
                               # (docs part 6, Session 18)
      resume_window: 50        # readings per block (5 s)
      slope_steering: climb    # a loop heads up the readings' slope wherever it passes the
                               # test above, whatever the estimate says (Session 7); the
                               # moving sources' median terminal error rose with it (0.25 ->
                               # 0.34 m straight) in the 600 s snapshot only: the median over
                               # the tracking is 0.29 against 0.31 m without (Session 8)
      refuted_estimate: readings  # where the slope does not steer and the estimate lies
                               # farther from the readings than their level and slope allow
                               # a peak to be, head for the readings' peak (follow = the
                               # estimate regardless).  Amplitude x0.25 60 / 40 / 60 % -> 100
                               # / 80 / 95 % (20 seeds); elsewhere 5 runs won, 3 lost in 24
                               # cells x 10 seeds (x0.5 stationary, x4 circular 3.4 / 3.2 m,
                               # anisotropic circular); paper cases 100 / 99 / 100 % (100
                               # seeds; docs part 6, Session 9)
      on_no_signal: explore    # no signal above noise: loops along the prior, star search
      control_period: 0.1      # ours: guidance tick (s)
    sim:
      measurement_period: 0.1  # ours: sensor period (s) (paper: unstated)
      duration: 600.0          # ours: run length (s) (paper: unstated)
      seed: 0
