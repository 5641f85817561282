"""
``sim``'s executors over DDS: EventsExecutor (the default) or ``--executor single``.

By default every node spins on rclpy's EventsExecutor (the recorder takes its serialized
messages without MessageInfo there); with ``--executor single`` every node on its
SingleThreadedExecutor.

One run to convergence on the stationary paper scenario (RTF 5, ticks on odometry) with
the default is shared by the tests, and a shorter one with ``--executor single``; bags are
checked by header stamps, never by delivery order.  No timing asserts: the CPU and latency
the events executor saves are the benchmark's (docs/BENCHMARKS.md 3b, 3c).
"""

import json
import sys

import pytest
from ros_harness import ROOT, run_bringup
from rosbags.highlevel import AnyReader

from srcseek_ros.core.params import load
from srcseek_ros.ros_env import claim_domain, graph_env

PRESET = ROOT / 'config' / 'paper_stationary.yaml'
RTF = 5.0
DURATION = 250.0
EVENTS_LINE = "spinning on rclpy's EventsExecutor (--executor events)"
NODES = ('plant', 'field', 'estimator', 'guidance', 'recorder')


def _ns(stamp) -> int:
    return stamp.sec * 10 ** 9 + stamp.nanosec


def _run(out, duration, extra=()):
    """One ``sim`` run; (process, summary, bag messages, run dir)."""
    with claim_domain() as claim:
        proc = run_bringup(
            [sys.executable, '-m', 'srcseek_ros', 'sim', '--params', str(PRESET), '--rtf',
             str(RTF), '--duration', str(duration), '--out', str(out), '--domain-id',
             str(claim.domain_id), *extra], graph_env(claim.domain_id), 400, cwd=ROOT)
    summary = json.loads((out / 'summary.json').read_text())
    bag = {}
    with AnyReader([out / 'bag']) as reader:
        for con, _, raw in reader.messages():
            bag.setdefault(con.topic, []).append(reader.deserialize(raw, con.msgtype))
    return proc, summary, bag, out


def _ended_cleanly(proc, summary, executor: str, ended: str) -> None:
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert summary['bringup'] == 'processes' and summary['executor'] == executor
    assert summary['ended'] == ended, summary['ended']
    assert summary['exit_code'] == 0 and summary['unclean_exit'] == []
    assert summary['exit_codes'] == dict.fromkeys(NODES, 0)


def _every_measurement_once_with_its_estimate(bag) -> None:
    period_ns = int(round(load(str(PRESET))['sim.measurement_period'] * 1e9))
    meas = sorted(_ns(m.header.stamp) for m in bag['/measurement'])
    assert meas == list(range(period_ns, meas[-1] + 1, period_ns))
    estimates = {_ns(m.header.stamp) for m in bag['/estimate']}
    assert not set(meas) - estimates, sorted(set(meas) - estimates)[:20]


@pytest.fixture(scope='module')
def events_run(tmp_path_factory):
    """One ``sim`` run with the default executor, to convergence."""
    yield _run(tmp_path_factory.mktemp('events') / 'run', DURATION)


@pytest.fixture(scope='module')
def single_run(tmp_path_factory):
    """One 25 s ``sim --executor single`` run."""
    yield _run(tmp_path_factory.mktemp('single') / 'run', 25.0, ['--executor', 'single'])


@pytest.mark.ros
@pytest.mark.shared_run
def test_events_run_converges_and_every_node_exits_cleanly(events_run):
    """Converged on the source; every node exit 0 on SIGINT; the executor in the summary."""
    proc, summary, _, _ = events_run
    _ended_cleanly(proc, summary, 'events', 'converged')
    assert summary['terminal_error_m'] < 1.0 and summary['final_distance_m'] < 3.0


@pytest.mark.ros
@pytest.mark.shared_run
def test_every_node_spins_on_the_events_executor(events_run):
    _, _, _, out = events_run
    for name in NODES:
        assert EVENTS_LINE in (out / 'logs' / f'{name}.log').read_text(), name


@pytest.mark.ros
@pytest.mark.shared_run
def test_events_bag_holds_every_measurement_once_with_its_estimate(events_run):
    """Every measurement stamp up to the end once, an estimate of each, no tick merged."""
    _, summary, bag, _ = events_run
    _every_measurement_once_with_its_estimate(bag)
    assert summary['estimates_after_stop'] is not None
    # ticks on odometry: none merged, and every command guidance counted is in the bag
    # (its last /diagnostics; the plant runs on a little after guidance stops)
    diag = [{kv.key: kv.value for kv in st.values} for m in bag['/diagnostics']
            for st in m.status if st.name.endswith('guidance')]
    assert diag, 'no guidance diagnostics recorded'
    last = diag[-1]
    assert int(last['merged_ticks']) == 0 and int(last['ticks']) > 100
    cmds = bag['/cmd_vel']
    assert len(cmds) >= int(last['commands'])
    assert cmds[-1].linear.x == 0.0 and cmds[-1].angular.z == 0.0


@pytest.mark.ros
@pytest.mark.shared_run
def test_executor_single_runs_every_node_on_the_single_threaded_executor(single_run):
    """Exit 0 at the duration, no node on the events executor, every measurement fused."""
    proc, summary, bag, out = single_run
    _ended_cleanly(proc, summary, 'single', 'duration')
    for name in NODES:
        assert EVENTS_LINE not in (out / 'logs' / f'{name}.log').read_text(), name
    _every_measurement_once_with_its_estimate(bag)
