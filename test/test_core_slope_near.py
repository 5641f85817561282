"""Near the readings' peak the slope rules stand down (guidance.slope_near, Session 10)."""

import math
from pathlib import Path

import numpy as np
import pytest

from srcseek_ros.batch import load_scenario_params
from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import FieldEstimate
from srcseek_ros.core.guidance import GuidanceConfig, LoopSwitchingGuidance
from srcseek_ros.core.params import ParamError
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.core.unicycle import Pose2D, propagate

CONFIG = Path(__file__).resolve().parents[1] / 'config'
FIELD = GaussianField(12.0, 14.0, 0.01)   # the model: prior means, R = 0.01
DT = 0.1
SOURCE = (23.0, 23.0)
# amplitude x 4 seed 7 (stationary): the estimated background rose to the readings' level
RISEN = FieldEstimate(amplitude=0.8, sigma=14.5, background=46.9)


def _strong(p) -> float:
    """Return the truth of amplitude x 4: A = 48, sigma = 14, no background."""
    return 48.0 * math.exp(-((p[0] - SOURCE[0]) ** 2 + (p[1] - SOURCE[1]) ** 2)
                           / (2.0 * 14.0 ** 2))


def _guidance(**kw) -> LoopSwitchingGuidance:
    base = {'strategy': 'est', 'switching': 'zigzag', 'stop_rule': 'never',
            'found_slope_chi2': 13.8, 'found_radius': 2.0, 'slope_steering': 'climb',
            'zigzag_width': 'slope', 'zigzag_min_deg': 40.0, 'zigzag_angle_deg': 60.0,
            'zigzag_bearing_deg': 30.0, 'slope_window_loops': 4}
    base.update(kw)
    return LoopSwitchingGuidance(FIELD, GuidanceConfig(**base))


def _drive(g, seconds, field=None, noise=0.1, seed=0):
    """Drive ``g`` from the origin over the strong field; return its switching points."""
    rng = np.random.default_rng(seed)
    pose, events = Pose2D(0.0, 0.0, 0.0), []
    for k in range(int(round(seconds / DT))):
        g.set_estimate((120.0, 60.0), 0.5, field=field)   # a runaway estimate, 100 m off
        command = g.step(k * DT, pose, DT)
        events.extend(command.events)
        g.observe(_strong(pose.xy) + noise * rng.standard_normal())
        pose = propagate(pose, command.v, command.omega, DT)
    return events


def _past_deg(ev) -> float:
    return math.degrees(ev.planned_turn - abs(ev.alpha))


def _near(events, radius):
    return [ev for ev in events if math.dist(ev.position, SOURCE) < radius]


def test_a_background_risen_to_the_readings_narrows_the_width_at_the_peak_without_it():
    """The failure of amplitude x 4 seed 7: every slope passes the found test at the peak."""
    g = _guidance()
    events = _drive(g, 150.0, field=RISEN)
    near = _near(events[15:], 3.0)
    assert len(near) > 10
    assert sum(_past_deg(ev) < 50.0 for ev in near) > len(near) // 2


def test_near_the_readings_peak_the_width_is_widest_whatever_the_background():
    g = _guidance(slope_near=0.5)
    events = _drive(g, 150.0, field=RISEN)
    near = _near(events[15:], 3.0)
    assert len(near) > 10
    assert all(_past_deg(ev) == pytest.approx(60.0) for ev in near)
    # far out (the readings' peak more than 0.5 s = 7 m off) it still narrows
    far = [ev for ev in events[2:] if math.dist(ev.position, SOURCE) > 15.0]
    assert far and min(_past_deg(ev) for ev in far) < 45.0


def test_near_the_readings_peak_the_slope_is_fitted_to_two_loops():
    for near, expect_two in ((0.0, False), (0.5, True)):
        g = _guidance(slope_near=near)
        _drive(g, 150.0, field=RISEN)
        assert math.dist(g.origin, SOURCE) < 4.0
        two = g._window(2).n
        assert (g._slope_window().n == two) is expect_two
        assert g._window(4).n > two


@pytest.mark.parametrize('value', [-0.1, 10.5, math.nan])
def test_a_slope_near_out_of_range_is_refused_with_one_line(value):
    assert GuidanceConfig().slope_near == 0.0   # off by default: the found test alone
    with pytest.raises(ValueError, match='slope_near') as info:
        GuidanceConfig(slope_near=value)
    assert '\n' not in str(info.value)
    if math.isfinite(value):
        with pytest.raises(ParamError, match='guidance.slope_near') as info:
            load_scenario_params(str(CONFIG / 'unknown_field.yaml'),
                                 {'guidance.slope_near': value})
        assert '\n' not in str(info.value)


# -- a seeded closed loop (docs/BENCHMARKS.md part 6, "Session 10: arrival") ----------------
SLOPE_WIDTH = {'guidance.zigzag_width': 'slope', 'guidance.zigzag_min_deg': 40.0,
               'guidance.zigzag_bearing_deg': 30.0, 'guidance.slope_window_loops': 4}


def _run(cell_key, motion, seed, **over):
    cell = next(c for c in mismatch.CELLS if c.key == cell_key)
    p = mismatch.cell_params(CONFIG, str(CONFIG / 'unknown_field.yaml'), motion, cell,
                             'extended')
    p.update(SLOPE_WIDTH)
    p.update(over)
    return closed_loop.run(scenario_from(p), seed=seed)


def test_amplitude_x4_seed_7_with_the_slope_width_ends_at_the_source():
    """
    It ended 3.8 m out, the background estimated at the readings' level (46.9 of 48).

    Measured in Session 10, without the position check of Session 15: with the check the
    estimate restarts at the agent and the seed ends 3.7 m out with ``slope_near`` too.
    """
    off = {'estimator.position_reset_sigmas': 0.0}
    before = _run('amplitude_x4', 'stationary', 7, **off)
    assert before['final_distance_m'] > 3.0
    after = _run('amplitude_x4', 'stationary', 7, **{'guidance.slope_near': 0.15}, **off)
    assert after['final_distance_m'] <= 2.5


# -- slope_width_near latched: the slope narrows the zigzag on the approach only ----------
def _drive_moving(g, seconds, seed=0):
    """
    Drive ``g`` over the model's field about a source moving at 0.1 m/s along +x.

    Return its switching points, each with the time and whether the latch was set by then.
    """
    rng = np.random.default_rng(seed)
    pose, events = Pose2D(0.0, 0.0, 0.0), []
    for k in range(int(round(seconds / DT))):
        t = k * DT
        source = (SOURCE[0] + 0.1 * t, SOURCE[1])
        g.set_estimate((120.0, 60.0), 0.5)   # a runaway estimate: the readings steer
        command = g.step(t, pose, DT)
        events.extend((ev, g._near_seen) for ev in command.events)
        g.observe(FIELD.value(pose.xy, source) + 0.1 * rng.standard_normal())
        pose = propagate(pose, command.v, command.omega, DT)
    return events


def test_latched_keeps_the_widest_zigzag_from_the_first_loop_near_the_peak_on():
    here = _drive_moving(_guidance(slope_near=0.15), 300.0)
    latched = _drive_moving(_guidance(slope_near=0.15, slope_width_near='latched'), 300.0)
    first = next(i for i, (_, seen) in enumerate(latched) if seen)
    assert 5 < first < len(latched) - 20
    # the same run up to that loop, the widest zigzag at every loop after it
    for (a, _), (b, _) in zip(here[:first], latched[:first]):
        assert (a.time, *a.position) == pytest.approx((b.time, *b.position), abs=1e-12)
    assert all(_past_deg(ev) == pytest.approx(60.0) for ev, _ in latched[first:])
    # without the latch the slope narrows it again behind the moving source
    assert min(_past_deg(ev) for ev, _ in here[first:]) < 55.0


def test_a_reset_clears_the_latch():
    g = _guidance(slope_near=0.15, slope_width_near='latched')
    _drive_moving(g, 300.0)
    assert g._near_seen
    g.reset()
    assert not g._near_seen


@pytest.mark.parametrize('bad, match', [
    ({'slope_width_near': 'always'}, 'slope_width_near must be one of'),
    ({'slope_width_near': 'latched'}, 'slope_width_near latched needs slope_near > 0'),
    ({'slope_width_near': 'latched', 'slope_near': 0.15, 'zigzag_width': 'fixed'},
     'slope_width_near latched needs'),
])
def test_a_bad_slope_width_near_is_refused_with_one_line(bad, match):
    assert GuidanceConfig().slope_width_near == 'here'   # Session 10's rule by default
    with pytest.raises(ValueError, match=match) as info:
        _guidance(**bad)
    assert '\n' not in str(info.value)
    with pytest.raises(ParamError, match='guidance.slope_width_near') as info:
        load_scenario_params(str(CONFIG / 'unknown_field.yaml'),
                             {'guidance.slope_width_near': 'always'})
    assert '\n' not in str(info.value)
