# The peer seekers' own parameters (guidance.method: mts, gdts, esc, fim_gradient), tuned
# once on config/paper_stationary.yaml and frozen (PEERS.md fairness rules); these are
# also the schema defaults (srcseek_ros/core/params.py; test_core_methods checks they agree).
# Layer it over a scenario: batch --params config/paper_stationary.yaml --method esc runs
# the same values.  Grid (bench/peers.py TUNING_GRIDS), 20 seeds (0-19) per point, chosen =
# highest success, then the lowest median time to 2 m / straight-line time (T), then the
# lowest median final distance (F):
#   python -m srcseek_ros.bench.peers --tune METHOD --seeds 20 --workers 2
# (esc and fim_gradient re-tuned in session 4 on a wider grid, the MTS / GDTS rows are
# from session 3, before readings were taken by stamp with reading_lag 0.5 s)
#
# mts  smoothing x stop_patience:  success 100% everywhere;  T / F (m)
#      1 x 5: 4.69 / 1.32   1 x 10: 4.69 / 0.82   5 x 5: 4.58 / 0.95   5 x 10: 4.58 / 1.05
#      11 x 5: 4.41 / 0.57 (chosen)               11 x 10: 4.41 / 0.80
# gdts min_turn_deg (min_samples 30, stop_patience 5):  success 100% everywhere
#      0: 2.00 / 0.79   30: 2.00 / 0.79 (chosen: the same runs, and no zero-length arcs)
#      60: 2.00 / 1.01
# esc  reading x gain x highpass_cutoff x dither_amplitude (dither_frequency w 0.5 rad/s:
#      a w <= 0.6 rad/s = agent.turn_rate; w = 1, 2 rad/s with a 0.3, 0.6 and gain 10, 30,
#      100 (raw, h 1): 0% at every point, 10 seeds, most drift away: --tune esc --seeds 10
#      --grid '{"esc.dither_frequency": [1.0, 2.0], "esc.dither_amplitude": [0.3, 0.6],
#      "esc.gain": [10, 30, 100]}'), success / T / F / share of the time
#      after reaching 2 m spent within 3 m (S):
#      raw 3 x 0.5 x 0.6: 0% / 3.97 / 7.2 / 13%     raw 3 x 0.5 x 1.0: 20% / 1.62 / 5.0 / 25%
#      raw 3 x 1 x 0.6: 5% / 1.30 / 4.8 / 3%        raw 3 x 1 x 1.0: 15% / 1.44 / 6.5 / 20%
#      raw 10 x 0.5 x 0.6: 5% / - / 15.3 / 3%       raw 10 x 0.5 x 1.0: 5% / 3.14 / 9.1 / 11%
#      raw 10 x 1 x 0.6: 25% / 2.13 / 5.3 / 18%     raw 10 x 1 x 1.0: 25% / 1.54 / 4.1 / 29% (chosen)
#      raw 30 x 0.5 x 0.6: 5% / - / 21.6 / 8%       raw 30 x 0.5 x 1.0: 0% / - / 16.3 / 14%
#      raw 30 x 1 x 0.6: 10% / 5.90 / 6.7 / 10%     raw 30 x 1 x 1.0: 15% / 2.86 / 5.6 / 18%
#      log 3 x 0.5 x 0.6: 0% / - / 15.1 / 1%        log 3 x 0.5 x 1.0: 0% / 1.30 / 11.5 / 2%
#      log 3 x 1 x 0.6: 0% / - / 18.6 / 1%          log 3 x 1 x 1.0: 10% / 1.26 / 26.7 / 6%
#      log 10 x 0.5 x 0.6: 0% / - / 8.2 / 2%        log 10 x 0.5 x 1.0: 5% / 1.53 / 6.2 / 6%
#      log 10 x 1 x 0.6: 0% / 1.19 / 9.3 / 2%       log 10 x 1 x 1.0: 5% / 1.35 / 11.3 / 13%
#      log 30 x 0.5 x 0.6: 5% / 10.1 / 12.5 / 16%   log 30 x 0.5 x 1.0: 30% / 1.99 / 4.7 / 24%
#      log 30 x 1 x 0.6: 0% / 1.60 / 5.5 / 3%       log 30 x 1 x 1.0: 30% / 1.47 / 4.8 / 19% (*)
#      (*) first by the rule, one seed ahead of raw 10 x 1 x 1.0, but over DDS (sim, 200 s,
#      test_sim_peers) it drove away (closest 30 m, batch: every seed at 2 m by 80 s), so the
#      raw point, with the most time within 3 m (S), is kept: the graph must run the law.
#      No point reaches 90%: every point that arrives (T) then circles the source on an
#      annulus (S <= 29%); measured: python -m srcseek_ros.bench.peers --orbit esc --seeds 20
# fim_gradient approach_weight x heading_gain (stop_radius 1 m), success / F / terminal
#      estimation error (E):
#      0 x 0.3: 0% / 14.0 / 0.17 (the pure law: it orbits on the circle r = sigma, where
#      tr J of a Gaussian field peaks; the estimate is good)   0 x 1.0: 0% / 14.2 / 0.23
#      1.5 x 0.3: 35% / 3.92 / 3.08 (chosen, stop 1 m; the stop never fired; 3.0 x 0.3
#      gives the same runs)   1.5 x 1.0: 10% / 22.7 / 32.1   3.0 x 1.0: 0% / 17.5 / 26.0
#      With the approach term the estimate wanders (E 3.1 m): both terms of the reference
#      point along the line to the estimate (test_fim_gradient_reference_is_radial...),
#      so the readings carry no cross-track information; measured:
#      python -m srcseek_ros.bench.peers --orbit fim_gradient --seeds 20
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
