# Unknown field, first version (issue 10): the estimator is told neither the amplitude,
# the spread nor the background, nor whether the source moves.  Agent and guidance set-up
# as config/paper_stationary.yaml; the source below is only what the batch simulator
# simulates (switch it with --set source.motion=... or the paper files' source block).
# ROS 2 params file: read by every node (--ros-args --params-file) and by the batch
# simulator (python -m srcseek_ros batch --params ...).  Nested keys become dotted
# parameter names (field.sigma, ...).  "paper" = stated in the paper; "ours" = a choice
# the paper leaves open, documented here and in docs/BENCHMARKS.md.
/**:
  ros__parameters:
    field:                     # amplitude and sigma: what the batch simulator generates
                               # (until the world model has its own truth); the estimator
                               # estimates them from the priors under estimator.*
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
      model: bank              # stationary / random walk / constant velocity, weighted by
                               # their likelihoods (core/bank.py)
      bank_stationary_noise: 1.0e-5  # stationary model's random walk (m^2/s)
      bank_cv_noise: 1.0e-4    # constant-velocity model's white acceleration (m^2/s^3)
      bank_switch_rate: 0.01   # model probabilities leak at this rate (1/s)
      bank_floor: 0.01         # least probability of any model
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
      initial_estimate: [15.0, 15.0]  # paper: s_hat0 (m)
      initial_variance: 30.0   # paper: P0 = 30 I
      initial_velocity_variance: 0.04  # constant_velocity model only
      process_noise: 0.01      # ours: q (m^2/s), Q = 1e-3 I per 0.1 s step (paper: unstated)
      max_step_m: 0.0          # ours: off
      gate_sigma: 0.0          # ours: no innovation gate in the paper scenario
      weak_signal_sigma: 2.0   # skip samples whose reading and prediction are both below
                               # 2 noise sd above the background: the position estimate
                               # does not run away while there is no signal
    guidance:
      strategy: joint          # as paper_stationary (the guidance engineer adds
                               # scale-free settings); measured with --strategy est
      lambda_mode: text        # ours: c / (tr(P) + c), the reading that matches the text;
                               # "paper" is the formula as printed (see ALGORITHM.md)
      lambda_c: 1.0            # ours: c (m^2) (paper: unstated)
      switching: zigzag        # ours: bounded zigzag; "literal" is the paper's rule
      zigzag_angle_deg: 60.0   # ours: heading passes d by 60 deg before switching
      min_turn_deg: 0.0        # literal rule only
      stop_rule: robust        # ours: loop-mean rule; "paper" stops when z falls once
      stop_patience: 5         # ours: loops without a new best loop mean
      control_period: 0.1      # ours: guidance tick (s)
    sim:
      measurement_period: 0.1  # ours: sensor period (s) (paper: unstated)
      duration: 600.0          # ours: run length (s) (paper: unstated)
      seed: 0
