"""The zigzag's slope width (core/zigzag_width.py ``slope``): closed forms, bounds, refusals."""

import math
from pathlib import Path

import numpy as np
import pytest

from srcseek_ros.batch import load_scenario_params
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.guidance import GuidanceConfig, LoopSwitchingGuidance
from srcseek_ros.core.loop_gradient import PlaneFit
from srcseek_ros.core.params import ParamError
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.core.unicycle import Pose2D, propagate
from srcseek_ros.core.zigzag_width import lost_share, slope_bearing_sd, slope_heading_error

CONFIG = Path(__file__).resolve().parents[1] / 'config'
FIELD = GaussianField(12.0, 14.0, 0.01)
DT = 0.1


# -- closed forms ---------------------------------------------------------------------------
def test_slope_bearing_sd_is_the_slope_sd_across_it_over_its_size():
    # a plane through (+-1, 0), (0, +-1): centred X^T X = diag(2, 2), (X^T X)^-1 = 0.5 I
    fit = PlaneFit()
    for x, y in ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)):
        fit.add(x, y, 5.0 + 3.0 * x)
    gx, gy, cxx, cxy, cyy = fit.solve()
    assert (gx, gy, cxx, cxy, cyy) == pytest.approx((3.0, 0.0, 0.5, 0.0, 0.5))
    assert slope_bearing_sd(gx, gy, cxx, cxy, cyy, 0.02) == pytest.approx(0.1 / 3.0)
    # only the spread across the slope counts: (X^T X)^-1 = diag(0.5, 8), slope along y
    assert slope_bearing_sd(0.0, 2.0, 8.0, 0.0, 0.5, 0.02) == pytest.approx(math.sqrt(0.16) / 2)
    # along the diagonal, n = (-1, 1)/sqrt 2: n^T C n = (cxx + cyy - 2 cxy) / 2
    assert slope_bearing_sd(1.0, 1.0, 0.5, 0.1, 0.3, 0.01) == pytest.approx(
        math.sqrt(0.01 * (0.5 + 0.3 - 0.2) / 2) / math.sqrt(2.0))


def test_slope_bearing_sd_is_infinite_where_nothing_is_known():
    assert slope_bearing_sd(0.0, 0.0, 0.5, 0.0, 0.5, 0.01) == math.inf
    assert slope_bearing_sd(1.0, 0.0, math.inf, 0.0, 0.5, 0.01) == math.inf
    assert slope_bearing_sd(math.nan, 0.0, 0.5, 0.0, 0.5, 0.01) == math.inf
    assert slope_bearing_sd(1.0, 0.0, 0.5, 0.0, 0.5, 0.0) == math.inf


def test_slope_heading_error_adds_the_angle_to_the_slope_in_quadrature():
    b = math.radians(5.0)
    assert slope_heading_error((1.0, 0.0), (2.0, 0.0), b) == pytest.approx(b)
    angle = math.radians(12.0)
    assert slope_heading_error((math.cos(angle), math.sin(angle)), (1.0, 0.0), b) == \
        pytest.approx(math.radians(13.0))
    # across the wrap at pi: 1.15 deg apart, not 358.85
    assert slope_heading_error((-1.0, -0.01), (-1.0, 0.01), 0.0) == pytest.approx(0.02, rel=1e-3)
    assert slope_heading_error((1.0, 0.0), (1.0, 0.0), math.inf) == math.inf
    assert lost_share('slope', bearing=b / 2, bearing_wide=b) == pytest.approx(0.25)
    assert lost_share('slope', bearing=None, bearing_wide=b) == 1.0
    assert lost_share('slope', bearing=math.inf, bearing_wide=b) == 1.0


# -- guidance ------------------------------------------------------------------------------
def _guidance(**kw) -> LoopSwitchingGuidance:
    base = {'strategy': 'est', 'switching': 'zigzag', 'stop_rule': 'never',
            'found_slope_chi2': 13.8, 'found_radius': 2.0, 'zigzag_width': 'slope',
            'zigzag_min_deg': 20.0, 'zigzag_angle_deg': 60.0, 'zigzag_bearing_deg': 10.0}
    base.update(kw)
    return LoopSwitchingGuidance(FIELD, GuidanceConfig(**base))


def _drive(g, seconds, estimate, z_of, noise=0.0, seed=0):
    """Drive ``g`` on readings ``z_of(pose)`` (+ noise); return its switching points."""
    rng = np.random.default_rng(seed)
    pose, events = Pose2D(0.0, 0.0, 0.0), []
    for k in range(int(round(seconds / DT))):
        t = k * DT
        g.set_estimate(estimate, 0.5)
        command = g.step(t, pose, DT)
        events.extend(command.events)
        g.observe(z_of(pose) + noise * rng.standard_normal(), t)
        pose = propagate(pose, command.v, command.omega, DT)
    return events


def _past_deg(ev) -> float:
    return math.degrees(ev.planned_turn - abs(ev.alpha))


def test_slope_width_narrows_up_a_clear_slope_the_estimate_agrees_with():
    """Readings rising to +x, 1 per m (a peak 33 m off at the start): narrower than 60 deg."""
    g = _guidance()
    events = _drive(g, 60.0, (200.0, 0.0), lambda p: 6.0 + 1.0 * p.x, noise=0.1)
    pasts = [_past_deg(ev) for ev in events[3:]]
    assert all(20.0 - 1e-9 <= a <= 60.0 + 1e-9 for a in pasts)
    assert min(pasts) < 40.0
    # the last switching point's width is (b / 10 deg)^2 of the way from 20 to 60 deg, b the
    # heading error against the readings' slope of the loop it closed and the one before
    narrow = [ev for ev in events if _past_deg(ev) < 59.0]
    assert len(narrow) >= len(events) // 2


def test_slope_width_is_widest_without_a_slope_or_against_it():
    flat = _drive(_guidance(), 60.0, (200.0, 0.0), lambda p: 12.0, noise=0.1)
    assert all(_past_deg(ev) == pytest.approx(60.0) for ev in flat)
    # the slope rises to -x, the estimate (est, no climbing) lies at +x: 180 deg off
    against = _drive(_guidance(), 60.0, (200.0, 0.0), lambda p: 6.0 - 0.3 * p.x, noise=0.1)
    assert all(_past_deg(ev) == pytest.approx(60.0) for ev in against)
    # climbing heads up it, so it narrows there
    climb = _drive(_guidance(slope_steering='climb'), 60.0, (200.0, 0.0),
                   lambda p: 60.0 - 1.0 * p.x, noise=0.1)
    assert min(_past_deg(ev) for ev in climb[3:]) < 40.0


def test_fixed_width_is_untouched_by_a_slope():
    events = _drive(_guidance(zigzag_width='fixed'), 60.0, (200.0, 0.0),
                    lambda p: 6.0 + 0.3 * p.x, noise=0.1)
    assert all(_past_deg(ev) == pytest.approx(60.0) for ev in events)


# -- bad parameters -------------------------------------------------------------------------
def test_slope_width_without_the_slope_test_is_refused_with_one_line():
    with pytest.raises(ValueError, match='zigzag_width slope needs found_slope_chi2') as info:
        GuidanceConfig(zigzag_width='slope', found_slope_chi2=0.0)
    assert '\n' not in str(info.value)
    with pytest.raises(ValueError, match='found_slope_chi2') as info:
        scenario_from(load_scenario_params(str(CONFIG / 'unknown_field.yaml'),
                                           {'guidance.zigzag_width': 'slope',
                                            'guidance.found_slope_chi2': 0.0}))
    assert '\n' not in str(info.value)


@pytest.mark.parametrize('value', ['steep', ''])
def test_an_unknown_width_is_refused_with_one_line(value):
    with pytest.raises(ParamError, match='guidance.zigzag_width') as info:
        load_scenario_params(str(CONFIG / 'unknown_field.yaml'),
                             {'guidance.zigzag_width': value})
    assert '\n' not in str(info.value)


def test_a_longer_slope_window_knows_the_bearing_better_on_the_same_path():
    """Fixed width, no climbing: the path is the window's; 4 loops know more than 2."""
    sds = []
    for loops in (2, 4):
        g = _guidance(zigzag_width='fixed', slope_window_loops=loops)
        _drive(g, 40.0, (200.0, 0.0), lambda p: 6.0 + 1.0 * p.x, noise=0.1)
        sds.append(g.slope_bearing(g.direction))
    assert sds[0] is not None and sds[1] is not None
    assert sds[1] < 0.8 * sds[0]


@pytest.mark.parametrize('value', [1, 13])
def test_a_slope_window_out_of_range_is_refused_with_one_line(value):
    with pytest.raises(ValueError, match='slope_window_loops') as info:
        GuidanceConfig(slope_window_loops=value)
    assert '\n' not in str(info.value)
    with pytest.raises(ParamError, match='guidance.slope_window_loops') as info:
        load_scenario_params(str(CONFIG / 'unknown_field.yaml'),
                             {'guidance.slope_window_loops': value})
    assert '\n' not in str(info.value)


def test_reconfiguring_the_slope_window_keeps_the_loops_already_fitted():
    g = _guidance(zigzag_width='fixed', slope_window_loops=2)
    _drive(g, 40.0, (200.0, 0.0), lambda p: 6.0 + 1.0 * p.x, noise=0.1)
    before = g.slope_bearing(g.direction)
    g.reconfigure(GuidanceConfig(**{**g.config.__dict__, 'slope_window_loops': 4}))
    # the fit now spans both loops kept (the deque held 2) and the one just driven
    after = g.slope_bearing(g.direction)
    assert before is not None and after is not None and after < before
    assert g._recent_fits.maxlen == 4   # the next loops closed are kept up to 4
