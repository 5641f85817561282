"""
Part 3c's latency probe: the matching on synthetic receipt logs, and the probe over DDS.

The synthetic graph: /clock every 50 ms of sim time at RTF 1, a measurement stamped
``100 k + 50`` ms, its estimate, and guidance's tick at ``100 k`` ms; every delay is
known, so every hop is known exactly on each time base.
"""

import json
import signal
import subprocess
import sys
import time

import pytest

from srcseek_ros.bench.latency import analyse, CLOCK, CMD, EST, MEAS, ODOM, tick_phase

MS = 1_000_000
W0 = 10_000 * MS  # wall (publish) time of sim 0
SYS0 = 5_000 * MS  # the probe's monotonic clock is offset from the system clock


def _log(n_ticks=40, phase=0, received=True):
    """Publish times from the schedule; callback = publish + a delay per topic."""
    delay = {MEAS: 1.0, EST: 1.2, CMD: 1.5, CLOCK: 0.8}  # probe callback delay (ms)
    rx = {MEAS: 0.3, EST: 0.4, CMD: 0.2, CLOCK: 0.1}  # DDS reception delay (ms)

    def times(key, pub):
        cb = int(pub + delay[key] * MS) - SYS0
        return [cb, pub, int(pub + rx[key] * MS) if received else 0]

    log = {MEAS: [], EST: [], CMD: [], CLOCK: []}
    for i in range(2 * n_ticks + 2):
        sim = i * 50 * MS
        pub = times(CLOCK, W0 + sim)
        log[CLOCK].append([pub[0], sim] + pub[1:])
    for k in range(n_ticks):
        m = k * 100 * MS + 50 * MS
        mt = times(MEAS, W0 + m + MS // 2)
        log[MEAS].append([mt[0], m] + mt[1:])
        if k != 7:  # measurement 7 never fused
            et = times(EST, W0 + m + 3 * MS)
            log[EST].append([et[0], m] + et[1:])
        log[CMD].append(times(CMD, W0 + k * 100 * MS + phase + int(0.7 * MS)))
    return log


def _check(hops, m2e, e2c, wait, beyond, n_est):
    for key, want in (('measurement_to_estimate_ms', m2e), ('estimate_to_cmd_vel_ms', e2c),
                      ('estimate_to_next_tick_cmd_vel_ms', e2c),
                      ('estimate_to_tick_ms', wait),
                      ('estimate_to_cmd_vel_beyond_tick_ms', beyond)):
        q = hops[key]
        assert q['p50'] == pytest.approx(want, abs=1e-6), key
        assert q['max'] == pytest.approx(want, abs=1e-6), key
        assert q['n'] == (n_est + 1 if key.startswith('measurement') else n_est), key


def test_hops_on_every_time_base():
    res = analyse(_log(), 0.1)
    assert res['tick_phase_ms'] == 0.0 and res['tick_phase_seen_ms'] == 0.0
    assert res['counts'] == {MEAS: 40, EST: 39, CMD: 40, CLOCK: 82, ODOM: 0}
    assert res['tick_source'] == 'timer'
    # the last estimate (stamp 3950 ms) has no later command: 38 matched
    _check(res['publish'], 2.5, 47.7, 47.0, 0.7, 38)
    _check(res['callback'], 2.7, 48.0, 46.6, 1.4, 38)
    _check(res['dds_receipt'], 2.6, 47.5, 46.7, 0.8, 38)
    assert res['publish']['measurement_to_estimate_ms']['n'] == 39


def test_a_command_sent_before_the_estimate_arrived_is_not_the_one_using_it():
    """Guidance answers its tick 60 ms late: the first cmd_vel after an estimate is stale."""
    log = _log()
    log[CMD] = [[c + 60 * MS, s + 60 * MS, r + 60 * MS] for c, s, r in log[CMD]]
    res = analyse(log, 0.1)['publish']
    # estimate at 100 k + 53: the command of tick 100 k arrives at 100 k + 60.7 (first
    # after it, 7.7 ms), the one of tick 100 (k + 1) at 100 k + 160.7
    assert res['estimate_to_cmd_vel_ms']['p50'] == pytest.approx(7.7)
    assert res['estimate_to_tick_ms']['p50'] == pytest.approx(47.0)
    assert res['estimate_to_next_tick_cmd_vel_ms']['p50'] == pytest.approx(107.7)
    assert res['estimate_to_cmd_vel_beyond_tick_ms']['p50'] == pytest.approx(60.7)


def _odometry_log():
    """Ticks on odometry: the plant's /clock of a step goes out 2 ms after its odometry."""
    log = _log()
    log[ODOM] = []
    for row in log[CLOCK]:
        if row[1] % (100 * MS) == 0:  # odometry every control period, on the tick
            log[ODOM].append([row[0] - 2 * MS, row[1], row[2] - 2 * MS, row[3] - 2 * MS])
    # guidance answers the odometry 0.7 ms after it was published: before the /clock
    log[CMD] = [[c - 2 * MS, s - 2 * MS, r - 2 * MS] for c, s, r in log[CMD]]
    return log


def test_odometry_ticks_are_timed_by_the_odometry_not_the_clock():
    """Timed by /clock, a command sent before the step's /clock would count a period late."""
    log = _odometry_log()
    res = analyse(log, 0.1, tick_source='odometry')
    assert res['tick_source'] == 'odometry' and res['counts'][ODOM] == 41
    _check(res['publish'], 2.5, 45.7, 45.0, 0.7, 38)
    late = analyse(log, 0.1)['publish']  # the same log timed by /clock
    assert late['estimate_to_cmd_vel_beyond_tick_ms']['p50'] == pytest.approx(98.7)


def test_a_tick_source_needs_its_trigger_in_the_log():
    with pytest.raises(ValueError, match='odometry in the probe log'):
        analyse(_log(), 0.1, tick_source='odometry')
    with pytest.raises(ValueError, match="tick_source 'wall'"):
        analyse(_log(), 0.1, tick_source='wall')


def test_no_reception_stamps_and_a_window():
    res = analyse(_log(received=False), 0.1, start_s=1.0, end_s=2.0)
    assert 'dds_receipt' not in res and 'publish' in res
    assert res['counts'][EST] == 10  # stamps 1050 ... 1950 ms
    assert res['publish']['estimate_to_cmd_vel_ms']['n'] == 10


def test_tick_phase_is_found():
    """Guidance ticks 50 ms off the /clock's 100 ms grid: the wait shrinks to match."""
    res = analyse(_log(phase=50 * MS), 0.1, phase_s=0.05)
    assert res['tick_phase_ms'] == 50.0 and res['tick_phase_seen_ms'] == 50.0
    # estimate at 100 k + 53 ms, next tick at 100 (k + 1) + 50 ms
    assert res['publish']['estimate_to_tick_ms']['p50'] == pytest.approx(97.0)
    assert res['publish']['estimate_to_cmd_vel_beyond_tick_ms']['p50'] == pytest.approx(0.7)
    assert tick_phase(__import__('numpy').array([150, 250, 260, 350]), 100) == 50


def test_empty_log_gives_empty_figures():
    res = analyse({}, 0.1)
    assert res['callback']['estimate_to_cmd_vel_ms'] == {'p50': None, 'p99': None,
                                                         'max': None, 'n': 0}


@pytest.mark.ros
def test_probe_logs_a_real_graph_over_dds(ros_env, in_process_ros, tmp_path):
    """The probe process receives what an rclpy node publishes, with stamps and DDS times."""
    import rclpy
    from geometry_msgs.msg import PoseWithCovarianceStamped, Twist
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Temperature

    from srcseek_ros.bench.latency_probe import PROBE

    out = tmp_path / 'probe.json'
    probe = subprocess.Popen([sys.executable, '-m', 'srcseek_ros.bench.latency_probe',
                              '--out', str(out)], env=ros_env, stdout=subprocess.PIPE,
                             text=True)
    assert probe.stdout.readline().startswith('latency_probe: subscribed')
    rclpy.init()
    node = rclpy.create_node('fake_graph')
    pubs = {'m': node.create_publisher(Temperature, 'measurement', PROBE),
            'e': node.create_publisher(PoseWithCovarianceStamped, 'estimate', PROBE),
            'c': node.create_publisher(Twist, 'cmd_vel', PROBE),
            'o': node.create_publisher(Odometry, 'odom', PROBE),
            'k': node.create_publisher(Clock, '/clock', PROBE)}
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and any(p.get_subscription_count() == 0
                                                  for p in pubs.values()):
            time.sleep(0.1)
        assert all(p.get_subscription_count() for p in pubs.values())
        for k in range(1, 21):
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = k // 10, (k % 10) * 100_000_000
            pubs['k'].publish(clock)
            m = Temperature()
            m.header.stamp = clock.clock
            pubs['m'].publish(m)
            e = PoseWithCovarianceStamped()
            e.header.stamp = clock.clock
            pubs['e'].publish(e)
            pubs['c'].publish(Twist())
            o = Odometry()
            o.header.stamp = clock.clock
            pubs['o'].publish(o)
            time.sleep(0.01)
        time.sleep(1.0)  # reliable delivery to the probe (order is checked by stamp)
    finally:
        node.destroy_node()
        rclpy.shutdown()
        probe.send_signal(signal.SIGTERM)
        probe.wait(timeout=60)
    assert probe.returncode == 0
    log = json.loads(out.read_text())
    stamps = sorted(row[1] for row in log[EST])
    assert stamps == [k * 100_000_000 for k in range(1, 21)]
    assert sorted(row[1] for row in log[MEAS]) == stamps
    assert sorted(row[1] for row in log[ODOM]) == stamps
    assert len(log[CMD]) == 20 and len(log[CLOCK]) == 20
    assert all(row[2] > 0 for row in log[EST])  # DDS source timestamps present
    res = analyse(log, 0.1, tick_source='odometry')
    assert res['publish']['measurement_to_estimate_ms']['n'] == 20
    assert res['callback']['measurement_to_estimate_ms']['n'] == 20


def _goal_run(rtf, bringup, repeat, m2e, beyond, dropped=0):
    q = {'measurement_to_estimate_ms': {'p50': 1.0, 'p99': m2e, 'max': m2e + 1, 'n': 600},
         'estimate_to_cmd_vel_beyond_tick_ms': {'p50': 1.0, 'p99': beyond, 'max': 9.0,
                                                'n': 599}}
    return {'rtf': rtf, 'bringup': bringup, 'repeat': repeat, 'dropped': dropped,
            'probe': {'publish': q, 'callback': {}}}


def test_latency_goals_count_the_repeats_within_5_ms_per_rtf_and_bringup():
    """Part 3c's goal table: each repeat's p99 kept, the count within the goal, per cell."""
    from srcseek_ros.bench.report import _latency_goal_table
    from srcseek_ros.bench.ros_cost import latency_goals
    runs = [_goal_run(1.0, 'events', 1, 4.2, 5.7), _goal_run(10.0, 'events', 1, 6.0, 3.0, 2),
            _goal_run(1.0, 'events', 2, 5.0, 4.9), _goal_run(10.0, 'events', 2, 7.0, 3.5),
            _goal_run(1.0, 'events', 3, 6.1, 5.01)]
    runs.append({'rtf': 1.0, 'bringup': 'events', 'repeat': 4, 'ended': 'bench_error'})
    goals = {(g['rtf'], g['bringup']): g for g in latency_goals(runs)}
    one = goals[(1.0, 'events')]
    assert one['runs'] == 4 and one['dropped'] == 0
    m2e = one['hops']['measurement_to_estimate_ms']
    assert m2e['p99_ms'] == [4.2, 5.0, 6.1] and m2e['within_goal'] == 2
    assert m2e['measured'] == 3 and m2e['median_p99_ms'] == 5.0
    assert one['hops']['estimate_to_cmd_vel_beyond_tick_ms']['within_goal'] == 1
    ten = goals[(10.0, 'events')]
    assert ten['dropped'] == 2
    assert ten['hops']['measurement_to_estimate_ms']['within_goal'] == 0
    assert ten['hops']['estimate_to_cmd_vel_beyond_tick_ms']['within_goal'] == 2
    table = _latency_goal_table({'repeats': 4, 'goals': latency_goals(runs)})
    assert '| 1 | events | 4 | 0 | 4.20, 5.00, 6.10 | 2 of 3 | 5.70, 4.90, 5.01 | 1 of 3 |' \
        in table
    assert '| 10 | events | 2 | 2 | 6.00, 7.00 | 0 of 2 | 3.00, 3.50 | 2 of 2 |' in table
    assert _latency_goal_table({'runs': runs}) == []


def test_latency_repeats_must_be_positive(tmp_path):
    """``--latency-repeats 0`` is refused by the parser, and by the part itself."""
    from srcseek_ros.bench import cli, ros_cost
    with pytest.raises(SystemExit) as e:
        cli.build_parser().parse_args(['--latency-repeats', '0'])
    assert e.value.code == 2
    assert cli.build_parser().parse_args(['--latency-repeats', '3']).latency_repeats == 3
    with pytest.raises(ValueError, match='repeats'):
        ros_cost.run_latency_part(tmp_path / 'p.yaml', [1.0], 1.0, tmp_path, repeats=0)
