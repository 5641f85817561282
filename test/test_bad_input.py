"""
Bad parameters and bad messages against the real node processes over DDS.

Each node executable refuses a bad parameter at start-up with one line and exit code 2;
run-time ``set_parameters`` are validated with a reason (and valid strategy changes take
effect at the next switching point); bad messages are rejected, counted and reported on
``/diagnostics`` while the outputs stay finite and the nodes stay alive.
"""

import math
import time

from geometry_msgs.msg import PoseWithCovarianceStamped, Twist
from nav_msgs.msg import Odometry
import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from ros_harness import (DiagnosticsWatch, driver, node_process, run_node_once,  # noqa: F401
                         spin_for, spin_until)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Temperature
from std_msgs.msg import Float64

from srcseek_ros.core.unicycle import Pose2D, propagate
from srcseek_ros.nodes import qos, topics
from srcseek_ros.nodes._conversions import (clock_msg, ns_from_sec, ns_from_stamp,
                                            odometry_msg, stamp_from_ns, temperature_msg,
                                            twist_msg)

pytestmark = pytest.mark.ros


# Every refusal is worded by the parameter schema: name, value, what is allowed.
@pytest.mark.parametrize('node, params, expect', [
    ('field', {'field.sigma': 0.0},
     'field.sigma=0.0 is not allowed: must be a finite float in [1e-06, 1000000.0]'),
    ('field', {'field.noise_variance': -0.01},
     'field.noise_variance=-0.01 is not allowed: must be a finite float in [1e-12,'),
    ('field', {'truth.amplitude': -1.0},
     'truth.amplitude=-1.0 is not allowed: must be a finite float in [0.0,'),
    ('field', {'truth.sensor.noise_dof': 1.5},
     'truth.sensor.noise_dof must be 0 (Gaussian) or > 2 (a Student-t with finite variance)'),
    ('estimator', {'field.noise_variance': -1.0},
     'field.noise_variance=-1.0 is not allowed: must be a finite float in [1e-12,'),
    ('estimator', {'estimator.pair_timeout': -1.0},
     'estimator.pair_timeout=-1.0 is not allowed: must be a finite float in [0.0, 60.0]'),
    ('guidance', {'guidance.strategy': 'nearest'},
     "guidance.strategy='nearest' is not allowed: must be one of 'est', 'info', 'joint'"),
    ('guidance', {'agent.speed': 2.0, 'guidance.max_speed': 1.0},
     'agent.speed=2.0 m/s exceeds guidance.max_speed=1.0 m/s'),
    ('plant', {'plant.max_speed': -1.0}, 'plant.max_speed=-1.0 is not allowed: must be'),
    ('plant', {'plant.limit_mode': 'hard'},
     "plant.limit_mode='hard' is not allowed: must be one of 'clip', 'reject'"),
    ('estimator', {'estimator.amplitude.prior_sd': 0.0},
     'estimator.amplitude.prior_sd=0.0 is not allowed: must be a finite float in [1e-09,'),
    ('estimator', {'estimator.sigma.prior_mean': -14.0},
     'estimator.sigma.prior_mean=-14.0 is not allowed: must be a finite float in [1e-06,'),
    ('estimator', {'estimator.model': 'bank', 'estimator.known_velocity': [0.1, 0.0]},
     "estimator known_velocity is the random_walk model's drift"),
    ('estimator', {'ekf.filter': 'particle'},
     'parameter ekf.filter was renamed estimator.filter'),
    ('recorder', {'recorder.output': 'x', 'recorder.chunk_size': 0},
     'recorder.chunk_size=0 is not allowed: must be a finite int in [1,'),
])
def test_bad_parameter_exits_2_with_one_line(node, params, expect, ros_env, tmp_path):
    """One line on stderr naming the parameter, the value and what is allowed; exit 2."""
    out = run_node_once(node, ros_env, params, tmp_path)
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert out.returncode == 2, out.stderr
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith('error: ') and expect in lines[0], lines[0]


GUIDANCE = {'use_sim_time': True, 'agent.speed': 1.0, 'agent.turn_rate': 2.0,
            'guidance.max_speed': 1.2, 'guidance.max_turn_rate': 2.5,
            'guidance.strategy': 'joint', 'guidance.lambda_mode': 'paper',
            'guidance.lambda_c': 2.0, 'guidance.switching': 'zigzag',
            'guidance.stop_rule': 'never', 'guidance.max_stamp_skew': 5.0}
ESTIMATE = (10.0, 5.0)
TRACE = 2.0


class Closed:
    """The test as plant, sensor, estimator and clock of a guidance process (lock step)."""

    def __init__(self, node, ex, proc):
        """Create the publishers and collectors."""
        self.node, self.ex, self.proc = node, ex, proc
        self.clock = node.create_publisher(Clock, topics.CLOCK, qos.CLOCK)
        self.odom = node.create_publisher(Odometry, topics.ODOM, qos.STREAM)
        self.meas = node.create_publisher(Temperature, topics.MEASUREMENT, qos.STREAM)
        self.est = node.create_publisher(PoseWithCovarianceStamped, topics.ESTIMATE,
                                         qos.STREAM)
        self.cmds, self.lams = [], []
        node.create_subscription(Twist, topics.CMD_VEL, self.cmds.append, qos.COMMAND)
        node.create_subscription(Float64, topics.LAMBDA, lambda m: self.lams.append(m.data),
                                 qos.STREAM)
        self.pose = Pose2D(0.0, 0.0, 0.0)
        self.ns = 0

    def ready(self):
        """Wait for the guidance process to match every topic."""
        return spin_until(self.ex, lambda: all(p.get_subscription_count() > 0 for p in (
            self.clock, self.odom, self.meas, self.est)) and self.node.count_publishers(
                topics.CMD_VEL) > 0, 30.0, self.proc)

    def estimate_msg(self):
        """Build the fixed estimate at the current time."""
        msg = PoseWithCovarianceStamped()
        msg.header.stamp = stamp_from_ns(self.ns)
        msg.header.frame_id = 'odom'
        msg.pose.pose.position.x, msg.pose.pose.position.y = ESTIMATE
        msg.pose.pose.orientation.w = 1.0
        msg.pose.covariance[0] = msg.pose.covariance[7] = TRACE / 2.0
        return msg

    def step(self):
        """
        Publish inputs, advance the clock 0.1 s and wait for the tick's command.

        With ticks on odometry the odometry runs the tick (its command may arrive before
        the clock moves), with ticks on the timer the clock does: count from before both.
        """
        n = len(self.cmds)
        stamp = stamp_from_ns(self.ns)
        self.odom.publish(odometry_msg(stamp, self.pose, 1.0, 0.0, 'odom', 'base_link'))
        self.meas.publish(temperature_msg(stamp, 1.0 + 1e-3 * (self.ns // 10 ** 8), 0.01,
                                          'base_link'))
        self.est.publish(self.estimate_msg())
        spin_for(self.ex, 0.005)
        self.ns += ns_from_sec(0.1)
        self.clock.publish(clock_msg(self.ns))
        got = spin_until(self.ex, lambda: len(self.cmds) > n, 10.0, self.proc)
        assert got or not self.cmds, 'guidance stopped commanding'
        c = self.cmds[-1] if self.cmds else Twist()
        self.pose = propagate(self.pose, c.linear.x, c.angular.z, 0.1)


def test_guidance_parameters_over_dds_and_bad_messages(driver, ros_env, tmp_path):  # noqa
    """Check SetParameters over DDS: bad ones refused with a reason, good ones at a switch."""
    node, ex = driver
    diag = DiagnosticsWatch(node)
    with node_process('guidance', ros_env, GUIDANCE, tmp_path) as proc:
        loop = Closed(node, ex, proc)
        assert loop.ready()
        loop.clock.publish(clock_msg(0))
        client = AsyncParameterClient(node, 'guidance')
        assert client.wait_for_services(20.0)
        while len(loop.lams) < 3:
            loop.step()
            assert loop.ns < ns_from_sec(60.0)
        # lambda = tr P / (tr P + c) = 2 / 4 with the paper's formula
        assert loop.lams == pytest.approx([0.5] * len(loop.lams))

        def set_params(*params):
            fut = client.set_parameters(list(params))
            assert spin_until(ex, fut.done, 10.0, proc)
            return fut.result().results

        bad = set_params(Parameter('guidance.strategy', value='nearest'))[0]
        assert not bad.successful and 'guidance.strategy' in bad.reason \
            and "'est', 'info', 'joint'" in bad.reason
        bad = set_params(Parameter('guidance.lambda_c', value=-1.0))[0]
        assert not bad.successful and 'lambda_c' in bad.reason
        fixed = set_params(Parameter('agent.speed', value=0.5))[0]
        assert not fixed.successful and 'cannot change while guidance runs' in fixed.reason
        n = len(loop.lams)
        ok = set_params(Parameter('guidance.lambda_c', value=6.0))[0]
        assert ok.successful, ok.reason
        assert len(loop.lams) == n, 'no switching point is created by a parameter change'
        while len(loop.lams) < n + 2:
            loop.step()
        assert loop.lams[n:] == pytest.approx([0.25] * (len(loop.lams) - n))
        ok = set_params(Parameter('guidance.strategy', value='info'))[0]
        assert ok.successful
        n = len(loop.lams)
        while len(loop.lams) < n + 2:
            loop.step()
        assert loop.lams[n:] == [0.0] * (len(loop.lams) - n)

        # Bad messages: counted per reason, commands stay finite, node alive.
        stamp = stamp_from_ns(loop.ns)
        loop.meas.publish(temperature_msg(stamp, math.nan, 0.01, 'base_link'))
        loop.meas.publish(temperature_msg(stamp, 1e9, 0.01, 'base_link'))
        loop.meas.publish(temperature_msg(stamp_from_ns(loop.ns - ns_from_sec(0.2)), 1.0,
                                          0.01, 'base_link'))
        loop.meas.publish(temperature_msg(stamp_from_ns(loop.ns + ns_from_sec(100.0)), 1.0,
                                          0.01, 'base_link'))
        bad_odom = odometry_msg(stamp, loop.pose, 1.0, 0.0, 'odom', 'base_link')
        bad_odom.pose.pose.position.y = math.inf
        loop.odom.publish(bad_odom)
        est = loop.estimate_msg()
        est.pose.covariance[0] = math.nan
        loop.est.publish(est)
        # guidance keeps only the newest estimate (qos.LATEST): let it take the bad one
        # before the next step's good one replaces it
        spin_for(ex, 0.5)
        for _ in range(15):
            loop.step()
        want = {'measurement_non_finite': 1, 'measurement_out_of_range': 1,
                'measurement_out_of_order': 1, 'measurement_stamp_in_future': 1,
                'odom_non_finite': 1, 'estimate_invalid': 1}
        assert spin_until(ex, lambda: all(diag.count('guidance', k) >= v
                                          for k, v in want.items()), 15.0, proc), \
            {k: diag.get('guidance', k) for k in want}
        assert diag.get('guidance', 'lambda_c') == '6.0'
        assert diag.get('guidance', 'strategy') == 'info'
        assert all(math.isfinite(c.linear.x) and math.isfinite(c.angular.z)
                   for c in loop.cmds)
        assert proc.poll() is None
    assert proc.returncode == 0


def test_estimator_rejects_stamps_range_and_gates_outliers(driver, ros_env,  # noqa: F811
                                                           tmp_path):
    """Future/past stamps, impossible values and gated outliers: counted, estimate finite."""
    node, ex = driver
    diag = DiagnosticsWatch(node)
    odom = node.create_publisher(Odometry, topics.ODOM, qos.STREAM)
    meas = node.create_publisher(Temperature, topics.MEASUREMENT, qos.STREAM)
    estimates = []
    node.create_subscription(PoseWithCovarianceStamped, topics.ESTIMATE, estimates.append,
                             qos.STREAM)
    params = {'estimator.gate_sigma': 3.0, 'estimator.max_stamp_skew': 30.0,
              'estimator.diagnostics_period': 0.2}
    with node_process('estimator', ros_env, params, tmp_path) as proc:
        assert spin_until(ex, lambda: odom.get_subscription_count() > 0
                          and meas.get_subscription_count() > 0
                          and node.count_publishers(topics.ESTIMATE) > 0, 30.0, proc)
        now = node.get_clock().now().nanoseconds   # both on wall time
        at = Pose2D(15.0, 15.0, 0.0)                # the EKF's initial estimate: H = 0

        def odometry_known():
            for k in range(3):  # same stamps again replace the samples: harmless
                odom.publish(odometry_msg(stamp_from_ns(now + k * 10 ** 8), at, 0.0, 0.0,
                                          'odom', 'base_link'))
            spin_for(ex, 0.3)
            return diag.count('estimator', 'odom') >= 3
        assert spin_until(ex, odometry_known, 20.0, proc)
        meas.publish(temperature_msg(stamp_from_ns(now + 10 ** 8), 12.0, 0.01, 'base_link'))
        for k in range(3, 6):   # odometry past the stamp, should the first be lost
            odom.publish(odometry_msg(stamp_from_ns(now + k * 10 ** 8), at, 0.0, 0.0,
                                      'odom', 'base_link'))
        assert spin_until(ex, lambda: len(estimates) == 1, 10.0, proc), diag.latest
        # innovation -11 with S = R = 0.01: far outside a 3 sigma gate
        meas.publish(temperature_msg(stamp_from_ns(now + 2 * 10 ** 8), 1.0, 0.01, 'base_link'))
        meas.publish(temperature_msg(stamp_from_ns(now + 2 * 10 ** 8 + 1), 1e6, 0.01,
                                     'base_link'))
        meas.publish(temperature_msg(stamp_from_ns(now + ns_from_sec(3600.0)), 12.0, 0.01,
                                     'base_link'))
        meas.publish(temperature_msg(stamp_from_ns(now - ns_from_sec(3600.0)), 12.0, 0.01,
                                     'base_link'))
        odom.publish(odometry_msg(stamp_from_ns(now + ns_from_sec(3600.0)), at, 0.0, 0.0,
                                  'odom', 'base_link'))
        want = {'gated': 1, 'out_of_range': 1, 'stamp_in_future': 2, 'stamp_too_old': 1}
        assert spin_until(ex, lambda: all(diag.count('estimator', k) >= v
                                          for k, v in want.items()), 15.0, proc), diag.latest
        # the gated reading publishes the predicted state, as the batch hands it on: the
        # position untouched by the outlier, nothing from the rejected ones
        assert spin_until(ex, lambda: len(estimates) == 2, 5.0, proc)
        spin_for(ex, 0.5)
        assert len(estimates) == 2
        estimates.sort(key=lambda e: ns_from_stamp(e.header.stamp))   # by stamp
        assert [ns_from_stamp(e.header.stamp) for e in estimates] == [now + 10 ** 8,
                                                                      now + 2 * 10 ** 8]
        for e in estimates:
            assert all(math.isfinite(v) for v in (e.pose.pose.position.x,
                                                  e.pose.pose.position.y, *e.pose.covariance))
        a, b = (e.pose.pose.position for e in estimates)
        assert (b.x, b.y) == (a.x, a.y)
        assert diag.levels.get('estimator') is not None
        assert proc.poll() is None
    assert proc.returncode == 0


def test_plant_and_field_report_bad_input_on_diagnostics(driver, ros_env, tmp_path):  # noqa
    """Non-finite/excessive Twist at the plant, non-finite odometry at the field: counted."""
    node, ex = driver
    diag = DiagnosticsWatch(node)
    cmd = node.create_publisher(Twist, topics.CMD_VEL, qos.COMMAND)
    odoms = []
    node.create_subscription(Odometry, topics.ODOM, odoms.append, qos.SENSOR_IN)
    plant = {'plant.real_time_factor': 2.0, 'plant.diagnostics_period': 0.2}
    field = {'use_sim_time': True, 'field.diagnostics_period': 0.2}
    with node_process('plant', ros_env, plant, tmp_path) as plant_p, \
            node_process('field', ros_env, field, tmp_path) as field_p:
        assert spin_until(ex, lambda: cmd.get_subscription_count() > 0 and 'plant' in
                          diag.latest and 'field' in diag.latest, 30.0, plant_p)
        cmd.publish(twist_msg(math.inf, 0.1))   # COMMAND QoS keeps only the newest
        assert spin_until(ex, lambda: diag.count('plant', 'non_finite') >= 1, 20.0, plant_p)
        cmd.publish(twist_msg(1e9, -1e9))
        bad = Odometry()
        bad.pose.pose.position.x = math.nan
        bad.pose.pose.orientation.w = 1.0
        bad.header.stamp = stamp_from_ns(ns_from_sec(1e6))
        pub = node.create_publisher(Odometry, topics.ODOM, qos.STREAM)
        assert spin_until(ex, lambda: pub.get_subscription_count() >= 1, 20.0, field_p)
        # One sample right after matching can miss a best-effort subscriber (the field's
        # SENSOR_IN), so both bad inputs are repeated until they are counted.
        last = [0.0]

        def counted() -> bool:
            if time.monotonic() - last[0] > 0.2:
                pub.publish(bad)
                cmd.publish(twist_msg(1e9, -1e9))
                last[0] = time.monotonic()
            return (diag.count('plant', 'non_finite') >= 1
                    and diag.count('plant', 'clipped') >= 1
                    and diag.count('field', 'bad_odometry') >= 1)

        assert spin_until(ex, counted, 20.0, plant_p), \
            (diag.latest['plant'], diag.latest.get('field'))
        mine = [o for o in odoms if o.header.stamp.sec < 10 ** 5]
        assert mine and all(math.isfinite(o.pose.pose.position.x) for o in mine)
        assert plant_p.poll() is None and field_p.poll() is None
