"""Stopping where the source is: the readings' slope test and slope steering (Session 7)."""

import math
from pathlib import Path

import numpy as np
import pytest
import traced_runs

from srcseek_ros.batch import load_scenario_params
from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.guidance import (CONVERGED, GuidanceConfig, LoopSwitchingGuidance,
                                       SEEKING)
from srcseek_ros.core.loop_gradient import (implied_distance, PlaneFit, refutes_peak,
                                            slope_statistic)
from srcseek_ros.core.params import ParamError
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.core.unicycle import Pose2D, propagate

CONFIG = Path(__file__).resolve().parents[1] / 'config'
UNKNOWN = str(CONFIG / 'unknown_field.yaml')
FIELD = GaussianField(12.0, 14.0, 0.01)
DT = 0.1


def _fit(points, values, origin=(0.0, 0.0)):
    fit = PlaneFit(origin)
    for (x, y), z in zip(points, values):
        fit.add(x, y, z)
    return fit


def _circle(cx, cy, r, n=36):
    return [(cx + r * math.cos(2 * math.pi * k / n), cy + r * math.sin(2 * math.pi * k / n))
            for k in range(n)]


# -- the plane fit against closed forms ---------------------------------------------------
def test_plane_fit_recovers_an_exact_plane_and_merges_like_one_fit():
    pts = [(1.0, 2.0), (3.0, -1.0), (-2.0, 0.5), (0.0, 4.0), (2.5, 2.5)]
    zs = [3.0 + 0.5 * x - 0.2 * y for x, y in pts]
    gx, gy, *_ = _fit(pts, zs, origin=(10.0, -3.0)).solve()
    assert (gx, gy) == (pytest.approx(0.5), pytest.approx(-0.2))
    a, b = _fit(pts[:2], zs[:2]), _fit(pts[2:], zs[2:])
    a.merge(b)
    assert a.solve() == pytest.approx(_fit(pts, zs).solve())
    assert a.centroid() == pytest.approx((0.9, 1.6))
    with pytest.raises(ValueError, match='origins'):
        a.merge(PlaneFit((1.0, 0.0)))


def test_plane_fit_has_no_slope_from_too_few_or_collinear_readings():
    assert _fit([(0.0, 0.0), (1.0, 1.0)], [1.0, 2.0]).solve() is None
    assert _fit([(0.0, 0.0), (1.0, 1.0), (2.0, 2.0), (3.0, 3.0)], [1, 2, 3, 4]).solve() is None
    assert PlaneFit().centroid() is None
    assert not refutes_peak(PlaneFit(), 0.01, 0.0, 14.0, 2.0, 13.8)


def test_slope_chi_square_is_g_xtx_g_over_r():
    # X^T X = diag(2, 2) (centred), g = (0.1, 0): chi2 = 0.1^2 * 2 / 0.01 = 2
    pts = [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)]
    slope, m2 = slope_statistic(_fit(pts, [5.0 + 0.1 * x for x, _ in pts]), 0.01)
    assert slope == pytest.approx(0.1)
    assert m2 == pytest.approx(2.0)


@pytest.mark.parametrize('amplitude, d', [(12.0, 5.0), (48.0, 5.0), (3.0, 10.0), (12.0, 1.0)])
def test_implied_distance_of_a_gaussian_is_sigma2_slope_over_level(amplitude, d):
    """The log-gradient of a Gaussian is (p - s) / sigma^2, whatever its amplitude."""
    source = np.array([23.0, 23.0])
    centre = source + d * np.array([math.cos(0.7), math.sin(0.7)])
    pts = _circle(centre[0], centre[1], 0.5)
    zs = [2.0 + amplitude * math.exp(-((x - 23.0) ** 2 + (y - 23.0) ** 2) / (2 * 14.0 ** 2))
          for x, y in pts]
    assert implied_distance(_fit(pts, zs), 2.0, 14.0) == pytest.approx(d, rel=0.01)
    assert implied_distance(_fit(pts, zs), 100.0, 14.0) == math.inf   # below the offset


def test_refutes_peak_needs_a_significant_slope_and_a_far_peak():
    pts = _circle(0.0, 0.0, 1.0)
    near = [10.0 + 0.01 * x for x, _ in pts]      # implied 196 * 0.01 / 10 = 0.2 m
    far = [10.0 + 0.5 * x for x, _ in pts]        # implied 9.8 m
    assert not refutes_peak(_fit(pts, near), 0.01, 0.0, 14.0, 2.0, 1e-3)
    assert refutes_peak(_fit(pts, far), 0.01, 0.0, 14.0, 2.0, 13.8)
    # the same slope buried in noise of variance 100 is not significant
    assert not refutes_peak(_fit(pts, far), 100.0, 0.0, 14.0, 2.0, 13.8)


# -- guidance: the stop refused, the slope climbed -----------------------------------------
def _drive(g, seconds, estimate, z_of, pose=Pose2D(0.0, 0.0, 0.0), stamped=False):
    events = []
    for k in range(int(round(seconds / DT))):
        t = k * DT
        g.set_estimate(estimate, 0.5, stationary_probability=0.99)
        command = g.step(t, pose, DT)
        events.extend(command.events)
        g.observe(z_of(pose), t if stamped else None)
        pose = propagate(pose, command.v, command.omega, DT)
    return events


def _config(**kw):
    base = {'strategy': 'est', 'switching': 'zigzag', 'stop_rule': 'auto', 'stop_patience': 2,
            'found_slope_chi2': 13.8, 'found_radius': 2.0}
    base.update(kw)
    return GuidanceConfig(**base)


@pytest.mark.parametrize('stamped', [False, True])
def test_auto_stop_refused_where_the_readings_slope(stamped):
    """Loop means flat and the agent at the estimate, but the readings climb to +x."""
    g = LoopSwitchingGuidance(FIELD, _config())
    _drive(g, 200.0, (1.0, 0.0), lambda p: 6.0 + 0.3 * p.x, stamped=stamped)
    assert g.state == SEEKING and g.found_refusals > 0
    # no slope: the same run stops
    g = LoopSwitchingGuidance(FIELD, _config())
    _drive(g, 200.0, (1.0, 0.0), lambda p: 12.0, stamped=stamped)
    assert g.state == CONVERGED and g.found_refusals == 0
    # the test off: the sloped run stops, as before
    g = LoopSwitchingGuidance(FIELD, _config(found_slope_chi2=0.0))
    _drive(g, 200.0, (1.0, 0.0), lambda p: 6.0 + 0.3 * p.x, stamped=stamped)
    assert g.state == CONVERGED


def test_slope_steering_heads_up_the_readings_not_to_the_estimate():
    uphill = np.array([0.6, 0.8])
    g = LoopSwitchingGuidance(FIELD, _config(stop_rule='never', slope_steering='climb'))
    events = _drive(g, 60.0, (-50.0, 0.0), lambda p: 4.0 + 0.3 * (0.6 * p.x + 0.8 * p.y))
    climbed = [ev for ev in events if np.dot(ev.direction, uphill) > 0.999]
    assert g.climbs > 5 and len(climbed) == g.climbs
    # without it every loop heads for the estimate (-x)
    g = LoopSwitchingGuidance(FIELD, _config(stop_rule='never'))
    events = _drive(g, 60.0, (-50.0, 0.0), lambda p: 4.0 + 0.3 * (0.6 * p.x + 0.8 * p.y))
    assert g.climbs == 0 and all(ev.direction[0] < -0.9 for ev in events[1:])


@pytest.mark.parametrize('kw, message', [
    ({'found_slope_chi2': -1.0}, 'found_slope_chi2'),
    ({'found_slope_chi2': math.nan}, 'found_slope_chi2'),
    ({'found_radius': 0.0}, 'found_radius'),
    ({'slope_steering': 'descend'}, 'slope_steering'),
    ({'slope_steering': 'climb', 'found_slope_chi2': 0.0}, 'slope_steering climb needs'),
])
def test_bad_slope_settings_refused(kw, message):
    with pytest.raises(ValueError, match=message):
        GuidanceConfig(**kw)


@pytest.mark.parametrize('name, value, expect', [
    ('guidance.found_slope_chi2', -1.0,
     'guidance.found_slope_chi2=-1.0 is not allowed: must be a finite float in [0.0,'),
    ('guidance.found_radius', 0.0,
     'guidance.found_radius=0.0 is not allowed: must be a finite float in [0.001,'),
    ('guidance.slope_steering', 'up',
     "guidance.slope_steering='up' is not allowed: must be one of 'none', 'climb'"),
])
def test_bad_slope_parameters_refused_in_one_line(name, value, expect):
    with pytest.raises(ParamError) as err:
        load_scenario_params(UNKNOWN, {name: value})
    assert expect in str(err.value) and '\n' not in str(err.value)


# -- seeded closed loops that failed before (docs/BENCHMARKS.md part 6, Session 7) -----------
def _run(cell_key, motion, seed, **over):
    cell = next(c for c in mismatch.CELLS if c.key == cell_key)
    p = traced_runs.cell_params(CONFIG, UNKNOWN, motion, cell, 'extended')
    p.update(over)
    return closed_loop.run(scenario_from(p), seed=seed)


def test_far_start_seed_2_no_longer_stops_short():
    """
    It stopped 3.4 m out, the estimate 2.6 m off and where the agent circled.

    Before = the file of Session 7 before the slope test, isotropic: with the anisotropy
    estimated (Session 8) the same run without the slope test no longer stops early.
    """
    before = _run('far_start', 'stationary', 2, **{'guidance.found_slope_chi2': 0.0,
                                                   'guidance.slope_steering': 'none',
                                                   'guidance.refuted_estimate': 'follow',
                                                   'estimator.anisotropy.mode': 'known'})
    assert before['stopped_early'] and before['final_distance_m'] > 3.0
    after = _run('far_start', 'stationary', 2)
    assert after['final_distance_m'] <= 2.0


def test_amplitude_x4_seed_6_climbs_to_the_source():
    """It circled a wrong estimate 20 m out to the end of the run; the readings climb."""
    after = _run('amplitude_x4', 'stationary', 6)
    assert after['final_distance_m'] <= 2.0
