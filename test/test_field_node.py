"""The field node as a real process over DDS, on simulated time driven by the test."""

import math

from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from ros_harness import (DiagnosticsWatch, driver, node_process, spin_for,  # noqa: F401
                         spin_until)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Temperature

from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.params import resolve
from srcseek_ros.core.scenario import truth_from
from srcseek_ros.core.source_motion import SourceMotion
from srcseek_ros.core.unicycle import Pose2D
from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes._conversions import (clock_msg, ns_from_sec, ns_from_stamp,
                                            odometry_msg, stamp_from_ns)

pytestmark = pytest.mark.ros

FIELD = {'use_sim_time': True, 'field.amplitude': 12.0, 'field.sigma': 14.0,
         'field.noise_variance': 0.01, 'field.noise_bias': 0.2,
         'source.motion': 'straight', 'source.start': [5.0, -3.0], 'source.speed': 0.1,
         'source.heading': 0.3, 'sim.measurement_period': 0.1, 'sim.seed': 7}


def _readings_lost_first(first: float, replay, most: int = 5) -> int:
    """
    Return how many readings the node made before the first one this test received.

    The stream is reliable and volatile: a reading published before the node's writer has
    matched this test's reader is lost to it, yet it took its random draws.  The draws do
    not depend on where or when the reading was taken, so ``replay(k)``, the first
    received reading replayed after ``k`` skipped ones, finds how many.
    """
    for k in range(most + 1):
        if replay(k) == pytest.approx(first, abs=1e-9):
            return k
    raise AssertionError(f'the first reading {first} is no replay after 0-{most} lost ones')


def _pose(t):
    """Agent on a circle of radius 6 about (4, -2), 0.3 rad/s."""
    a = 0.3 * t
    return Pose2D(4.0 + 6.0 * math.cos(a), -2.0 + 6.0 * math.sin(a), a + math.pi / 2)


def test_field_samples_the_core_field_at_odometry_stamps(driver, ros_env, tmp_path):  # noqa: F811
    """Measurements replay the seeded core field exactly; truth follows the source motion."""
    node, ex = driver
    meas, truth = [], []
    node.create_subscription(Temperature, topics.MEASUREMENT, meas.append, qos.STREAM)
    node.create_subscription(PointStamped, topics.TRUTH, truth.append, qos.STREAM)
    clock = node.create_publisher(Clock, topics.CLOCK, qos.CLOCK)
    odom = node.create_publisher(Odometry, topics.ODOM, qos.STREAM)
    sent = {}
    with node_process('field', ros_env, FIELD, tmp_path) as proc:
        assert spin_until(ex, lambda: odom.get_subscription_count() > 0
                          and node.count_publishers(topics.MEASUREMENT) > 0, 20.0, proc)
        # Time runs but there is no odometry: no measurement.
        for k in range(1, 11):
            clock.publish(clock_msg(ns_from_sec(0.05 * k)))
            spin_for(ex, 0.02)
        assert meas == []
        # Odometry then clock, every 0.05 s of simulated time.
        for k in range(11, 131):
            ns = ns_from_sec(0.05 * k)
            pose = _pose(ns * 1e-9)
            sent[ns] = pose
            odom.publish(odometry_msg(stamp_from_ns(ns), pose, 1.8, 0.3, 'odom', 'base_link'))
            clock.publish(clock_msg(ns))
            spin_for(ex, 0.01)
        assert spin_until(ex, lambda: len(meas) >= 40 and len(truth) >= len(meas) - 5, 10.0,
                          proc)
        # Clock keeps running without odometry: no new stamps, so no duplicates.
        n = len(meas)
        last_ns = max(sent)
        for k in range(131, 151):
            clock.publish(clock_msg(ns_from_sec(0.05 * k)))
            spin_for(ex, 0.01)
        spin_for(ex, 0.3)
        assert all(ns_from_stamp(m.header.stamp) <= last_ns for m in meas[n:])
        assert proc.poll() is None

    field = GaussianField(12.0, 14.0, 0.01, 0.2)
    source = SourceMotion('straight', (5.0, -3.0), 0.1, 0.3, 0.0)
    stamps = [ns_from_stamp(m.header.stamp) for m in meas]
    assert stamps == sorted(set(stamps)), 'stamps must be unique and increasing'
    assert all(ns in sent for ns in stamps), 'a measurement carries an odometry stamp'

    def replay(lost):
        rng = np.random.default_rng(7)
        rng.standard_normal(lost)
        return field.sample(sent[stamps[0]].xy, source.position(stamps[0] * 1e-9), rng)

    rng = np.random.default_rng(7)
    rng.standard_normal(_readings_lost_first(meas[0].temperature, replay))
    truth_at = {ns_from_stamp(p.header.stamp): p for p in truth}
    residuals = []
    for m, ns in zip(meas, stamps):
        s = source.position(ns * 1e-9)
        p = truth_at.get(ns)
        if p is None:    # lost before the truth writer matched, as a reading can be
            assert ns < min(truth_at), 'only leading truth samples may be lost'
        else:
            assert (p.point.x, p.point.y) == pytest.approx((s[0], s[1]), abs=1e-12)
            assert p.header.frame_id == 'odom'
        assert m.header.frame_id == 'base_link'
        assert m.variance == pytest.approx(0.01)
        pose = sent[ns]
        assert m.temperature == pytest.approx(field.sample(pose.xy, s, rng), abs=1e-9)
        residuals.append(m.temperature - field.expected_measurement(pose.xy, s))
    # The noise is what it claims to be (loose bounds; n >= 40).
    r = np.array(residuals)
    assert abs(r.mean()) < 5 * 0.1 / math.sqrt(len(r))
    assert 0.3 * 0.01 < r.var() < 3.0 * 0.01


TRUTH = {'truth.amplitude': 24.0, 'truth.sigma_x': 20.0, 'truth.sigma_y': 10.0,
         'truth.orientation': 0.4, 'truth.background': 1.0, 'truth.second.amplitude': 3.0,
         'truth.second.offset': [6.0, 2.0], 'truth.sensor.bias': 0.3,
         'truth.sensor.drift_rate': 0.01, 'truth.sensor.noise_dof': 5.0,
         'truth.sensor.outlier_probability': 0.1}


def test_field_measures_the_truth_not_the_model(driver, ros_env, tmp_path):  # noqa: F811
    """With truth.* set, the readings are the core world's sensor, seeded as the batch's."""
    node, ex = driver
    meas = []
    diag = DiagnosticsWatch(node)
    node.create_subscription(Temperature, topics.MEASUREMENT, meas.append, qos.STREAM)
    clock = node.create_publisher(Clock, topics.CLOCK, qos.CLOCK)
    odom = node.create_publisher(Odometry, topics.ODOM, qos.STREAM)
    sent = {}
    with node_process('field', ros_env, dict(FIELD, **TRUTH), tmp_path) as proc:
        assert spin_until(ex, lambda: odom.get_subscription_count() > 0
                          and node.count_publishers(topics.MEASUREMENT) > 0, 20.0, proc)
        for k in range(1, 81):
            ns = ns_from_sec(0.05 * k)
            pose = _pose(ns * 1e-9)
            sent[ns] = pose
            odom.publish(odometry_msg(stamp_from_ns(ns), pose, 1.8, 0.3, 'odom', 'base_link'))
            clock.publish(clock_msg(ns))
            spin_for(ex, 0.01)
        assert spin_until(ex, lambda: len(meas) >= 30, 10.0, proc)
        assert spin_until(ex, lambda: diag.get('field', 'truth_differs_in') is not None,
                          10.0, proc)
    differs = diag.get('field', 'truth_differs_in')
    for name in ('amplitude', 'spread', 'background', 'second_source', 'noise_bias', 'drift',
                 'heavy_tails', 'outliers'):
        assert name in differs, name
    world = truth_from(resolve(dict(FIELD, **TRUTH)))
    model = GaussianField(12.0, 14.0, 0.01, 0.2)
    source = SourceMotion('straight', (5.0, -3.0), 0.1, 0.3, 0.0)
    stamps = [ns_from_stamp(m.header.stamp) for m in meas]
    assert stamps == sorted(set(stamps)) and all(ns in sent for ns in stamps)

    def after_lost(lost):
        sensor = world.sensor(7)
        for _ in range(lost):     # no drift walk here: a reading's draws are its own
            sensor.measure((0.0, 0.0), (0.0, 0.0), 0.0)
        return sensor

    def replay(lost):
        t = stamps[0] * 1e-9
        return after_lost(lost).measure(sent[stamps[0]].xy, source.position(t), t)

    sensor = after_lost(_readings_lost_first(meas[0].temperature, replay))
    off_model = []
    for m, ns in zip(meas, stamps):
        t = ns * 1e-9
        s = source.position(t)
        xy = sent[ns].xy
        assert m.temperature == pytest.approx(sensor.measure(xy, s, t), abs=1e-9)
        assert m.variance == pytest.approx(0.01)  # the stated R, not the true one
        off_model.append(m.temperature - model.expected_measurement(xy, s))
    # the model is wrong by about the true excess (A 24 vs 12, background 1): far off
    assert np.median(off_model) > 1.0
