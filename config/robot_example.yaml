# Onboard nodes on a real robot: python -m srcseek_ros robot --params config/robot_example.yaml
# (or, after colcon build: ros2 run srcseek_ros robot --params ...).
# The bring-up starts estimator, guidance and recorder; the robot's own drivers provide
# odometry, the sensor reading and take velocity commands.  The /** section is the same
# core schema as config/paper_*.yaml; its estimator and guidance blocks are those of
# config/unknown_field.yaml (a robot is told neither the field's amplitude, spread and
# background nor whether the source moves; test/test_field_estimation.py checks they stay
# equal); field.* is only the prior's scale and the noise; the robot_bringup section maps
# the graph's topic names to the robot's.
/**:
  ros__parameters:
    field:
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
      bank_mixing: imm         # IMM mixing of the members (unknown_field.yaml says why)
      bank_stationary_noise: 1.0e-5  # stationary model's random walk (m^2/s)
      bank_cv_noise: 1.0e-5    # constant-velocity model's white acceleration (m^2/s^3)
      bank_max_speed: 0.3      # (m/s) half the agent's speed: a constant-velocity member
                               # faster than this is a runaway (the velocity along the line
                               # of sight takes up the range error while the agent closes
                               # in), reset to zero; paper straight source, seed 6: lost
                               # 59 m out without, 0.14 m with
      bank_switch_rate: 0.003  # model probabilities leak at this rate (1/s)
      bank_turn_rate: 0.01     # (rad/s) members turning left and right, for a source on
                               # curved paths (as in unknown_field.yaml; docs part 6,
                               # Sessions 17 and 19)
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
      anisotropy:              # the spread's shape (an elongated plume): known (isotropic),
        mode: known            # as in unknown_field.yaml (docs part 6, Sessions 8, 23;
                               # selected: the shape chosen by the readings, 2x the cost)
        prior_sd: 0.5          # estimated: sd of e1, e2 (zero mean)
        process_noise: 1.0e-5  # (1/s)
      initial_estimate: [15.0, 15.0]  # paper: s_hat0 (m)
      initial_variance: 30.0   # paper: P0 = 30 I
      initial_velocity_variance: 0.01  # constant-velocity model: sd 0.1 m/s
      process_noise: 0.01      # ours: q (m^2/s), Q = 1e-3 I per 0.1 s step (paper: unstated)
      max_step_m: 0.0          # ours: off
      gate_sigma: 0.0          # ours: no innovation gate in the paper scenario
      weak_signal_sigma: 2.0   # skip samples whose reading and prediction are both below
                               # 2 noise sd above the background: the position estimate
                               # does not run away while there is no signal
      iterations: 1            # the EKF (unknown_field.yaml says why not iterated)
      consistency_sigma: 0.0   # off (unknown_field.yaml)
      linearisation_noise: 0.0  # off (unknown_field.yaml)
      linearisation_block: all  # (unknown_field.yaml)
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
      min_turn_deg: 0.0        # literal rule only
      initial_loop: arc        # no full initial loop: switch at the first switching point
      initial_arc_deg: 0.0     # arc only: turn before the first switching point (deg)
      stop_rule: auto          # stop on a source judged stationary and found, track others
      stop_patience: 5         # loops without a new best loop mean (the found test)
      stationary_probability: 0.9  # judged stationary above this (motion bank) ...
      stationary_speed: 0.02   # ... or |v| below this (m/s) and
      stationary_chi2: 5.991   # ... v^T C^-1 v below this (95 %, 2 dof)
      found_slope_chi2: 13.8   # ... and the readings of the last two loops show no
                               # significant slope towards a peak beyond found_radius
      found_radius: 2.0        # loop radii (unknown_field.yaml; docs part 6, Session 7)
      found_level_sigma: 3.0   # ... and the readings' level has not fallen from the best
                               # loop mean farther than a peak within found_radius allows
      resume_sigma: 5.0        # held still at a stop, readings that fall mean the source
      resume_window: 50        # moves: seek again (unknown_field.yaml; part 6, Session 18)
      slope_steering: climb    # loops head up a clear slope of the readings
      refuted_estimate: readings  # head for the readings' peak where they refute the
                               # estimate (unknown_field.yaml; docs part 6, Session 9)
      on_no_signal: explore    # no signal above noise: loops along the prior, star search
      control_period: 0.1      # ours: guidance tick (s)
    sensor:
      # The sensor driver's message (value field, variance field): temperature
      # (sensor_msgs/Temperature), fluid_pressure, relative_humidity or illuminance.
      # An unstamped std_msgs/Float64 is refused: relay it into one of these with the
      # sampling time in header.stamp (msg_docs/README.md).
      type: temperature
    cmd_vel:
      # twist = geometry_msgs/Twist; twist_stamped = geometry_msgs/TwistStamped.
      # A ros2_control base (diff_drive_controller) on Jazzy takes only TwistStamped:
      # pick twist_stamped and remap cmd_vel:=/diff_drive_controller/cmd_vel below.
      type: twist
      frame_id: base_link      # header.frame_id of a TwistStamped command
    sim:
      measurement_period: 0.1  # ours: sensor period (s) (paper: unstated)
      duration: 600.0          # batch simulator only
      seed: 0
guidance:
  ros__parameters:
    guidance:
      max_speed: 0.8           # the base's safe limits: agent.speed above refuses to start
      max_turn_rate: 1.0
      pose_timeout: 0.5        # s without odometry -> zero Twist
robot_bringup:
  ros__parameters:
    robot:
      # ROS remap rules FROM:=TO given to estimator, guidance and recorder.
      remaps:
        - odom:=/wheel/odometry              # nav_msgs/Odometry from the base driver
        - cmd_vel:=/base/cmd_vel             # cmd_vel.type (Twist here) to the base driver
        - measurement:=/gas_sensor/reading   # sensor.type (Temperature here) from the sensor
      namespace: ''            # namespace of the three nodes ('' = none)
      exit_on_converged: false # true = stop everything once guidance reports converged;
                               # false: guidance holds still at a stop and watches it
                               # (guidance.resume_sigma), seeking again if the readings
                               # fall; Ctrl-C or --duration ends the run
