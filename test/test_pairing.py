"""The shared measurement/odometry pairing policy (core/pairing.py), without ROS."""

import math

import pytest

from srcseek_ros.core import pose_buffer as pb
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.pairing import (Pairing, PARAM_NAMES, PARAMS, plausible_range,
                                      UNPAIRED)
from srcseek_ros.core.params import ParamError
from srcseek_ros.core.unicycle import Pose2D

MS = 1_000_000


def _line(t_ms):
    """Pose moving along +x at 1 m/s."""
    return Pose2D(t_ms * 1e-3, 0.0, 0.0)


def _odom(p, *stamps_ms):
    for t in stamps_ms:
        assert p.add_odometry(t * MS, _line(t)) == pb.ADDED


def test_interpolates_between_neighbouring_odometry_in_order():
    """A measurement between two odometry samples is paired at once, interpolated."""
    p = Pairing(10, pair_timeout=0.25, max_extrapolation=0.1, pending_depth=5)
    _odom(p, 0, 100, 200)
    p.add_measurement(150 * MS, 'a')
    p.add_measurement(200 * MS, 'b')
    out = p.drain()
    assert [(o.item, o.status) for o in out] == [('a', pb.INTERPOLATED), ('b', pb.EXACT)]
    assert out[0].pose.x == pytest.approx(0.15)
    assert len(p) == 0


def test_waits_for_odometry_then_interpolates():
    """A measurement newer than the odometry waits; the next odometry pairs it exactly."""
    p = Pairing(10, pair_timeout=0.25, max_extrapolation=0.1, pending_depth=5)
    _odom(p, 0, 100)
    p.add_measurement(150 * MS, 'a')
    assert p.drain() == [] and len(p) == 1
    _odom(p, 200)
    out = p.drain()
    assert len(out) == 1 and out[0].status == pb.INTERPOLATED
    assert out[0].pose.x == pytest.approx(0.15)


def test_timeout_extrapolates_within_the_bound_else_drops():
    """After pair_timeout (stamp time) the wait ends: extrapolated if close, else dropped."""
    p = Pairing(10, pair_timeout=0.25, max_extrapolation=0.1, pending_depth=5)
    _odom(p, 0, 100)
    p.add_measurement(150 * MS, 'near')     # 50 ms past the odometry
    p.add_measurement(300 * MS, 'far')      # 200 ms past: beyond max_extrapolation
    assert p.drain() == []                  # newest stamp 300: 150 waited only 150 ms
    p.add_measurement(420 * MS, 'later')    # 'near' has now waited 270 ms > 250 ms
    out = p.drain()
    assert [(o.item, o.status) for o in out] == [('near', pb.EXTRAPOLATED)]
    assert out[0].pose.x == pytest.approx(0.15)
    p.add_measurement(600 * MS, 'last')     # 'far' waited 300 ms: cannot be extrapolated
    out = p.drain()
    assert [(o.item, o.status) for o in out][:1] == [('far', UNPAIRED)]
    assert 'within 0.1 s' in out[0].detail and not out[0].paired


def test_full_queue_resolves_the_oldest_first():
    """More than pending_depth waiting: the oldest is resolved, order is kept."""
    p = Pairing(10, pair_timeout=10.0, max_extrapolation=0.1, pending_depth=2)
    _odom(p, 0, 100)
    for k, t in enumerate((110, 120, 130)):
        p.add_measurement(t * MS, k)
    out = p.drain()
    assert [(o.item, o.status) for o in out] == [(0, pb.EXTRAPOLATED)]
    assert len(p) == 2
    flushed = p.drain(flush=True)
    assert [o.item for o in flushed] == [1, 2]


def test_too_old_and_no_odometry_are_unpaired():
    """Older than the buffer, or no odometry at all (after the wait): dropped, with why."""
    p = Pairing(2, pair_timeout=0.0, max_extrapolation=0.1, pending_depth=5)
    p.add_measurement(50 * MS, 'none')
    out = p.drain()
    assert out[0].status == UNPAIRED and 'no odometry yet' in out[0].detail
    _odom(p, 100, 200, 300)                 # buffer of 2 keeps 200 and 300
    p.add_measurement(150 * MS, 'old')
    out = p.drain()
    assert out[0].status == UNPAIRED and 'older than the oldest' in out[0].detail


def test_odometry_out_of_order_and_non_finite_are_refused():
    """The buffer refuses old and non-finite odometry; the newest stamp does not move."""
    p = Pairing(10)
    _odom(p, 100)
    assert p.add_odometry(50 * MS, _line(50)) == pb.OUT_OF_ORDER
    assert p.add_odometry(200 * MS, Pose2D(math.nan, 0.0, 0.0)) == pb.NON_FINITE
    assert p.newest_ns == 100 * MS
    p.clear()
    assert len(p.poses) == 0 and p.newest_ns == -1


def test_configure_changes_the_waiting_rules():
    """pair_timeout etc. can change at run time (the node's live parameters)."""
    p = Pairing(10, pair_timeout=10.0, max_extrapolation=0.0, pending_depth=5)
    _odom(p, 0, 100)
    p.add_measurement(150 * MS, 'a')
    assert p.drain() == []
    p.configure(pair_timeout=0.0, max_extrapolation=0.1)
    assert [o.status for o in p.drain()] == [pb.EXTRAPOLATED]


def test_param_specs_match_the_node_defaults_and_check_values():
    """The ParamSpecs the node and reestimate share: names, defaults and ranges."""
    assert PARAM_NAMES == ('estimator.pose_buffer_length', 'estimator.pair_timeout',
                           'estimator.max_extrapolation', 'estimator.pending_depth')
    defaults = {s.name: s.default for s in PARAMS}
    p = Pairing.from_params(defaults)
    assert (p.poses.max_length, p.pair_timeout, p.max_extrapolation, p.pending_depth) == (
        400, 0.25, 0.1, 20)
    spec = {s.name: s for s in PARAMS}['estimator.pair_timeout']
    with pytest.raises(ParamError, match='estimator.pair_timeout'):
        spec.check(-1.0)


def test_plausible_range_of_the_field_model():
    """[mu_v - k sd, A + mu_v + k sd]; k = 0 means no bound."""
    f = GaussianField(12.0, 14.0, 0.01, 0.5)
    assert plausible_range(f, 20.0) == pytest.approx((0.5 - 2.0, 12.0 + 0.5 + 2.0))
    assert plausible_range(f, 0.0) == (-math.inf, math.inf)
