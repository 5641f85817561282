"""
``python -m srcseek_ros robot`` against stand-in drivers under a robot's topic names.

``plant`` and ``field``, started on their own with remaps, stand in for a robot's base and
gas-sensor drivers (``/wheel/odometry``, ``/base/cmd_vel``, ``/gas_sensor/reading``); the
robot bring-up must find them through ``robot.remaps`` alone and converge as the sim does.
"""

import math
from pathlib import Path
import signal
import subprocess
import sys

import pytest
from rosbags.highlevel import AnyReader
import yaml

from srcseek_ros.bringup.processes import node_command
from srcseek_ros.bringup.robot import RobotConfig, unwatched_stop_warning
from srcseek_ros.core.params import ParamError

ROOT = Path(__file__).resolve().parent.parent
PRESET = ROOT / 'config' / 'paper_stationary.yaml'
REMAPS = ['odom:=/wheel/odometry', 'cmd_vel:=/base/cmd_vel',
          'measurement:=/gas_sensor/reading']


def test_robot_config_checks_remaps():
    """Malformed remap rules and unknown robot.* keys are refused with the offending entry."""
    ok = RobotConfig({'robot.remaps': REMAPS, 'robot.namespace': 'r1/'}, 'f.yaml')
    assert ok.remaps == REMAPS and ok.namespace == '/r1' and ok.exit_on_converged
    with pytest.raises(ParamError, match="'odom=/x'"):
        RobotConfig({'robot.remaps': ['odom=/x']}, 'f.yaml')
    with pytest.raises(ParamError, match="'odom:= /x'"):
        RobotConfig({'robot.remaps': ['odom:= /x']}, 'f.yaml')
    with pytest.raises(ParamError, match=r'unknown robot parameter\(s\): robot\.remap$'):
        RobotConfig({'robot.remap': []}, 'f.yaml')


def test_exit_at_the_first_stop_with_a_watch_is_warned_of():
    """robot.exit_on_converged true and guidance.resume_sigma > 0: the watch never acts."""
    exits = RobotConfig({}, 'f.yaml')
    holds = RobotConfig({'robot.exit_on_converged': False}, 'f.yaml')
    assert 'never acts' in unwatched_stop_warning(exits, {'guidance.resume_sigma': 5.0})
    assert unwatched_stop_warning(holds, {'guidance.resume_sigma': 5.0}) is None
    assert unwatched_stop_warning(exits, {'guidance.resume_sigma': 0.0}) is None


def test_example_config_is_valid():
    """config/robot_example.yaml parses, passes the core schema and its remaps are valid."""
    from srcseek_ros.core.params import load, read_params_file
    path = str(ROOT / 'config' / 'robot_example.yaml')
    load(path)
    cfg = RobotConfig(read_params_file(path, 'robot_bringup'), path)
    assert cfg.remaps == REMAPS


@pytest.mark.ros
def test_robot_bringup_converges_against_remapped_drivers(tmp_path, ros_env):
    """
    Estimator, guidance, recorder on sim time against plant + field under robot names.

    Converged: estimate within 1 m of the (known, stationary) source, the base within 3 m;
    the bag holds the robot's topic names; everything stops cleanly.
    """
    doc = yaml.safe_load(PRESET.read_text())
    doc['robot_bringup'] = {'ros__parameters': {'robot': {'remaps': REMAPS}}}
    # Sim time at 10x real time: the timeouts scaled as the sim bring-up scales them
    # (sim_node_params), or a loaded host's delivery delay trips the 1 s-sim defaults.
    core = doc['/**']['ros__parameters']
    core['guidance'].update(pose_timeout=3.0, measurement_timeout=5.0, estimate_timeout=5.0,
                            max_stamp_skew=30.0)
    core['estimator'].update(max_stamp_skew=30.0)
    params = tmp_path / 'robot.yaml'
    params.write_text(yaml.safe_dump(doc))
    source = doc['/**']['ros__parameters']['source']['start']
    drivers = {}
    logs = {}
    try:
        # field + estimator + guidance + recorder + the bring-up's monitor
        for name, extra, remaps in (
                ('plant', {'plant.real_time_factor': 10.0, 'plant.wait_for_subscribers': 5,
                           'plant.cmd_timeout': 1.5}, REMAPS[:2]),
                ('field', {'use_sim_time': True}, [REMAPS[0], REMAPS[2]])):
            logs[name] = open(tmp_path / f'{name}.log', 'w')
            drivers[name] = subprocess.Popen(node_command(name, str(params), extra, remaps),
                                             env=ros_env, stdout=logs[name],
                                             stderr=subprocess.STDOUT)
        out = tmp_path / 'run'
        proc = subprocess.Popen([sys.executable, '-m', 'srcseek_ros', 'robot', '--params',
                                 str(params), '--out', str(out), '--use-sim-time',
                                 '--duration', '300'],
                                env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        try:
            _, stderr = proc.communicate(timeout=200)
        except subprocess.TimeoutExpired:
            # Ctrl-C: the bring-up stops its own children in order before it exits
            proc.send_signal(signal.SIGINT)
            _, stderr = proc.communicate(timeout=60)
            pytest.fail(f'robot bring-up did not finish in time; stderr: {stderr[-2000:]}')
    finally:
        for p in drivers.values():
            p.send_signal(signal.SIGINT)
        codes = {n: p.wait(timeout=20) for n, p in drivers.items()}
        for f in logs.values():
            f.close()
    assert proc.returncode == 0, stderr[-3000:]
    assert codes == {'plant': 0, 'field': 0}
    summary = yaml.safe_load((out / 'summary.json').read_text())
    assert summary['ended'] == 'converged'
    assert math.dist(summary['final_estimate'], source) < 1.0
    assert math.dist(summary['final_agent'], source) < 3.0
    with AnyReader([out / 'bag']) as reader:
        topics = {c.topic for c in reader.connections}
    assert {'/wheel/odometry', '/base/cmd_vel', '/gas_sensor/reading', '/estimate',
            '/estimate/field', '/estimate/field_sd', '/guidance/state', '/clock'} <= topics
    assert not {'/odom', '/cmd_vel', '/measurement'} & topics
