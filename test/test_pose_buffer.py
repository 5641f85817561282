"""Unit tests of the pose buffer: interpolation, yaw wrap, bounds and clear refusals."""

import math

from hypothesis import given, settings, strategies as st
import pytest

from srcseek_ros.core import pose_buffer as pb
from srcseek_ros.core.pose_buffer import PoseBuffer
from srcseek_ros.core.unicycle import Pose2D, propagate, wrap_angle


def _line_buffer(n=11, dt=0.1, vx=2.0, vy=-1.0):
    buf = PoseBuffer(max_length=100)
    for k in range(n):
        t = k * dt
        assert buf.add(t, Pose2D(vx * t, vy * t, 0.3)) == pb.ADDED
    return buf


def test_interpolates_straight_motion_exactly():
    """Straight-line motion is interpolated without error."""
    buf = _line_buffer()
    got = buf.lookup(0.35)
    assert got.status == pb.INTERPOLATED
    assert got.pose.x == pytest.approx(0.7, abs=1e-12)
    assert got.pose.y == pytest.approx(-0.35, abs=1e-12)
    assert got.pose.yaw == pytest.approx(0.3, abs=1e-12)


def test_exact_stamp_returns_the_sample():
    """A stamp equal to a sample returns that sample."""
    buf = _line_buffer()
    got = buf.lookup(0.5)
    assert got.status == pb.EXACT
    assert (got.pose.x, got.pose.y) == pytest.approx((1.0, -0.5), abs=1e-12)


def test_yaw_takes_the_shorter_arc_across_pi():
    """Yaw interpolation crosses +-pi the short way."""
    buf = PoseBuffer()
    buf.add(0.0, Pose2D(0.0, 0.0, math.pi - 0.1))
    buf.add(1.0, Pose2D(0.0, 0.0, -math.pi + 0.1))
    yaw = buf.lookup(0.5).pose.yaw
    assert abs(wrap_angle(yaw - math.pi)) < 1e-12
    yaw = buf.lookup(0.25).pose.yaw
    assert wrap_angle(yaw - (math.pi - 0.05)) == pytest.approx(0.0, abs=1e-12)


def test_out_of_range_stamps_are_answered_clearly():
    """Empty, too old and too new stamps give a status and no pose."""
    assert PoseBuffer().lookup(1.0).status == pb.EMPTY
    buf = _line_buffer()
    old = buf.lookup(-0.2)
    assert old.status == pb.TOO_OLD and old.pose is None and not old.ok
    assert old.gap == pytest.approx(0.2)
    new = buf.lookup(1.3)
    assert new.status == pb.TOO_NEW and new.pose is None
    assert new.gap == pytest.approx(0.3)


def test_extrapolation_is_bounded_and_continues_the_motion():
    """Extrapolation continues the last motion, only up to the bound."""
    buf = _line_buffer()
    got = buf.lookup(1.05, max_extrapolation=0.1)
    assert got.status == pb.EXTRAPOLATED
    assert (got.pose.x, got.pose.y) == pytest.approx((2.1, -1.05), abs=1e-9)
    assert buf.lookup(1.2, max_extrapolation=0.1).status == pb.TOO_NEW
    single = PoseBuffer()
    single.add(0.0, Pose2D(1.0, 2.0, 0.5))
    held = single.lookup(0.05, max_extrapolation=0.1)
    assert held.status == pb.EXTRAPOLATED and held.pose == Pose2D(1.0, 2.0, 0.5)


def test_out_of_order_and_non_finite_samples_are_refused():
    """Old or non-finite samples are refused; an equal stamp replaces."""
    buf = _line_buffer()
    before = len(buf)
    assert buf.add(0.55, Pose2D(0.0, 0.0, 0.0)) == pb.OUT_OF_ORDER
    assert buf.add(2.0, Pose2D(math.nan, 0.0, 0.0)) == pb.NON_FINITE
    assert buf.add(math.inf, Pose2D(0.0, 0.0, 0.0)) == pb.NON_FINITE
    assert len(buf) == before
    assert buf.add(1.0, Pose2D(9.0, 9.0, 0.0)) == pb.REPLACED
    assert buf.newest == Pose2D(9.0, 9.0, 0.0) and len(buf) == before
    with pytest.raises(ValueError):
        buf.lookup(math.nan)


def test_length_is_bounded_and_oldest_dropped():
    """The buffer keeps at most max_length samples."""
    buf = PoseBuffer(max_length=5)
    for k in range(12):
        buf.add(float(k), Pose2D(float(k), 0.0, 0.0))
    assert len(buf) == 5
    assert buf.oldest_time == 7.0 and buf.newest_time == 11.0
    assert buf.lookup(6.5).status == pb.TOO_OLD
    buf.clear()
    assert len(buf) == 0 and buf.newest_time is None
    with pytest.raises(ValueError):
        PoseBuffer(max_length=1)


@settings(max_examples=60, deadline=None)
@given(v=st.floats(0.1, 2.0), omega=st.floats(-1.5, 1.5), t=st.floats(0.0, 9.9))
def test_interpolation_of_a_sampled_arc_is_close_to_the_arc(v, omega, t):
    """Interpolating a sampled unicycle arc stays on the arc."""
    dt = 0.05
    buf = PoseBuffer(max_length=400)
    pose = Pose2D(1.0, -2.0, 3.0)
    start = pose
    for k in range(201):
        buf.add(k * dt, pose)
        pose = propagate(pose, v, omega, dt)
    got = buf.lookup(t)
    truth = propagate(start, v, omega, t)
    # Chord error of a 0.05 s arc at these speeds is below 1e-3 m.
    assert math.hypot(got.pose.x - truth.x, got.pose.y - truth.y) < 1e-3
    assert abs(wrap_angle(got.pose.yaw - truth.yaw)) < 1e-9
