"""
``analyze`` on bags written by an independent writer (``rosbags``), checked by hand.

The bags come from a core closed-loop run (``keep_trace=True``): poses, truth and the
switching points from the run; measurements regenerated from the run's seed and the EKF
rerun on them (checked against the trace) to get the full covariance.  Expected metrics
are computed here with numpy, not with the package's metric code.
"""

import json
import math
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, \
    QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

from srcseek_ros.analysis.bagread import read_run, TopicNames
from srcseek_ros.analysis.summary import NO_FIELD, REESTIMATED_FIELD, summarize
from srcseek_ros.analyze import analyze_bag
from srcseek_ros.batch import load_scenario_params
from srcseek_ros.core import closed_loop
from srcseek_ros.core.ekf import SourceEstimator
from srcseek_ros.core.scenario import scenario_from

ROOT = Path(__file__).resolve().parent.parent
PYTHON = sys.executable
TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
DT = 0.1


def _qos(reliable=True, latched=False, depth=10):
    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, depth,
               QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
               zero, zero, QosLiveliness.AUTOMATIC, zero, False)


def simulate(duration=90.0, motion='straight', seed=3, strategy='est'):
    """Run the closed loop; return it with per-tick rows, measurements and full EKF covariance."""
    overrides = {'sim.duration': duration, 'guidance.strategy': strategy,
                 'guidance.stop_rule': 'never', 'agent.start': [12.0, 14.0, 0.0],
                 'source.motion': motion, 'source.speed': 0.1 if motion != 'stationary'
                 else 0.0}
    p = load_scenario_params(str(ROOT / 'config' / 'paper_stationary.yaml'), overrides)
    sc = scenario_from(p)
    run = closed_loop.run(sc, seed=seed, keep_trace=True)
    noise = np.random.default_rng(seed).standard_normal(int(duration / DT) + 2)
    ekf = SourceEstimator(sc.field, sc.estimator)
    rows = []
    prev = None
    for k, (t, x, y, yaw, tx, ty, ex, ey, trp, *_) in enumerate(run['trace']):
        z = sc.field.measure((x, y), (tx, ty), noise[k])
        if prev is not None:
            ekf.predict(t - prev)
        ekf.update(z, (x, y))
        prev = t
        pos, cov = ekf.position, ekf.position_covariance
        assert math.hypot(pos[0] - ex, pos[1] - ey) < 1e-9, 'EKF rerun departs from the trace'
        rows.append({'t': t, 'x': x, 'y': y, 'yaw': yaw, 'tx': tx, 'ty': ty, 'z': z,
                     'ex': pos[0], 'ey': pos[1], 'pxx': cov[0, 0], 'pxy': cov[0, 1],
                     'pyy': cov[1, 1]})
    return {'scenario': sc, 'params': p, 'run': run, 'rows': rows}


def _header(t, frame='odom'):
    ns = int(round(t * 1e9))
    return T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
        sec=ns // 10 ** 9, nanosec=ns % 10 ** 9), frame_id=frame)


def _quat(yaw):
    return T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=math.sin(yaw / 2),
                                             w=math.cos(yaw / 2))


def _point(x, y):
    return T['geometry_msgs/msg/Point'](x=float(x), y=float(y), z=0.0)


def _vec(x, y):
    return T['geometry_msgs/msg/Vector3'](x=float(x), y=float(y), z=0.0)


def field_at(t):
    """Return the synthetic field estimate at ``t``: (A, sigma, b) and sds, settling."""
    decay = math.exp(-t / 20.0)
    value = (100.0 * (1.0 + 0.5 * decay), 5.0 * (1.0 + 0.3 * decay), 0.2 * decay)
    sd = (30.0 * decay + 1.0, 1.5 * decay + 0.1, 0.05 * decay + 0.01)
    return value, sd


def write_bag(path, sim, namespace='', truth=True, clock=True, skip=(), odom_every=1,
              switch_log_delay=None, converged=None, drop=None, odom_tail=0, field=False,
              states=()):
    """
    Write the run as a rosbag2 MCAP bag with the graph's topics (rosbags' writer).

    ``switch_log_delay(i)`` (s) delays the log time of switching point ``i`` past its
    stamp (delivery order); ``converged = (stamp_s, state_log_s)`` adds guidance/converged
    stamped ``stamp_s`` and the ``converged`` state logged at ``state_log_s`` (a list of
    such pairs: one per stop); ``states``: more ``(log_s, state)`` on guidance/state;
    ``drop(topic, t)`` leaves a message out; ``odom_tail`` more odometry samples of the
    last pose follow the run, 0.1 s apart, with no measurement or truth (a sensor stopped).
    ``field`` adds estimate/field and estimate/field_sd (:func:`field_at`) with every
    estimate, on its stamp.
    """
    rows, switches = sim['rows'], sim['run']['switches']
    msgs = []
    ns = namespace.rstrip('/')
    topics = {
        'odom': ('nav_msgs/msg/Odometry', _qos(depth=50)),
        'measurement': ('sensor_msgs/msg/Temperature', _qos(depth=50)),
        'source/truth': ('geometry_msgs/msg/PointStamped', _qos()),
        'estimate': ('geometry_msgs/msg/PoseWithCovarianceStamped', _qos(depth=50)),
        'cmd_vel': ('geometry_msgs/msg/Twist', _qos(depth=1)),
        'guidance/switch_point': ('geometry_msgs/msg/PoseStamped', _qos()),
        'guidance/direction': ('geometry_msgs/msg/Vector3Stamped', _qos()),
        'guidance/lambda': ('std_msgs/msg/Float64', _qos()),
        'guidance/state': ('std_msgs/msg/String', _qos(latched=True, depth=1)),
    }
    if field:
        topics['estimate/field'] = ('geometry_msgs/msg/Vector3Stamped', _qos(depth=50))
        topics['estimate/field_sd'] = ('geometry_msgs/msg/Vector3Stamped', _qos(depth=50))
    if converged is not None:
        topics['guidance/converged'] = ('geometry_msgs/msg/PoseStamped', _qos(latched=True))
    if not truth:
        del topics['source/truth']
    for name in skip:
        topics.pop(name, None)

    def add(t, name, msg):
        if name in topics and not (drop and drop(name, t)):
            msgs.append((int(round(t * 1e9)), name, msg))

    add(0.0, 'guidance/state', T['std_msgs/msg/String'](data='initial_loop'))
    for k, r in enumerate(rows):
        t = r['t']
        if clock:
            msgs.append((int(round(t * 1e9)), '/clock', T['rosgraph_msgs/msg/Clock'](
                clock=_header(t).stamp)))
        odom = T['nav_msgs/msg/Odometry'](
            header=_header(t), child_frame_id='base_link',
            pose=T['geometry_msgs/msg/PoseWithCovariance'](
                pose=T['geometry_msgs/msg/Pose'](position=_point(r['x'], r['y']),
                                                 orientation=_quat(r['yaw'])),
                covariance=np.zeros(36)),
            twist=T['geometry_msgs/msg/TwistWithCovariance'](
                twist=T['geometry_msgs/msg/Twist'](linear=_vec(0.6, 0), angular=_vec(0, 0)),
                covariance=np.zeros(36)))
        if k % odom_every == 0 or k == len(rows) - 1:
            add(t, 'odom', odom)
        if k == len(rows) - 1:
            for j in range(1, odom_tail + 1):
                tail = TS.deserialize_cdr(TS.serialize_cdr(odom, odom.__msgtype__),
                                          odom.__msgtype__)
                tail.header = _header(t + j * DT)
                add(t + j * DT, 'odom', tail)
        add(t, 'measurement', T['sensor_msgs/msg/Temperature'](
            header=_header(t, 'base_link'), temperature=r['z'], variance=0.01))
        add(t, 'source/truth', T['geometry_msgs/msg/PointStamped'](
            header=_header(t), point=_point(r['tx'], r['ty'])))
        cov = np.zeros(36)
        cov[0], cov[1], cov[6], cov[7] = r['pxx'], r['pxy'], r['pxy'], r['pyy']
        add(t, 'estimate', T['geometry_msgs/msg/PoseWithCovarianceStamped'](
            header=_header(t), pose=T['geometry_msgs/msg/PoseWithCovariance'](
                pose=T['geometry_msgs/msg/Pose'](position=_point(r['ex'], r['ey']),
                                                 orientation=_quat(0.0)), covariance=cov)))
        for name, v in zip(('estimate/field', 'estimate/field_sd'), field_at(t)):
            add(t, name, T['geometry_msgs/msg/Vector3Stamped'](
                header=_header(t), vector=T['geometry_msgs/msg/Vector3'](
                    x=float(v[0]), y=float(v[1]), z=float(v[2]))))
        if k + 1 < len(rows):
            w = math.remainder(rows[k + 1]['yaw'] - r['yaw'], 2 * math.pi) / DT
            twist = T['geometry_msgs/msg/Twist'](linear=_vec(0.6, 0), angular=_vec(0, w))
            add(t, 'cmd_vel', twist)
    for i, s in enumerate(switches):
        stamp = s['time_s']
        t = stamp + (switch_log_delay(i) if switch_log_delay else 0.0)
        d = np.subtract(s['estimate'], s['agent'])
        d = d / np.linalg.norm(d)
        add(t, 'guidance/switch_point', T['geometry_msgs/msg/PoseStamped'](
            header=_header(stamp), pose=T['geometry_msgs/msg/Pose'](
                position=_point(*s['agent']), orientation=_quat(math.atan2(d[1], d[0])))))
        add(t, 'guidance/direction', T['geometry_msgs/msg/Vector3Stamped'](
            header=_header(stamp), vector=_vec(*d)))
        add(t, 'guidance/lambda', T['std_msgs/msg/Float64'](data=float(s['lam'])))
        if i == 0:
            add(t, 'guidance/state', T['std_msgs/msg/String'](data='seeking'))
    for stamp, state_log in [] if converged is None else (
            [converged] if isinstance(converged, tuple) else converged):
        add(state_log, 'guidance/state', T['std_msgs/msg/String'](data='converged'))
        add(state_log + 0.01, 'guidance/converged', T['geometry_msgs/msg/PoseStamped'](
            header=_header(stamp), pose=T['geometry_msgs/msg/Pose'](
                position=_point(0.0, 0.0), orientation=_quat(0.0))))
    for state_log, state in states:
        add(state_log, 'guidance/state', T['std_msgs/msg/String'](data=state))
    msgs.sort(key=lambda m: m[0])
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for name, (type_name, qos) in topics.items():
            full = name if name.startswith('/') else f'{ns}/{name}'
            conns[name] = w.add_connection(full, type_name, typestore=TS,
                                           offered_qos_profiles=[qos])
        if clock:
            conns['/clock'] = w.add_connection('/clock', 'rosgraph_msgs/msg/Clock', typestore=TS,
                                               offered_qos_profiles=[_qos(depth=1)])
        for log_ns, name, msg in msgs:
            w.write(conns[name], log_ns, TS.serialize_cdr(msg, msg.__msgtype__))
    return Path(path)


def expected_metrics(sim):
    """Metrics of the run computed here, from the rows and switch records."""
    rows = sim['rows']
    t = np.array([r['t'] for r in rows])
    xy = np.array([[r['x'], r['y']] for r in rows])
    truth = np.array([[r['tx'], r['ty']] for r in rows])
    est = np.array([[r['ex'], r['ey']] for r in rows])
    trp = np.array([r['pxx'] + r['pyy'] for r in rows])
    d = np.hypot(*(xy - truth).T)
    near = np.nonzero(d <= 2.0)[0]
    sw = []
    source = sim['scenario'].source
    for i, s in enumerate(sim['run']['switches']):
        j = np.nonzero(t <= s['time_s'] + 1e-6)[0][-1]
        tr = source.position(s['time_s'])
        sw.append({'loop': i + 1, 'time_s': s['time_s'], 'agent': s['agent'],
                   'estimate': est[j].tolist(), 'truth': [tr[0], tr[1]],
                   'estimation_error_m': float(np.hypot(*(est[j] - tr))),
                   'distance_m': float(np.hypot(*(np.array(s['agent']) - tr))),
                   'trace_p': float(trp[j]), 'lam': s['lam']})
    return {
        'path_length_m': float(np.hypot(*np.diff(xy, axis=0).T).sum()),
        'min_distance_m': float(d.min()),
        'time_to_2m_s': float(t[near[0]]) if near.size else None,
        'terminal_error_m': float(np.hypot(*(est[-1] - truth[-1]))),
        'final_distance_m': float(d[-1]),
        'loops': len(sw),
        'switches': sw,
    }


def run_cli(*args, cwd=None, env=None):
    """Run ``python -m srcseek_ros ARGS``; returns the completed process."""
    return subprocess.run([PYTHON, '-m', 'srcseek_ros', *map(str, args)], cwd=cwd or ROOT,
                          capture_output=True, text=True, timeout=120, env=env)


@pytest.fixture(scope='module')
def sim():
    """Simulate a 90 s straight-line run (shared by the module)."""
    return simulate()


@pytest.fixture(scope='module')
def bag(sim, tmp_path_factory):
    """Write the run as a bag."""
    return write_bag(tmp_path_factory.mktemp('bags') / 'run', sim, field=True)


def _close(a, b, tol=1e-6):
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_close(x, y, tol) for x, y in zip(a, b))
    return abs(a - b) <= tol * max(1.0, abs(b))


def test_summary_matches_independent_metrics(sim, bag, tmp_path):
    """summary.json equals metrics computed here; all four figures and the report exist."""
    out = tmp_path / 'out'
    res = run_cli('analyze', bag, '--out', out)
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / 'summary.json').read_text())
    exp = expected_metrics(sim)
    m = summary['metrics']
    assert exp['loops'] >= 5 and exp['time_to_2m_s'] is not None
    for key in ('path_length_m', 'min_distance_m', 'time_to_2m_s', 'terminal_error_m',
                'final_distance_m', 'loops'):
        assert _close(m[key], exp[key]), (key, m[key], exp[key])
    assert len(summary['switches']) == exp['loops']
    for got, want in zip(summary['switches'], exp['switches']):
        for key, value in want.items():
            assert _close(got[key], value), (got['loop'], key, got[key], value)
    assert summary['skipped'] == {}
    for name in ('trajectory.png', 'error_vs_loop.png', 'distance_vs_loop.png', 'trace_p.png',
                 'field_parameters.png'):
        assert (out / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
        assert f']({name})' in (out / 'report.md').read_text()


def _field_expected(t):
    value, sd = field_at(t)
    return {k: {'value': v, 'sd': d}
            for k, v, d in zip(('amplitude', 'sigma', 'background'), value, sd)}


def test_field_estimate_in_summary_and_report(sim, bag, tmp_path):
    """The final estimate/field and sd are the summary's and the report's, with the figure."""
    out = tmp_path / 'out'
    s = analyze_bag(str(bag), out, TopicNames(), False)
    last = sim['rows'][-1]['t']
    f = s['field_estimate']
    assert f['samples'] == len(sim['rows'])
    assert _close(f['time_s'], last - s['start_time_s'])
    for key, want in _field_expected(last).items():
        assert _close(f[key]['value'], want['value']) and _close(f[key]['sd'], want['sd'])
    assert json.loads((out / 'summary.json').read_text())['field_estimate'] == f
    assert 'field estimate' not in s['skipped']
    text = (out / 'report.md').read_text()
    section = text.split('## Field estimate', 1)[1].split('\n## ', 1)[0]
    assert '| parameter | final value | final sd | unit |' in section
    value, sd = field_at(last)
    assert f'| amplitude A | {value[0]:.4f} | {sd[0]:.4f} | field units |' in section
    assert f'| spread sigma | {value[1]:.4f} | {sd[1]:.4f} | m |' in section
    assert f'| background b | {value[2]:.4f} | {sd[2]:.4f} | field units |' in section
    assert (out / 'field_parameters.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert '](field_parameters.png)' in text and 'field_parameters.png' in s['figures']


def test_bag_without_field_estimate_analyses_as_before(sim, bag, tmp_path):
    """An older bag (no estimate/field): same metrics, no field section, one skipped entry."""
    out = tmp_path / 'out'
    old = analyze_bag(str(write_bag(tmp_path / 'old', sim)), out, TopicNames(), False)
    new = summarize(read_run(bag))
    assert old['field_estimate'] is None
    assert old['skipped'] == {'field estimate': NO_FIELD}
    assert old['warnings'] == new['warnings'] == []
    assert old['metrics'] == new['metrics'] and old['switches'] == new['switches']
    text = (out / 'report.md').read_text()
    assert '## Field estimate' not in text and 'field_parameters' not in text
    assert not (out / 'field_parameters.png').exists()


def test_field_estimate_namespaced_sd_paired_by_stamp(sim, tmp_path):
    """A namespaced bag's field is found; an sd missing for the last stamp is none, not another."""
    last = sim['rows'][-1]['t']
    bag = write_bag(tmp_path / 'ns', sim, namespace='/robot1', field=True,
                    drop=lambda name, t: name == 'estimate/field_sd' and t == last)
    run = read_run(bag)
    assert run.names['field'] == '/robot1/estimate/field'
    assert len(run.field) == len(sim['rows'])
    assert np.isnan(run.field['amplitude_sd'][-1]) and not np.isnan(run.field['sigma_sd'][-2])
    f = summarize(run)['field_estimate']
    assert _close(f['amplitude']['value'], field_at(last)[0][0])
    assert f['amplitude']['sd'] is None and f['sigma']['sd'] is None
    reest = summarize(run, run.estimate)
    assert reest['field_estimate'] is None
    assert reest['skipped']['field estimate'] == REESTIMATED_FIELD


def test_run_end_and_loops_come_from_stamps_not_delivery(sim, tmp_path):
    """
    Switching points stamped at or before the converging one count, whatever their order.

    The ``converged`` state (a String, no header) is logged before the last switching
    points arrive, and those arrive out of order; ``guidance/converged`` carries the
    converging switching point's stamp, and the loops and the run's end follow it.
    """
    switches = sim['run']['switches']
    k = len(switches) - 3  # converge at the third-last switching point
    t_conv = switches[k]['time_s']
    delays = {k - 1: 0.3, k: 0.2}  # the last two that count arrive late, in reverse order
    bag = write_bag(tmp_path / 'late', sim, converged=(t_conv, t_conv - 0.05),
                    switch_log_delay=lambda i: delays.get(i, 0.0))
    s = summarize(read_run(bag))
    assert s['metrics']['loops'] == k + 1
    assert [w['time_s'] for w in s['switches']] == pytest.approx(
        [w['time_s'] - s['start_time_s'] for w in switches[:k + 1]])
    assert s['metrics']['duration_s'] <= t_conv - s['start_time_s'] + 1e-9
    # a bag from before guidance/converged: the state's log time ends the run, as it did
    old = summarize(read_run(write_bag(tmp_path / 'old', sim)))
    assert old['metrics']['loops'] == len(switches)


def test_a_stop_left_does_not_end_the_run(sim, tmp_path):
    """
    A watched stop guidance left does not end the run (guidance.resume_sigma).

    The run ends at the last stop guidance did not leave, or with the recording; a hold at
    a stop (measurements lapsed) does not count as leaving it.
    """
    switches = sim['run']['switches']
    n = len(switches)
    first, second = switches[n // 3]['time_s'], switches[2 * n // 3]['time_s']
    whole = summarize(read_run(write_bag(tmp_path / 'whole', sim)))['metrics']
    # stopped, sought again, stopped again and held: the run ends at the second stop
    twice = summarize(read_run(write_bag(
        tmp_path / 'twice', sim, converged=[(first, first + 0.05), (second, second + 0.05)],
        states=[(first + 5.0, 'initial_loop'), (first + 15.0, 'seeking')])))['metrics']
    assert twice['loops'] == 2 * n // 3 + 1 and twice['stops'] == 2 and twice['ends_at_stop']
    # stopped and sought again, never stopped after: the run ends with the recording
    left = summarize(read_run(write_bag(
        tmp_path / 'left', sim, converged=[(first, first + 0.05)],
        states=[(first + 5.0, 'initial_loop')])))['metrics']
    assert left['loops'] == n and left['stops'] == 1 and not left['ends_at_stop']
    assert left['duration_s'] == pytest.approx(whole['duration_s'])
    assert left['final_distance_m'] == pytest.approx(whole['final_distance_m'])
    # a stop whose measurements lapsed (holding) and came back (converged again, a state
    # only: guidance/converged is published once per stop) is still where the run ends
    held = summarize(read_run(write_bag(
        tmp_path / 'held', sim, converged=[(first, first + 0.05)],
        states=[(first + 5.0, 'holding'), (first + 9.0, 'converged')])))
    assert held['metrics']['loops'] == n // 3 + 1 and held['metrics']['stops'] == 1
    assert held['metrics']['ends_at_stop']
    assert held['metrics']['duration_s'] <= first - held['start_time_s'] + 1e-9
    assert whole['stops'] == 0 and not whole['ends_at_stop']


@pytest.mark.parametrize('case, warns', [
    ('whole run', False),
    ('shut-down tail', False),   # odometry after the sensor stopped: an expected edge
    ('truth ends early', True),  # truth lost while the sensor ran on
    ('truth starts late', True),  # the recorder missed the truth's first seconds
])
def test_truth_coverage_warns_only_when_something_is_lost(sim, tmp_path, case, warns):
    """Poses without truth while the sensor ran are a warning; the run's edges are not."""
    t_first = sim['rows'][0]['t']
    kwargs = {
        'whole run': {},
        'shut-down tail': {'odom_tail': 50},
        'truth ends early': {'drop': lambda name, t: name == 'source/truth' and t > 60},
        'truth starts late': {'drop': lambda name, t: name == 'source/truth'
                              and t < t_first + 10},
    }[case]
    s = summarize(read_run(write_bag(tmp_path / 'b', sim, **kwargs)))
    coverage = [w for w in s['warnings'] if 'truth sample' in w]
    assert bool(coverage) == warns, s['warnings']
    if case == 'shut-down tail':
        assert s['metrics']['final_distance_m'] is not None


def test_bag_without_truth_skips_what_needs_it(sim, tmp_path):
    """Without source/truth: the rest is produced, the skipped items say why."""
    bag = write_bag(tmp_path / 'robot', sim, truth=False)
    out = tmp_path / 'out'
    res = run_cli('analyze', bag, '--out', out)
    assert res.returncode == 0, res.stderr
    s = json.loads((out / 'summary.json').read_text())
    exp = expected_metrics(sim)
    assert _close(s['metrics']['path_length_m'], exp['path_length_m'])
    assert s['metrics']['loops'] == exp['loops']
    for key in ('terminal_error_m', 'final_distance_m', 'min_distance_m', 'time_to_2m_s'):
        assert s['metrics'][key] is None
        assert 'source/truth' in s['skipped'][key]
    assert 'figure: error_vs_loop.png' in s['skipped']
    assert not (out / 'error_vs_loop.png').exists()
    assert (out / 'trajectory.png').exists() and (out / 'trace_p.png').exists()
    assert all(sw['truth'] is None and sw['trace_p'] is not None for sw in s['switches'])
    assert 'Skipped' in (out / 'report.md').read_text()
    assert 'skipped' in res.stdout


def test_namespace_detected_and_explicit(sim, tmp_path):
    """A namespaced recording is found by detection and by --namespace."""
    bag = write_bag(tmp_path / 'ns', sim, namespace='/robot1', clock=False)
    for extra in ((), ('--namespace', 'robot1')):
        out = tmp_path / ('out' + str(len(extra)))
        res = run_cli('analyze', bag, '--out', out, *extra)
        assert res.returncode == 0, res.stderr
        s = json.loads((out / 'summary.json').read_text())
        assert s['topic_names']['odom'] == '/robot1/odom'
        assert s['metrics']['loops'] == len(sim['run']['switches'])
    res = run_cli('analyze', bag, '--out', tmp_path / 'x', '--namespace', 'robot2')
    assert res.returncode == 1
    assert '/robot2/odom not in the bag' in res.stderr and 'Traceback' not in res.stderr


def test_bare_mcap_and_topic_override(sim, tmp_path):
    """A bare .mcap reads; a topic override points at a missing topic."""
    bag = write_bag(tmp_path / 'renamed', sim, skip=('cmd_vel',))
    mcap = next(bag.glob('*.mcap'))
    res = run_cli('analyze', mcap, '--out', tmp_path / 'o')
    assert res.returncode == 0, res.stderr
    res = run_cli('analyze', mcap, '--out', tmp_path / 'o2', '--topic-truth', '/nothing')
    assert res.returncode == 0, res.stderr
    s = json.loads((tmp_path / 'o2' / 'summary.json').read_text())
    assert s['metrics']['terminal_error_m'] is None


def _assert_clean_failure(res, *words):
    assert res.returncode == 1, (res.returncode, res.stdout, res.stderr)
    assert 'Traceback' not in res.stderr and res.stderr.startswith('error: ')
    for w in words:
        assert w in res.stderr, (w, res.stderr)


def test_bad_bags_fail_cleanly(bag, sim, tmp_path):
    """Truncated, corrupt, non-MCAP, empty and topic-less bags: message, exit 1."""
    mcap = next(bag.glob('*.mcap'))
    data = mcap.read_bytes()
    truncated = tmp_path / 'truncated.mcap'
    truncated.write_bytes(data[:len(data) // 2])
    _assert_clean_failure(run_cli('analyze', truncated, '--out', tmp_path / 'a'), 'truncated',
                          'srcseek_ros recover')
    _assert_clean_failure(run_cli('analyze', truncated, '--out', tmp_path / 'a2',
                                  '--allow-truncated'), 'no messages', 'truncated')
    tail_cut = tmp_path / 'tail_cut.mcap'  # summary and footer lost, every chunk complete
    tail_cut.write_bytes(data[:-200])
    res = run_cli('analyze', tail_cut, '--out', tmp_path / 'b', '--allow-truncated')
    assert res.returncode == 0, res.stderr
    assert 'truncated' in res.stderr
    corrupt = tmp_path / 'corrupt.mcap'
    corrupt.write_bytes(data[:8] + b'\xff' * 64 + data[72:])  # garbled first record
    _assert_clean_failure(run_cli('analyze', corrupt, '--out', tmp_path / 'c'), 'corrupt')
    garbage = tmp_path / 'garbage.mcap'
    garbage.write_bytes(b'not a bag at all' * 10)
    _assert_clean_failure(run_cli('analyze', garbage, '--out', tmp_path / 'd'), 'not an MCAP')
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    _assert_clean_failure(run_cli('analyze', empty, '--out', tmp_path / 'e'), 'empty')
    nothing = tmp_path / 'nomsg'
    with Writer(nothing, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        w.add_connection('/odom', 'nav_msgs/msg/Odometry', typestore=TS)
    _assert_clean_failure(run_cli('analyze', nothing, '--out', tmp_path / 'f'), 'no messages')
    noodom = write_bag(tmp_path / 'noodom', sim, skip=('odom',))
    _assert_clean_failure(run_cli('analyze', noodom, '--out', tmp_path / 'g'),
                          'required topic', '/odom')
    _assert_clean_failure(run_cli('analyze', tmp_path / 'missing', '--out', tmp_path / 'h'),
                          'no such file')
    (tmp_path / 'emptydir').mkdir()
    _assert_clean_failure(run_cli('analyze', tmp_path / 'emptydir'), 'no .mcap')


def test_comparison_of_batch_json_and_bags(sim, bag, tmp_path):
    """Batch JSON and a bag side by side; medians per loop checked here."""
    jsons = []
    for strategy in ('est', 'joint'):
        path = tmp_path / f'{strategy}.json'
        res = run_cli('batch', '--params', ROOT / 'config' / 'paper_stationary.yaml',
                      '--strategy', strategy, '--seeds', '2', '--duration', '60',
                      '--quiet', '--json', path)
        assert res.returncode == 0, res.stderr
        jsons.append(path)
    out = tmp_path / 'cmp'
    res = run_cli('analyze', *jsons, bag, '--out', out)
    assert res.returncode == 0, res.stderr
    doc = json.loads((out / 'comparison.json').read_text())
    assert [e['label'] for e in doc['inputs']] == ['est', 'joint', 'run']
    est = json.loads(jsons[0].read_text())
    first = [r['switches'][0]['estimation_error_m'] for r in est['runs']]
    curve = doc['curves']['est']['estimation_error_m']
    assert curve['loop'][0] == 1 and curve['n'][0] == 2
    assert _close(curve['median'][0], float(np.median(first)))
    bag_curve = doc['curves']['run']['distance_m']
    exp = expected_metrics(sim)['switches']
    assert _close(bag_curve['median'], [s['distance_m'] for s in exp])
    assert (out / 'comparison.png').read_bytes()[:4] == b'\x89PNG'
    bad = tmp_path / 'bad.json'
    bad.write_text('{"runs": 3}')
    _assert_clean_failure(run_cli('analyze', bad, '--out', tmp_path / 'z'), 'not a batch report')


def test_comparison_groups_batch_files_by_method_then_strategy(tmp_path):
    """Peers' batch files beside the paper's: grouped by method, labelled by method."""
    jsons = []
    for extra in (['--method', 'esc'], ['--strategy', 'est'], ['--method', 'mts'],
                  ['--strategy', 'joint']):
        path = tmp_path / f'{extra[1]}.json'
        res = run_cli('batch', '--params', ROOT / 'config' / 'paper_stationary.yaml', *extra,
                      '--seeds', '2', '--duration', '40', '--quiet', '--json', path)
        assert res.returncode == 0, res.stderr
        jsons.append(path)
    out = tmp_path / 'cmp'
    res = run_cli('analyze', *jsons, '--out', out)
    assert res.returncode == 0, res.stderr
    doc = json.loads((out / 'comparison.json').read_text())
    assert [(e['label'], e['method']) for e in doc['inputs']] == [
        ('est', 'switched_turn'), ('joint', 'switched_turn'), ('mts', 'mts'), ('esc', 'esc')]
    esc = json.loads(jsons[0].read_text())
    assert doc['inputs'][3]['summary']['runs'] == len(esc['runs']) == 2
    assert doc['inputs'][3]['summary']['terminal_error_m']['n'] == 0   # no estimate
    text = (out / 'report.md').read_text()
    assert '| esc | esc |' in text and '| est | switched_turn (est) |' in text


@pytest.mark.ros
def test_bag_recorded_by_the_real_graph(tmp_path, ros_env, ros_domain):
    """
    ``sim`` records the DDS graph; analyze agrees with the bag read by rosbags' reader.

    The field estimate too: the summary's final one is a recorded estimate/field (and sd of
    the same stamp), and the report shows its section and figure.
    """
    from rosbags.rosbag2 import Reader
    run_dir = tmp_path / 'sim'
    res = subprocess.run([PYTHON, '-m', 'srcseek_ros', 'sim', '--params',
                          str(ROOT / 'config' / 'paper_stationary.yaml'), '--duration', '40',
                          '--rtf', '10', '--out', str(run_dir), '--domain-id', str(ros_domain)],
                         env=ros_env, cwd=ROOT, capture_output=True, text=True, timeout=300)
    bag = run_dir / 'bag'
    # 1 = a node did not stop cleanly; the bag is still complete (the recorder stops last).
    assert res.returncode in (0, 1) and (bag / 'metadata.yaml').is_file(), res.stderr[-3000:]
    series = {'/odom': [], '/estimate': [], '/source/truth': [], '/guidance/switch_point': []}
    fields = {'/estimate/field': {}, '/estimate/field_sd': {}}
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic in series or c.topic in fields]
        for conn, _, raw in reader.messages(connections=conns):
            msg = TS.deserialize_cdr(raw, conn.msgtype)
            t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            if conn.topic in fields:
                v = msg.vector
                fields[conn.topic][round(t, 6)] = (v.x, v.y, v.z)
                continue
            p = msg.pose.pose.position if conn.topic in ('/odom', '/estimate') else \
                msg.point if conn.topic == '/source/truth' else msg.pose.position
            series[conn.topic].append((t, p.x, p.y))
    odom = np.array(sorted(series['/odom']))
    est = np.array(sorted(series['/estimate']))
    truth = np.array(sorted(series['/source/truth']))
    out = tmp_path / 'analysis'
    res = run_cli('analyze', bag, '--out', out)
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / 'summary.json').read_text())
    m = summary['metrics']
    assert m['loops'] == len(series['/guidance/switch_point'])
    f = summary['field_estimate']
    assert f is not None and f['samples'] > 10
    stamp = round(summary['start_time_s'] + f['time_s'], 6)
    value, sd = fields['/estimate/field'][stamp], fields['/estimate/field_sd'][stamp]
    for i, key in enumerate(('amplitude', 'sigma', 'background')):
        assert _close(f[key]['value'], value[i]) and _close(f[key]['sd'], sd[i])
    assert '## Field estimate' in (out / 'report.md').read_text()
    assert (out / 'field_parameters.png').is_file()
    assert len(odom) > 100 and len(est) > 10
    assert _close(m['path_length_m'], float(np.hypot(*np.diff(odom[:, 1:], axis=0).T).sum()))
    tx = np.interp(odom[-1, 0], truth[:, 0], truth[:, 1])
    ty = np.interp(odom[-1, 0], truth[:, 0], truth[:, 2])
    assert _close(m['terminal_error_m'], math.hypot(est[-1, 1] - tx, est[-1, 2] - ty))
    assert _close(m['final_distance_m'], math.hypot(odom[-1, 1] - tx, odom[-1, 2] - ty))
