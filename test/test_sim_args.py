"""``sim --set``: parsed and checked as ``batch --set``, routed only to the declaring nodes."""

import json
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
import yaml

from srcseek_ros.batch import load_scenario_params
from srcseek_ros.bringup import sim
from srcseek_ros.core.scenario import scenario_from

ROOT = Path(__file__).resolve().parent.parent
PAPER = str(ROOT / 'config' / 'paper_stationary.yaml')


def test_set_values_go_only_to_the_nodes_that_declare_them():
    overrides = {'truth.amplitude': 24, 'truth.second.offset': [1, 2],
                 'estimator.filter': 'particle', 'field.sigma': 10, 'sim.duration': 30}
    p = load_scenario_params(PAPER, overrides)
    routed = sim.overrides_by_node(p, overrides)
    assert routed['field'] == {'truth.amplitude': 24.0, 'truth.second.offset': (1.0, 2.0),
                               'field.sigma': 10.0}
    assert isinstance(routed['field']['truth.amplitude'], float)  # as the node declares it
    assert routed['estimator'] == {'estimator.filter': 'particle', 'field.sigma': 10.0}
    assert routed['guidance'] == {'field.sigma': 10.0}
    assert routed['plant'] == {} and routed['recorder'] == {}
    for name in ('estimator', 'guidance', 'plant', 'recorder'):
        assert not [k for k in routed[name] if k.startswith('truth.')]


def test_bad_set_values_stop_sim_with_one_line_before_anything_starts(tmp_path, capsys):
    for bad, word in ((['truth.amplitude=-3'], 'truth.amplitude'),
                      (['truth.bogus=1'], 'truth.bogus'),
                      (['truth.amplitude'], 'NAME=VALUE'),
                      (['truth.second.amplitude=20'], 'truth.second.amplitude'),
                      (['ekf.filter=particle'], 'estimator.filter')):
        out = tmp_path / 'run'
        argv = ['--params', PAPER, '--out', str(out), '--domain-id', '0']
        for item in bad:
            argv += ['--set', item]
        assert sim.main(argv) == 2, bad
        err = capsys.readouterr().err.strip()
        assert err.startswith('error:') and word in err and len(err.splitlines()) == 1, err
        assert not out.exists()


def test_sim_ticks_guidance_on_odometry_unless_told_otherwise(tmp_path, capsys):
    """Ticks on odometry by default; the params file or ``--tick-source`` choose the timer."""
    def tick_source(params):
        return sim.sim_node_params(params, 10.0, None, tmp_path / 'bag')['guidance'].get(
            'guidance.tick_source')
    assert tick_source(PAPER) == sim.SIM_TICK_SOURCE == 'odometry'
    doc = yaml.safe_load(Path(PAPER).read_text())
    doc['/**']['ros__parameters']['guidance']['tick_source'] = 'timer'
    timer = tmp_path / 'timer.yaml'
    timer.write_text(yaml.safe_dump(doc))
    assert tick_source(str(timer)) is None        # the params file's value stands
    assert sim.parse_args(['--params', PAPER]).tick_source is None
    assert sim.parse_args(['--params', PAPER, '--tick-source', 'timer']).tick_source == 'timer'
    with pytest.raises(SystemExit) as e:
        sim.parse_args(['--params', PAPER, '--tick-source', 'clock'])
    assert e.value.code == 2 and '--tick-source' in capsys.readouterr().err


@pytest.mark.ros
def test_startup_timeout_is_an_option_with_a_checked_value(capsys):
    """``--startup-timeout``: default 120 s, a non-positive value is refused (exit 2)."""
    assert sim.parse_args(['--params', PAPER]).startup_timeout == sim.STARTUP_TIMEOUT_S == 120
    assert sim.parse_args(['--params', PAPER, '--startup-timeout', '300']).startup_timeout == 300
    for bad in ('0', '-5', 'nan'):
        with pytest.raises(SystemExit) as e:
            sim.parse_args(['--params', PAPER, '--startup-timeout', bad])
        assert e.value.code == 2
        assert '--startup-timeout must be > 0' in capsys.readouterr().err


def test_the_plant_takes_one_step_per_callback_composed_or_under_a_timer_guidance():
    """Catching up makes /clock jump: not under one executor, nor for a sim-time timer."""
    assert not sim.one_step_per_callback({}, False, 'odometry')
    assert sim.one_step_per_callback({}, True, 'odometry')
    assert sim.one_step_per_callback({}, False, 'timer')
    assert not sim.one_step_per_callback({'plant.max_catch_up_steps': 4}, False, 'timer')
    assert not sim.one_step_per_callback({'plant.max_catch_up_steps': 4}, True, 'odometry')


def test_sim_measures_the_set_truth_and_only_field_reads_it(ros_env, ros_domain, tmp_path):
    """A short graph run with ``--set truth.*``: the bag's readings are the truth's."""
    out = tmp_path / 'run'
    argv = [sys.executable, '-m', 'srcseek_ros', 'sim', '--params', PAPER, '--rtf', '4',
            '--duration', '3', '--out', str(out), '--domain-id', str(ros_domain),
            '--set', 'truth.amplitude=24', '--set', 'truth.background=2.0']
    proc = subprocess.run(argv, env=ros_env, cwd=str(ROOT), capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['overrides'] == {'truth.amplitude': 24.0, 'truth.background': 2.0}
    sc = scenario_from(load_scenario_params(PAPER, summary['overrides']))
    readings = []
    with AnyReader([out / 'bag']) as reader:
        poses = {}
        cons = [c for c in reader.connections if c.topic in ('/odom', '/measurement')]
        for con, _, raw in reader.messages(connections=cons):
            msg = reader.deserialize(raw, con.msgtype)
            ns = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
            if con.topic == '/odom':
                poses[ns] = (msg.pose.pose.position.x, msg.pose.pose.position.y)
            else:
                readings.append((ns, msg.temperature))
    assert len(readings) >= 10
    truth, model = [], []
    for ns, z in readings:
        xy = poses[ns]
        s = sc.source.position(ns * 1e-9)
        truth.append(z - sc.truth.mean_reading(xy, s))
        model.append(z - sc.field.expected_measurement(xy, s))
    # residuals against the truth are the sensor noise (sd 0.1); against the model ~2.8
    assert abs(float(np.median(truth))) < 0.1 and max(map(abs, truth)) < 0.6
    assert float(np.median(model)) > 2.0
    logs = {name: (out / 'logs' / f'{name}.log').read_text() for name in ('field', 'estimator')}
    assert 'truth differs from the model in amplitude, background' in logs['field']
    assert 'truth' not in logs['estimator']
