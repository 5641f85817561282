"""The zigzag's width (core/zigzag_width.py): bearing rule on closed forms, bounds, arrival."""

import math
from pathlib import Path

import numpy as np
import pytest

from srcseek_ros.batch import load_scenario_params
from srcseek_ros.core import closed_loop
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.guidance import GuidanceConfig, LoopSwitchingGuidance
from srcseek_ros.core.params import ParamError
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.core.unicycle import Pose2D
from srcseek_ros.core.zigzag_width import bearing_sd, lost_share, overshoot

FIELD = GaussianField(12.0, 14.0, 0.01)
CONFIG = Path(__file__).resolve().parent.parent / 'config'


def bearing_guidance(**kw) -> LoopSwitchingGuidance:
    base = {'strategy': 'est', 'switching': 'zigzag', 'stop_rule': 'never',
            'zigzag_width': 'bearing', 'zigzag_min_deg': 20.0, 'zigzag_angle_deg': 60.0,
            'zigzag_bearing_deg': 5.0, 'zigzag_floor': 0.0}
    base.update(kw)
    return LoopSwitchingGuidance(FIELD, GuidanceConfig(**base))


# -- closed forms ---------------------------------------------------------------------------
def test_bearing_sd_is_the_spread_across_the_line_of_sight_over_the_distance():
    cov = np.array([[4.0, 0.0], [0.0, 9.0]])
    assert bearing_sd((0.0, 0.0), (30.0, 0.0), cov) == pytest.approx(3.0 / 30.0)
    assert bearing_sd((0.0, 0.0), (0.0, 30.0), cov) == pytest.approx(2.0 / 30.0)
    # along the diagonal n = (-1, 1)/sqrt 2: n^T P n = (4 + 9 - 2 c_xy) / 2
    skew = np.array([[4.0, 1.5], [1.5, 9.0]])
    assert bearing_sd((1.0, 1.0), (11.0, 11.0), skew) == pytest.approx(
        math.sqrt((4.0 + 9.0 - 3.0) / 2.0) / math.sqrt(200.0))
    # the floor adds in quadrature; without a covariance tr(P)/2 I
    assert bearing_sd((0.0, 0.0), (30.0, 0.0), cov, floor_m=4.0) == pytest.approx(5.0 / 30.0)
    assert bearing_sd((0.0, 0.0), (0.0, 10.0), None, trace_p=8.0) == pytest.approx(0.2)


def test_bearing_sd_is_infinite_where_nothing_is_known_of_the_bearing():
    assert bearing_sd((1.0, 2.0), (1.0, 2.0), np.eye(2)) == math.inf
    assert bearing_sd((0.0, 0.0), (10.0, 0.0), np.diag([math.inf, math.inf])) == math.inf
    assert bearing_sd((0.0, 0.0), (math.nan, 0.0), np.eye(2)) == math.inf


def test_lost_share_and_overshoot_on_closed_forms():
    wide = math.radians(10.0)
    assert lost_share('fixed') == 1.0
    assert lost_share('adaptive', 196.0, 14.0, 1.0) == pytest.approx(0.5)
    assert lost_share('bearing', bearing=wide / 2, bearing_wide=wide) == pytest.approx(0.25)
    assert lost_share('bearing', bearing=wide, bearing_wide=wide) == pytest.approx(1.0)
    assert lost_share('bearing', bearing=3 * wide, bearing_wide=wide) == 1.0
    assert lost_share('bearing', bearing=None, bearing_wide=wide) == 1.0
    assert lost_share('bearing', bearing=math.inf, bearing_wide=wide) == 1.0
    assert math.degrees(overshoot(20.0, 60.0, 0.5)) == pytest.approx(40.0)
    assert math.degrees(overshoot(20.0, 60.0, -1.0)) == pytest.approx(20.0)
    assert math.degrees(overshoot(20.0, 60.0, 7.0)) == pytest.approx(60.0)
    with pytest.raises(ValueError, match='zigzag_width'):
        lost_share('wide')


def test_bearing_width_narrow_far_and_confident_wide_near_or_uncertain():
    g = bearing_guidance(zigzag_floor=0.05)     # floor 0.7 m across the line of sight
    g.set_estimate((30.0, 0.0), 0.5, covariance=np.diag([0.25, 0.25]))
    far = math.degrees(g.zigzag_angle(0.5, (0.0, 0.0), g.estimate))
    # b = sqrt(0.25 + 0.49) / 30 = 1.64 deg: (b / 5 deg)^2 of the way from 20 to 60 deg
    b = math.degrees(math.sqrt(0.25 + 0.49) / 30.0)
    assert far == pytest.approx(20.0 + 40.0 * (b / 5.0) ** 2)
    assert far < 25.0
    near = math.degrees(g.zigzag_angle(0.5, (27.0, 0.0), g.estimate))   # 3 m out: 16 deg
    assert near == pytest.approx(60.0)
    g.set_estimate((30.0, 0.0), 200.0, covariance=np.diag([100.0, 100.0]))
    lost = math.degrees(g.zigzag_angle(200.0, (0.0, 0.0), g.estimate))   # 10 m sd at 30 m
    assert lost == pytest.approx(60.0)
    # without an estimate: the widest
    assert math.degrees(g.zigzag_angle(0.5)) == pytest.approx(60.0)


def test_the_default_floor_keeps_the_zigzag_widest_within_s_of_the_estimate():
    """zigzag_bearing_deg 11.5 ~ zigzag_floor 0.2 rad: widest within s, whatever P says."""
    g = LoopSwitchingGuidance(FIELD, GuidanceConfig(switching='zigzag', zigzag_width='bearing'))
    g.set_estimate((0.0, 0.0), 0.0, covariance=np.zeros((2, 2)))
    angle = [math.degrees(g.zigzag_angle(0.0, (r, 0.0), g.estimate))
             for r in (1.0, 13.5, 28.0, 56.0)]
    assert angle[:2] == pytest.approx([60.0, 60.0])
    b = math.degrees(0.2 * 14.0 / 28.0)
    assert angle[2] == pytest.approx(20.0 + 40.0 * (b / 11.5) ** 2)
    assert angle[0] >= angle[1] > angle[2] > angle[3] > 20.0


def test_bearing_width_stays_within_its_bounds():
    rng = np.random.default_rng(3)
    g = bearing_guidance(zigzag_min_deg=12.0, zigzag_angle_deg=70.0, zigzag_floor=0.1)
    for _ in range(200):
        a = rng.normal(size=(2, 2)) * rng.uniform(0.0, 20.0)
        cov = a @ a.T
        est = tuple(rng.uniform(-50.0, 50.0, 2))
        g.set_estimate(est, float(np.trace(cov)), covariance=cov)
        angle = math.degrees(g.zigzag_angle(float(np.trace(cov)),
                                            tuple(rng.uniform(-50.0, 50.0, 2)), est))
        assert 12.0 - 1e-9 <= angle <= 70.0 + 1e-9


def test_the_switching_point_plans_alpha_plus_the_bearing_width():
    g = bearing_guidance(initial_loop='arc')
    g.set_estimate((0.0, 30.0), 1e-6, covariance=np.eye(2) * 5e-7)
    event = g.step(0.0, Pose2D(0.0, 0.0, 0.0), 0.1).events[0]
    assert event.planned_turn == pytest.approx(math.pi / 2 + math.radians(20.0), abs=1e-6)


# -- bad parameters -------------------------------------------------------------------------
@pytest.mark.parametrize('name, value', [('zigzag_bearing_deg', 0.0),
                                         ('zigzag_bearing_deg', math.nan),
                                         ('zigzag_bearing_deg', 91.0),
                                         ('zigzag_floor', -0.1),
                                         ('zigzag_floor', math.nan),
                                         ('zigzag_width', 'wide')])
def test_bad_bearing_settings_are_refused_with_one_line(name, value):
    with pytest.raises(ValueError, match=name) as info:
        GuidanceConfig(**{name: value})
    assert '\n' not in str(info.value)
    with pytest.raises(ParamError, match=f'guidance.{name}') as info:
        load_scenario_params(str(CONFIG / 'unknown_field.yaml'), {f'guidance.{name}': value})
    assert '\n' not in str(info.value)


# -- closed loop ----------------------------------------------------------------------------
def straight_case(width: str) -> dict:
    """unknown_field.yaml on the paper's straight source (the part 6 world), 100 s."""
    paper = load_scenario_params(str(CONFIG / 'paper_straight.yaml'), {})
    over = {n: v for n, v in paper.items() if n.startswith('source.')}
    # the width's own effect, measured in session 6 before the readings' slope steered
    # loops (session 7's climb replaces d where the slope is clear, so the width matters less),
    # before the estimated anisotropy (session 8) and the refuted estimate (session 9)
    over.update({'agent.start': paper['agent.start'], 'sim.duration': 100.0,
                 'guidance.zigzag_width': width, 'guidance.slope_steering': 'none',
                 'guidance.refuted_estimate': 'follow',  # needs the climb; session 9
                 'guidance.found_slope_chi2': 0.0, 'estimator.anisotropy.mode': 'known'})
    return closed_loop.run(scenario_from(load_scenario_params(
        str(CONFIG / 'unknown_field.yaml'), over)), seed=5)


def test_the_bearing_width_reaches_a_moving_source_sooner_than_the_fixed_one():
    """Seed 5: 1.29x against 1.42x the straight-line time (docs/BENCHMARKS.md part 6, S6)."""
    fixed = straight_case('fixed')['time_to_2m_s']
    bearing = straight_case('bearing')['time_to_2m_s']
    assert fixed is not None and bearing is not None
    assert bearing < 0.95 * fixed
