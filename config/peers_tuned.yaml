# The peer seekers' own parameters (guidance.method: mts, gdts, esc, fim_gradient), tuned
# once on config/paper_stationary.yaml and frozen (PEERS.md fairness rules); these are
# also the schema defaults (srcseek_ros/core/params.py; test_core_methods checks they agree).
# Layer it over a scenario: batch --params config/paper_stationary.yaml --method esc runs
# the same values.  Grid (bench/peers.py TUNING_GRIDS), 20 seeds (0-19) per point, chosen =
# highest success, then the lowest median time to 2 m / straight-line time (T), then the
# lowest median final distance (F):
#   python -m srcseek_ros.bench.peers --tune METHOD --seeds 20
#
# mts  smoothing x stop_patience:  success 100% everywhere;  T / F (m)
#      1 x 5: 4.69 / 1.32   1 x 10: 4.69 / 0.82   5 x 5: 4.58 / 0.95   5 x 10: 4.58 / 1.05
#      11 x 5: 4.41 / 0.57 (chosen)               11 x 10: 4.41 / 0.80
# gdts min_turn_deg (min_samples 30, stop_patience 5):  success 100% everywhere
#      0: 2.00 / 0.79   30: 2.00 / 0.79 (chosen: the same runs, and no zero-length arcs)
#      60: 2.00 / 1.01
# esc  gain x highpass_cutoff (dither 1.0 rad at 0.5 rad/s: a w = 0.5 rad/s < turn_rate):
#      success / T / F:  1 x 0.5: 0% / 1.45 / 5.7   1 x 1: 10% / 1.34 / 7.8
#      3 x 0.5: 20% / 1.62 / 5.0   3 x 1: 15% / 1.44 / 6.5   10 x 0.5: 5% / 3.14 / 9.1
#      10 x 1: 25% / 1.54 / 4.1 (chosen)
# fim_gradient approach_weight x heading_gain x stop_radius (0 = never, 1 m), success / F:
#      1.5 x 0.3 x 0|1: 35% / 3.92 (chosen, stop 1 m; the stop never fired)
#      1.5 x 1.0 x 0|1: 10% / 22.7   3.0 x 0.3 x 0|1: 35% / 3.92   3.0 x 1.0 x 0|1: 0% / 17.5
#      T: fewer than half the seeds reach 2 m in every point (median unreached)
/**:
  ros__parameters:
    mts:
      smoothing_samples: 11
      stop_patience: 5
      reading_lag: 0.5         # not tuned: the DDS delay budget (s), see mts.py
    gdts:
      min_samples: 30
      min_turn_deg: 30.0
      stop_patience: 5
      reading_lag: 0.5         # not tuned: the DDS delay budget (s), see gdts.py
    esc:
      dither_amplitude: 1.0
      dither_frequency: 0.5
      gain: 10.0
      highpass_cutoff: 1.0
      reading: raw
      log_floor: 0.01
    fim_gradient:
      approach_weight: 1.5
      heading_gain: 0.3
      stop_radius: 1.0
      stop_trace_p: 1.0
