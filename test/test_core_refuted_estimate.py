"""Where the readings refute the estimate, they steer (guidance.refuted_estimate, Session 9)."""

import math
from pathlib import Path

import numpy as np
import pytest
import traced_runs

from srcseek_ros.batch import load_scenario_params
from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import FieldEstimate
from srcseek_ros.core.guidance import GuidanceConfig, LoopSwitchingGuidance
from srcseek_ros.core.loop_gradient import implied_offset, peak_distance_bound, PlaneFit
from srcseek_ros.core.params import ParamError
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.core.unicycle import Pose2D, propagate

CONFIG = Path(__file__).resolve().parents[1] / 'config'
UNKNOWN = str(CONFIG / 'unknown_field.yaml')
FIELD = GaussianField(12.0, 14.0, 0.01)   # the model: prior means, R = 0.01
DT = 0.1
SOURCE = (23.0, 23.0)


def _weak(p) -> float:
    """Return the truth of amplitude x 0.25: A = 3, sigma = 14, no background, noise-free."""
    return 3.0 * math.exp(-((p[0] - SOURCE[0]) ** 2 + (p[1] - SOURCE[1]) ** 2)
                          / (2.0 * 14.0 ** 2))


def _circle_fit(centre, r=1.0, n=36, z=_weak):
    fit = PlaneFit()
    for k in range(n):
        x = centre[0] + r * math.cos(2 * math.pi * k / n)
        y = centre[1] + r * math.sin(2 * math.pi * k / n)
        fit.add(x, y, z((x, y)))
    return fit


# -- the readings' bound and peak, against closed forms -----------------------------------
def test_peak_distance_bound_is_sigma2_times_the_steepest_allowed_slope_over_level():
    # 36 readings on a unit circle: X^T X = diag(18, 18), so lambda_max((X^T X)^-1) = 1/18
    fit = _circle_fit((0.0, 0.0), z=lambda p: 2.0 + 0.03 * p[0])
    expect = 14.0 ** 2 * (0.03 + math.sqrt(13.8 * 0.01 / 18.0)) / 2.0
    assert peak_distance_bound(fit, 0.01, 0.0, 14.0, 13.8) == pytest.approx(expect)
    # against an offset of 1.0 the level halves and the bound doubles
    assert peak_distance_bound(fit, 0.01, 1.0, 14.0, 13.8) == pytest.approx(2.0 * expect)


def test_peak_distance_bound_needs_readings_above_the_offset():
    fit = _circle_fit((0.0, 0.0), z=lambda p: 0.02)
    # level 0.02 over 36 readings of R = 0.01: 0.02^2 * 36 / 0.01 = 1.44 < 13.8
    assert peak_distance_bound(fit, 0.01, 0.0, 14.0, 13.8) is None
    assert peak_distance_bound(fit, 0.01, 0.5, 14.0, 13.8) is None    # below the offset
    assert peak_distance_bound(PlaneFit(), 0.01, 0.0, 14.0, 13.8) is None


@pytest.mark.parametrize('d', [0.5, 2.0, 6.0])
def test_a_weak_peak_lies_within_the_bound_and_where_the_readings_put_it(d):
    centre = (SOURCE[0] - d * 0.6, SOURCE[1] - d * 0.8)
    fit = _circle_fit(centre)
    assert peak_distance_bound(fit, 0.01, 0.0, 14.0, 13.8) >= d
    ox, oy = implied_offset(fit, 0.0, 14.0)
    cx, cy = fit.centroid()
    assert math.dist((cx + ox, cy + oy), SOURCE) < 0.02 * d + 1e-6


# -- guidance ---------------------------------------------------------------------------------
def _config(**kw):
    base = {'strategy': 'est', 'switching': 'zigzag', 'stop_rule': 'never',
            'found_slope_chi2': 13.8, 'found_radius': 2.0, 'slope_steering': 'climb'}
    base.update(kw)
    return GuidanceConfig(**base)


def _drive(g, seconds, estimate, field=None, signal=None, start=(21.0, 22.0)):
    """Drive ``g`` over the weak field from ``start``; return the distances to the source."""
    pose = Pose2D(start[0], start[1], 0.0)
    distances = []
    for k in range(int(round(seconds / DT))):
        g.set_estimate(estimate, 0.5, field=field, signal=signal)
        command = g.step(k * DT, pose, DT)
        g.observe(_weak(pose.xy))
        pose = propagate(pose, command.v, command.omega, DT)
        distances.append(math.dist(pose.xy, SOURCE))
    return np.array(distances)


RUNAWAY = (-60.0, 80.0)   # the estimate 110 m off, as in amplitude x 0.25 seed 2


FAR = (10.0, 10.0)   # 18 m from the source: the first loops read about 1.3 (the lowest)


def test_the_readings_hold_the_agent_at_a_weak_peak_the_estimate_is_far_from():
    held = LoopSwitchingGuidance(FIELD, _config(refuted_estimate='readings'))
    d_held = _drive(held, 200.0, RUNAWAY, start=FAR)
    assert held.refutations > 10
    assert d_held[-1000:].max() < 2.5
    # following the estimate, the agent leaves until the slope is significant, then climbs
    follow = LoopSwitchingGuidance(FIELD, _config())
    d_follow = _drive(follow, 200.0, RUNAWAY, start=FAR)
    assert follow.refutations == 0 and follow.climbs > 0
    assert d_follow[-1000:].max() > 4.0
    assert np.mean(d_follow[-1000:]) > np.mean(d_held[-1000:]) + 1.0


def test_readings_never_lower_than_their_first_loops_bound_nothing():
    """Started at the peak, the lowest loop mean is the peak's level: no level, no bound."""
    g = LoopSwitchingGuidance(FIELD, _config(refuted_estimate='readings'))
    d = _drive(g, 20.0, RUNAWAY)
    assert g.refutations == 0 and g.lowest_loop_mean > 2.9
    assert d.max() > 4.0    # the estimate steers: the agent heads off towards it


def test_an_estimate_near_the_readings_peak_still_steers():
    g = LoopSwitchingGuidance(FIELD, _config(refuted_estimate='readings'))
    _drive(g, 100.0, (23.5, 23.0))
    assert g.refutations == 0


def test_a_background_risen_to_the_readings_level_does_not_hide_them():
    """The estimated background 2.95 (the readings about 3): the lowest loop mean bounds it."""
    flat = FieldEstimate(amplitude=60.0, sigma=8.0, background=2.95)
    g = LoopSwitchingGuidance(FIELD, _config(refuted_estimate='readings'))
    # the first loops 15 m out read about 1.7: a background of 2.95 is refuted by them
    _drive(g, 20.0, RUNAWAY, start=(12.0, 13.0))
    assert g.lowest_loop_mean < 2.0
    d = _drive(g, 150.0, RUNAWAY, field=flat)
    assert g.refutations > 10 and d[300:].max() < 3.0


def test_noise_below_a_background_estimated_too_low_is_no_level():
    """61 m out the readings are noise; an estimated background of -2.5 would make them 2.5."""
    low = FieldEstimate(amplitude=12.0, sigma=14.0, background=-2.5)
    g = LoopSwitchingGuidance(FIELD, _config(refuted_estimate='readings'))
    _drive(g, 30.0, (40.0, 25.0), field=low, start=(-20.0, -20.0))
    assert g.refutations == 0 and g.lowest_loop_mean < 0.01


def test_the_readings_outrank_a_no_signal_state_but_only_with_the_option():
    g = LoopSwitchingGuidance(FIELD, _config(refuted_estimate='readings',
                                             on_no_signal='explore'))
    d = _drive(g, 200.0, RUNAWAY, signal='none', start=FAR)
    assert g.refutations > 10 and d[-1000:].max() < 2.5
    g = LoopSwitchingGuidance(FIELD, _config(on_no_signal='explore'))
    d = _drive(g, 200.0, RUNAWAY, signal='none', start=FAR)
    assert d[-1000:].min() > 10.0     # the star search takes the agent away from the peak


@pytest.mark.parametrize('kw, message', [
    ({'refuted_estimate': 'ignore'}, 'refuted_estimate must be one of'),
    ({'refuted_estimate': 'readings', 'slope_steering': 'none'},
     'refuted_estimate readings needs slope_steering climb'),
])
def test_bad_refuted_estimate_settings_refused(kw, message):
    with pytest.raises(ValueError, match=message):
        _config(**kw)


def test_bad_refuted_estimate_parameter_refused_in_one_line():
    with pytest.raises(ParamError) as err:
        load_scenario_params(UNKNOWN, {'guidance.refuted_estimate': 'ignore'})
    assert "guidance.refuted_estimate='ignore' is not allowed: must be one of 'follow', " \
        "'readings'" in str(err.value) and '\n' not in str(err.value)


def test_default_is_follow():
    assert GuidanceConfig().refuted_estimate == 'follow'
    p = load_scenario_params(str(CONFIG / 'paper_stationary.yaml'), {})
    assert p['guidance.refuted_estimate'] == 'follow'


# -- seeded closed loops of the amplitude x 0.25 cell (docs/BENCHMARKS.md part 6, Session 9) --
def _run(motion, seed, **over):
    cell = next(c for c in mismatch.CELLS if c.key == 'amplitude_x0.25')
    p = traced_runs.cell_params(CONFIG, UNKNOWN, motion, cell, 'extended')
    p.update(over)
    return closed_loop.run(scenario_from(p), seed=seed)


@pytest.mark.parametrize('motion, seed', [('stationary', 9), ('straight', 8)])
def test_amplitude_x0_25_runs_that_ended_beyond_3_m_end_within_2_m(motion, seed):
    # before: Session 9's file, without the position check of Session 15 (with it the
    # straight seed 8 is restarted once and ends 2.38 m out even with 'follow')
    before = _run(motion, seed, **{'guidance.refuted_estimate': 'follow',
                                   'estimator.position_reset_sigmas': 0.0})
    assert before['final_distance_m'] > 3.0
    after = _run(motion, seed, **{'guidance.refuted_estimate': 'readings'})
    assert after['final_distance_m'] <= 2.0
