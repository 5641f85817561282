"""
The whole simulated graph over DDS, started by ``python -m srcseek_ros sim``.

One full run on the stationary paper scenario (real-time factor 10, sim's default ticks on
odometry, commands as TwistStamped so they can be counted by their stamps) is shared by
the convergence, bag, command-limit and batch-agreement tests; a shorter run checks the
timer ticks (``--tick-source timer``); another test runs two agents side by side in one
domain.
"""

from pathlib import Path
import signal
import subprocess
import sys

from geometry_msgs.msg import Twist, TwistStamped
import numpy as np
import pytest
from ros_harness import kill_group, run_bringup, SpinningNode, stop_process
from rosbags.highlevel import AnyReader
import yaml

from srcseek_ros.bringup.sim import odometry_period
from srcseek_ros.core import closed_loop
from srcseek_ros.core.params import load
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.nodes import qos
from srcseek_ros.ros_env import claim_domain, graph_env

ROOT = Path(__file__).resolve().parent.parent
PRESET = ROOT / 'config' / 'paper_stationary.yaml'
RTF = 10.0
DURATION = 250.0
BATCH_SEEDS = 50
# How far outside the batch's min-max the one graph run may fall (measured: see the test).
LOOP_FLOOR_FACTOR = 0.8
ERROR_FACTOR = 1.0
# Largest share of the control periods ticks on odometry may merge (measured: none; one
# merges only when guidance falls 5 s of odometry, its whole queue, behind).
MERGED_BOUND = 0.01
TIMER_DURATION = 100.0


def _read_bag(path: Path):
    """``{topic: [(log_time_s, msg), ...]}`` of a bag, via rosbags."""
    out = {}
    with AnyReader([path]) as reader:
        for con, t, raw in reader.messages():
            out.setdefault(con.topic, []).append((t * 1e-9, reader.deserialize(raw, con.msgtype)))
    return out


class CmdListener(SpinningNode):
    """A test-side cmd_vel subscriber in the graph's domain, spun in a thread."""

    def __init__(self, domain_id: int, topic: str = 'cmd_vel', msg_type=Twist):
        """Join ``domain_id`` on localhost and record every command on ``topic``."""
        super().__init__(domain_id, 'test_cmd_listener')
        self.cmds = []
        self.node.create_subscription(msg_type, topic, self.cmds.append, qos.COMMAND)
        self.start()


def _sim(out: Path, params: Path, duration: float, extra=(), msg_type=Twist):
    """Run ``sim`` with a test-side cmd_vel listener; return (process, summary, bag, cmds)."""
    mp = pytest.MonkeyPatch()
    with claim_domain() as claim:
        env = graph_env(claim.domain_id)
        mp.setenv('ROS_DOMAIN_ID', str(claim.domain_id))
        mp.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        mp.delenv('ROS_LOCALHOST_ONLY', raising=False)
        listener = CmdListener(claim.domain_id, msg_type=msg_type)
        try:
            proc = run_bringup(
                [sys.executable, '-m', 'srcseek_ros', 'sim', '--params', str(params),
                 '--rtf', str(RTF), '--duration', str(duration), '--out', str(out),
                 '--domain-id', str(claim.domain_id), *extra], env, 240)
            # the zero command sent at shutdown has been acked before guidance exits
        finally:
            listener.close()
            mp.undo()
    summary = yaml.safe_load((out / 'summary.json').read_text())
    return proc, summary, _read_bag(out / 'bag'), listener.cmds


@pytest.fixture(scope='module')
def graph_run(tmp_path_factory):
    """One sim run (ticks on odometry, TwistStamped commands); (process, summary, bag, cmds)."""
    tmp = tmp_path_factory.mktemp('sim')
    doc = yaml.safe_load(PRESET.read_text())
    doc['/**']['ros__parameters']['cmd_vel'] = {'type': 'twist_stamped'}
    params = tmp / 'stamped.yaml'
    params.write_text(yaml.safe_dump(doc))
    yield _sim(tmp / 'run', params, DURATION, msg_type=TwistStamped)


@pytest.mark.ros
@pytest.mark.shared_run
def test_graph_converges_on_the_stationary_source(graph_run):
    """Ends converged: estimate within 1 m of the source, agent within 3 m."""
    proc, summary, _, _ = graph_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert summary['ended'] == 'converged'
    assert (summary['strategy'], summary['filter']) == ('joint', 'extended')
    assert summary['terminal_error_m'] < 1.0
    assert summary['final_distance_m'] < 3.0
    assert summary['states'][:3] == ['waiting', 'initial_loop', 'seeking']
    assert all(code == 0 for code in summary['exit_codes'].values()), summary['exit_codes']
    assert all(sig == ['SIGINT'] for sig in summary['signals'].values()), summary['signals']
    # the field and estimator worked off their queues before they were stopped
    assert summary['settle_cut'] is False and summary['settle_s'] >= 0.3, summary


@pytest.mark.ros
@pytest.mark.shared_run
def test_cmd_vel_within_limits_and_zero_after_shutdown(graph_run):
    """Every command (bag and live listener) is within u, omega; the last one is zero."""
    p = load(str(PRESET))
    _, _, bag, live = graph_run
    for cmds in ([m.twist for _, m in bag['/cmd_vel']], [m.twist for m in live]):
        assert len(cmds) > 100
        assert max(abs(c.linear.x) for c in cmds) <= p['agent.speed'] + 1e-9
        assert max(abs(c.angular.z) for c in cmds) <= p['agent.turn_rate'] + 1e-9
        assert cmds[-1].linear.x == 0.0 and cmds[-1].angular.z == 0.0


def _stamp(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _stamp_rate(entries):
    """
    Return recorded messages per sim second of their header stamps, once time runs.

    Stamps, not log times: the recorder logs a message when it takes it, so a recorder
    still busy subscribing at start-up logs the first messages late and the log-time span
    shrinks.  Count over stamp span is what the publisher sent minus what the bag lost.
    The start pose the plant repeats at stamp 0 before time starts is left out.
    """
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for _, m in entries]
    stamps = [t for t in stamps if t > 0.0]
    return (len(stamps) - 1) / (stamps[-1] - stamps[0])


def _log_rate(entries, settle_s=5.0):
    """Return messages per sim second of log time after the first ``settle_s`` (Twist)."""
    times = [t for t, _ in entries if t > 0.0]
    times = [t for t in times if t >= times[0] + settle_s]
    return (len(times) - 1) / (times[-1] - times[0])


def _last_diagnostics(bag, node):
    """Return the key-values of ``node``'s last /diagnostics status in the bag."""
    values = None
    for _, msg in bag['/diagnostics']:
        for status in msg.status:
            if status.name.split(':')[0].strip().lstrip('/') == node:
                values = {kv.key: kv.value for kv in status.values}
    assert values is not None, f'no /diagnostics from {node} in the bag'
    return values


@pytest.mark.ros
@pytest.mark.shared_run
def test_bag_holds_every_topic_at_the_publishers_rates(graph_run):
    """
    Every topic is in the bag, at its publisher's rate in sim time.

    Stamped topics are timed by their header stamps.  Tolerances: odom (plant, paced by
    the clock itself) +-2 % of 1/plant.odom_period (``sim``: 0.1 s, ``odometry_period``);
    measurement (field, one per 0.1 s of received odometry) +-5 %.

    Guidance's ticks (on odometry, sim's default): by its last diagnostics, ticks and
    merged periods add up to the control periods up to its last tick exactly, merged at
    most MERGED_BOUND of them; by the commands' header stamps (TwistStamped), never two
    commands in one period and, from the first command (once an estimate arrived) to the
    last tick, one in every period but the merged ones.  Measured (``sim --params
    config/paper_stationary.yaml --rtf 10 --duration 150`` and 250, stamped commands,
    load average 4-10 from other jobs): none of 1,342-1,641 periods merged in 4 runs at
    10x (before guidance took its whole odometry queue at each callback: 10-22 %, a
    fifth of the odometry lost from a queue that overflowed while guidance lagged 0.55 s),
    none of 1,483 at 20x (28 of 1,494 with the queue of 1 s, now 5 s); composed: none at
    10x and 20x.
    """
    p = load(str(PRESET))
    _, summary, bag, _ = graph_run
    expected = {'/odom', '/cmd_vel', '/measurement', '/source/truth', '/estimate',
                '/estimate/field', '/estimate/field_sd', '/guidance/switch_point',
                '/guidance/direction', '/guidance/lambda', '/guidance/state',
                '/guidance/converged', '/guidance/markers', '/clock'}
    assert expected <= set(bag)
    assert _stamp_rate(bag['/odom']) == pytest.approx(1.0 / odometry_period(p), rel=0.02)
    period = p['sim.measurement_period']
    assert _stamp_rate(bag['/measurement']) == pytest.approx(1.0 / period, rel=0.05)
    period_ns = round(p['guidance.control_period'] * 1e9)
    g = _last_diagnostics(bag, 'guidance')
    last_ns = round(float(g['tick_time']) * 1e9)
    periods = last_ns // period_ns + 1            # the first tick: the start pose at 0 s
    merged = int(g['merged_ticks'])
    # The start pose is stamped 0 s; on sim time guidance reads that as time 0, not "now",
    # so period 0 ticks however far /clock has moved when it arrives (read as now, it was
    # lost: 1,340 + 0 of 1,341 in a fresh-clone run; test_guidance_node covers the rule).
    assert int(g['ticks']) + merged == periods
    assert merged <= MERGED_BOUND * periods
    cmds = [m for _, m in bag['/cmd_vel']]
    # the last is shutdown's zero, stamped with the node clock, not a tick's
    assert cmds[-1].twist.linear.x == 0.0 and cmds[-1].twist.angular.z == 0.0
    ticked = [_stamp_ns(c) // period_ns for c in cmds[:-1]]
    assert len(set(ticked)) == len(ticked)        # never two commands in one period
    upto = [k for k in ticked if k <= last_ns // period_ns]
    assert len(upto) > 100
    assert 0 <= (max(upto) - min(upto) + 1) - len(upto) <= merged
    n = summary['loops']
    # The run ends at the converging switching point's stamp (guidance/converged): every
    # switching point up to it counts, whatever order the recorder received them in.
    (_, done), = bag['/guidance/converged']
    switch_stamps = sorted(_stamp(m) for _, m in bag['/guidance/switch_point'])
    assert switch_stamps[-1] == _stamp(done)
    assert len(bag['/guidance/switch_point']) == len(bag['/guidance/direction']) == n
    assert len(bag['/guidance/lambda']) == len(bag['/guidance/markers']) == n
    assert [m.data for _, m in bag['/guidance/state']] == summary['states']
    # the plant repeats the start pose at time 0 until the clock starts, then strictly on
    odom_stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for _, m in bag['/odom']]
    running = [t for t in odom_stamps if t > 0.0]
    assert np.all(np.diff(running) > 0) and np.all(np.diff(odom_stamps) >= 0)


@pytest.fixture(scope='module')
def timer_run(tmp_path_factory):
    """Run sim with guidance's ticks on its sim-time timer (shorter; Twist commands)."""
    yield _sim(tmp_path_factory.mktemp('sim_timer') / 'run', PRESET, TIMER_DURATION,
               extra=('--tick-source', 'timer'))


@pytest.mark.ros
@pytest.mark.shared_run
def test_timer_ticks_count_the_periods_they_merge(timer_run):
    """
    Ticks on the timer (``--tick-source timer``): merged periods are counted.

    By guidance's last diagnostics, the ticks and the periods it counted as merged add up
    to the timer's periods up to its last tick (its first call is due one period after time
    0; one fewer when that tick ran late to the next period's very start, which then ticks
    on its own), merged at most 40 %.  Counted from the time between ticks instead, a CI
    run at load counted 992 + 13 for 1,001 periods; now exact in 4 runs at load 5 (e.g.
    913 + 86 of 999).  cmd_vel in the bag (a Twist, timed by log time after the first 5 s)
    -40 % / +2 % of one per control period.  Measured on an idle host at 10x
    (paper_stationary, 150 s): 25 % of the periods merged, 0.75 of them in the bag; with
    other jobs at load average 4-8, 34 % (10x) and 36 % (20x): the timer merges whenever
    guidance lags /clock.  ``sim`` gives the plant one step per callback under a timer
    guidance (a catching-up clock jumps and merged 594 of 991 periods at load 7).
    """
    p = load(str(PRESET))
    proc, summary, bag, _ = timer_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    dt = p['guidance.control_period']
    g = _last_diagnostics(bag, 'guidance')
    periods = round(float(g['tick_time']) * 1e9) // round(dt * 1e9)
    assert periods - 1 <= int(g['ticks']) + int(g['merged_ticks']) <= periods
    assert int(g['merged_ticks']) <= 0.40 * periods
    cmd_rate = _log_rate(bag['/cmd_vel']) * dt
    assert 0.6 <= cmd_rate <= 1.02


@pytest.mark.ros
@pytest.mark.shared_run
def test_graph_agrees_with_the_batch_simulator(graph_run):
    """
    Graph and batch agree: the graph run falls within the batch's spread.

    The reference is 50 seeded ``closed_loop.run`` runs of the same scenario and duration.
    Both apply one stopping rule, by stamps (a loop holds the samples stamped between its
    switching points, decided once the loop is complete); they differ only in what cannot
    be seeded identically: the measurement noise stream, and DDS and scheduling delays.
    Measured (``sim --params config/paper_stationary.yaml --rtf 10 --duration 250``, 17
    runs: 8 on an idle host, 9 with the load average above 20; and 200 batch seeds):

    - loops: graph 26-39 (idle 30-35), batch 31-48 (median 37; the first 50 seeds 31-47).
      The graph stops a few loops sooner than the batch's median, an open difference (see
      the notes), but within 0.84x the batch's fewest even under heavy load;
    - terminal error: graph 0.03-0.37 m, batch 0.02-0.59 m (the first 50 seeds at most
      0.48 m).

    Those graph runs had the timer ticks; with ticks on odometry (sim's default since
    session 6; 2 runs, load average 9-10): 35 and 36 loops, terminal error 0.11-0.13 m
    (the timer in the same hour: 41 loops, 0.07 m).

    So the loop count must lie between LOOP_FLOOR_FACTOR x the batch's fewest and its
    most, and the terminal error at most ERROR_FACTOR x the batch's largest.  A graph that
    switches or estimates wrongly misses these by far.
    """
    _, summary, _, _ = graph_run
    scenario = scenario_from(load(str(PRESET)))
    runs = [closed_loop.run(scenario, seed=s, duration=DURATION) for s in range(BATCH_SEEDS)]
    errors = [r['terminal_error_m'] for r in runs]
    loops = [r['loops'] for r in runs]
    assert all(r['stopped_early'] for r in runs)
    assert 0.0 <= summary['terminal_error_m'] <= ERROR_FACTOR * max(errors), (errors, summary)
    assert LOOP_FLOOR_FACTOR * min(loops) <= summary['loops'] <= max(loops), (
        loops, summary['loops'])


@pytest.mark.ros
def test_two_agents_in_one_domain_without_crosstalk(tmp_path):
    """
    Two sims in namespaces /a1 and /a2, one domain, each on its own clock (NS/clock).

    ``/clock`` is shared by name in a domain, and the plant that publishes it paces time
    for everyone who listens, so the bring-up gives each agent its own timeline with
    ``--isolated-clock``.  No crosstalk: each bag holds only its own namespace's topics,
    one publisher's worth of odometry, starting at its own start pose.
    """
    doc = yaml.safe_load(PRESET.read_text())
    doc['/**']['ros__parameters']['agent']['start'] = [5.0, -5.0, 1.0]
    second = tmp_path / 'a2.yaml'
    second.write_text(yaml.safe_dump(doc))
    starts = {'a1': (0.0, 0.0), 'a2': (5.0, -5.0)}
    with claim_domain() as claim:
        env = graph_env(claim.domain_id)
        procs = {}
        try:
            for ns in starts:
                procs[ns] = subprocess.Popen(
                    [sys.executable, '-m', 'srcseek_ros', 'sim', '--params',
                     str(PRESET if ns == 'a1' else second), '--rtf', '5', '--duration', '40',
                     '--out', str(tmp_path / ns), '--namespace', ns, '--isolated-clock',
                     '--domain-id', str(claim.domain_id)],
                    env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                    process_group=0)
            results = {ns: p.communicate(timeout=180) for ns, p in procs.items()}
        finally:
            for p in procs.values():
                if p.poll() is None:
                    stop_process(p, signal.SIGINT, 60.0)
                kill_group(p)
    for ns, p in procs.items():
        assert p.returncode == 0, results[ns][1][-3000:]
        bag = _read_bag(tmp_path / ns / 'bag')
        # Every topic inside the agent's namespace, except /diagnostics, which is global by
        # ROS convention: both agents' nodes report there, each status named by its node's
        # fully qualified name.
        assert all(topic.startswith(f'/{ns}/') for topic in bag if topic != '/diagnostics'), \
            sorted(bag)
        if '/diagnostics' in bag:
            names = {s.name.split(':')[0] for _, m in bag['/diagnostics'] for s in m.status}
            assert names <= {f'/{a}/{n}' for a in starts
                             for n in ('plant', 'field', 'estimator', 'guidance', 'recorder')}
        assert {f'/{ns}/odom', f'/{ns}/cmd_vel', f'/{ns}/clock', f'/{ns}/estimate'} <= set(bag)
        first = bag[f'/{ns}/odom'][0][1].pose.pose.position
        assert (first.x, first.y) == pytest.approx(starts[ns])
        assert _stamp_rate(bag[f'/{ns}/odom']) == pytest.approx(
            1.0 / odometry_period(load(str(PRESET))), rel=0.02)
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                  for _, m in bag[f'/{ns}/odom'] if m.header.stamp.sec or m.header.stamp.nanosec]
        assert np.all(np.diff(stamps) > 0)
        summary = yaml.safe_load((tmp_path / ns / 'summary.json').read_text())
        assert summary['ended'] == 'duration' and summary['namespace'] == f'/{ns}'
