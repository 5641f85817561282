# Paper scenario (Section IV), source moving on a straight line at 0.10 m/s along +x.
# ROS 2 params file: read by every node (--ros-args --params-file) and by the batch
# simulator (python -m srcseek_ros batch --params ...).  Nested keys become dotted
# parameter names (field.sigma, ...).  "paper" = stated in the paper; "ours" = a choice
# the paper leaves open, documented here and in docs/BENCHMARKS.md.
/**:
  ros__parameters:
    field:
      amplitude: 12.0          # paper: A
      sigma: 14.0              # paper: sigma (m)
      noise_variance: 0.01     # paper: R
      noise_bias: 0.0          # paper: mu_v = 0 in the runs
    # truth:                   # the simulated world, where it differs from field.* (read by
    #   amplitude: 24.0        # the field node, batch and bench only; every default = the
    #   background: 1.0        # model; README "Truth and model", core/params.py truth.*)
    source:
      motion: straight         # paper: case (2)
      start: [23.0, 23.0]      # paper: s0 (m)
      speed: 0.1               # paper: 0.10 m/s
      heading: 0.0             # paper: along +x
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
      model: random_walk       # paper: 2-D source-position state
      known_velocity: [0.1, 0.0]  # paper: f known (eq. 1, "the structure of f is assumed
                               # known"): the prediction is s + v dt.  With f = 0 (a random
                               # walk without drift) the estimate lagged: 0.676 m, 98 %
                               # (docs/BENCHMARKS.md part 6, Session 20)
      initial_estimate: [15.0, 15.0]  # paper: s_hat0 (m)
      initial_variance: 30.0   # paper: P0 = 30 I
      initial_velocity_variance: 0.04  # constant_velocity model only
      process_noise: 0.01      # ours: q (m^2/s), Q = 1e-3 I per 0.1 s step (paper: unstated)
      max_step_m: 0.0          # ours: off
      gate_sigma: 0.0          # ours: no innovation gate in the paper scenario
      weak_signal_sigma: 0.0   # ours: off (skip samples below this many noise sd; 0 = off)
    guidance:
      strategy: joint          # paper: d_joint (the paper's proposal); est / info also
      lambda_mode: text        # ours: c / (tr(P) + c), the reading that matches the text;
                               # "paper" is the formula as printed (see ALGORITHM.md)
      lambda_c: 1.0            # ours: c (m^2) (paper: unstated)
      switching: zigzag        # ours: bounded zigzag; "literal" is the paper's rule
      zigzag_angle_deg: 60.0   # ours: heading passes d by 60 deg before switching
      min_turn_deg: 0.0        # literal rule only
      stop_rule: never         # ours: track a moving source; "paper" / "robust" also
      stop_patience: 5         # ours: loops without a new best loop mean
      # Scale-free and arrival options (issue 10; README "Scale-free guidance"); the
      # values below are the paper set-up's (off / as before):
      info_direction: paper    # paper = grad tr J; d_optimal = grad log det(P^-1 + J)
      scale: sigma             # s of the scaled settings: sigma (estimated) | loop_radius
      initial_loop: full       # full = the paper's initial loop; arc = initial_arc_deg
      initial_arc_deg: 0.0     # arc only: turn before the first switching point (deg)
      zigzag_width: fixed      # adaptive: from zigzag_min_deg (confident) to
      zigzag_min_deg: 20.0     #   zigzag_angle_deg (lost) by tr(P)/(tr(P)+zigzag_c s^2)
      zigzag_c: 1.0            # dimensionless
      on_no_signal: chase      # estimator says no signal: chase | explore | hold
      stationary_probability: 0.9  # stop_rule auto: judged stationary above this ...
      stationary_speed: 0.02   # ... or |v| below this (m/s) and
      stationary_chi2: 5.991   # ... v^T C^-1 v below this (95 %, 2 dof)
      control_period: 0.1      # ours: guidance tick (s)
    sim:
      measurement_period: 0.1  # ours: sensor period (s) (paper: unstated)
      duration: 600.0          # ours: run length (s) (paper: unstated)
      seed: 0
