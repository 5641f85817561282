"""
``--executor``: a node's choice of rclpy executor, and ``sim``/``robot`` passing it on.

Unit tests of the command-line split; a node refusing what it cannot run on (one line,
exit 2); the bring-ups' argument checks.  The graph on the EventsExecutor over DDS is
test_sim_events.py.
"""

import subprocess
import sys

import pytest
from ros_harness import ROOT

from srcseek_ros.bringup import robot
from srcseek_ros.bringup.processes import executor_args, node_command
from srcseek_ros.bringup.sim import parse_args, SIM_EXECUTOR
from srcseek_ros.nodes._common import EXECUTORS, split_executor, StartupError


def test_the_flag_is_taken_off_before_ros_args_only():
    ros = ['--ros-args', '-p', 'a:=1']
    assert split_executor(ros) == ('single', ros)
    assert split_executor(['--executor', 'events', '--ros-args', '-r', '__ns:=/a']) == (
        'events', ['--ros-args', '-r', '__ns:=/a'])
    assert split_executor(['--executor=single', 'x']) == ('single', ['x'])
    # after --ros-args it is rclpy's (and would be refused there), not ours
    kind, rest = split_executor(['--ros-args', '--executor', 'events'])
    assert kind == 'single' and rest == ['--ros-args', '--executor', 'events']
    assert split_executor([]) == ('single', [])
    assert set(EXECUTORS) == {'single', 'events'}


@pytest.mark.parametrize('argv, says', [
    (['--executor', 'multi'], "'multi': must be one of single, events"),
    (['--executor'], 'needs a value'),
    (['--executor', '--ros-args'], 'needs a value'),
    (['--executor='], "'': must be one of"),
])
def test_a_bad_executor_is_refused_in_one_line(argv, says):
    with pytest.raises(StartupError, match='--executor') as e:
        split_executor(argv)
    assert says in str(e.value) and '\n' not in str(e.value)


def test_node_commands_carry_the_executor_to_every_node():
    for name in ('estimator', 'recorder'):
        cmd = node_command(name, 'p.yaml', {'a': 1}, executor='events')
        i = cmd.index('--ros-args')
        assert cmd[i - 2:i] == ['--executor', 'events'] and cmd[i - 3] == name
    assert '--executor' not in node_command('estimator', 'p.yaml')
    assert executor_args('events') == ['--executor', 'events']
    assert executor_args('single') == []
    with pytest.raises(ValueError, match="executor 'multi'"):
        executor_args('multi')


@pytest.mark.parametrize('argv, says', [
    (['--executor', 'events', '--composed'], '--executor events does not go with --composed'),
    (['--executor', 'multi'], '--executor multi needs --composed'),
])
def test_sim_refuses_executor_and_bringup_that_do_not_go_together(argv, says, capsys):
    with pytest.raises(SystemExit) as e:
        parse_args(['--params', 'x.yaml'] + argv)
    assert e.value.code == 2 and says in capsys.readouterr().err


def test_sim_runs_the_processes_on_events_and_composed_on_single_by_default():
    args = parse_args(['--params', 'x.yaml'])
    assert args.executor == SIM_EXECUTOR == 'events' and not args.composed
    assert parse_args(['--params', 'x.yaml', '--composed']).executor == 'single'
    assert parse_args(['--params', 'x.yaml', '--executor', 'single']).executor == 'single'


def test_robot_takes_the_executor_of_its_nodes(capsys):
    assert robot.parse_args(['--params', 'x.yaml', '--executor', 'events']).executor == 'events'
    assert robot.parse_args(['--params', 'x.yaml']).executor == 'single'
    with pytest.raises(SystemExit):
        robot.parse_args(['--params', 'x.yaml', '--executor', 'multi'])
    assert "invalid choice: 'multi'" in capsys.readouterr().err


@pytest.mark.ros
@pytest.mark.parametrize('node, argv, says', [
    ('field', ['--executor', 'bogus'], "--executor 'bogus': must be one of single, events"),
    ('recorder', ['--executor'], '--executor needs a value'),
])
def test_a_node_refuses_a_bad_executor_in_one_line(node, argv, says, ros_env):
    """One line on stderr, exit 2, before rclpy starts."""
    proc = subprocess.run([sys.executable, '-m', 'srcseek_ros', node, *argv, '--ros-args'],
                          env=ros_env, cwd=str(ROOT), capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error: ') and says in lines[0], lines


def test_without_the_events_executor_sim_runs_single_and_refuses_events(monkeypatch, capsys):
    """An rclpy without rclpy.experimental.EventsExecutor: the old default, clear refusals."""
    from srcseek_ros.bringup import sim
    from srcseek_ros.nodes import _common
    monkeypatch.setattr(sim, 'events_available', lambda: False)
    monkeypatch.setattr(robot, 'events_available', lambda: False)
    assert parse_args(['--params', 'x.yaml']).executor == 'single'
    for parse in (parse_args, robot.parse_args):
        with pytest.raises(SystemExit) as e:
            parse(['--params', 'x.yaml', '--executor', 'events'])
        assert e.value.code == 2
        assert 'no rclpy.experimental.EventsExecutor' in capsys.readouterr().err
    monkeypatch.setattr(_common, 'events_available', lambda: False)
    assert _common.run_node(lambda: None, ['--executor', 'events', '--ros-args']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ['error: --executor events: this rclpy has no '
                   'rclpy.experimental.EventsExecutor; use single']


def test_this_rclpy_has_the_events_executor():
    from srcseek_ros.nodes._common import events_available
    assert events_available()
