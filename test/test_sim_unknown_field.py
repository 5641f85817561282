"""
``sim`` over DDS with a truth the model does not know: amplitude x 2 and a background.

One run of ``config/unknown_field.yaml`` (the estimator estimates A, sigma and b from its
priors, motion bank) against a world of twice the prior amplitude and a background of 10 %
of the peak.  It converges, the field estimate moves to the truth (its peak A + b), and
guidance receives the estimator's signal state and stationary probability
(``estimate/signal``), checked by header stamps: every ``estimate/signal`` is stamped with
a recorded measurement, and the one guidance reports as its newest is one the estimator
published, with its value.
"""

import math
from pathlib import Path
import sys

from geometry_msgs.msg import Vector3Stamped
import pytest
from ros_harness import run_bringup, SpinningNode
from rosbags.highlevel import AnyReader
import yaml

from srcseek_ros.core.signal_monitor import classify
from srcseek_ros.nodes import qos, topics
from srcseek_ros.ros_env import claim_domain, graph_env

ROOT = Path(__file__).resolve().parent.parent
PRESET = ROOT / 'config' / 'unknown_field.yaml'
TRUTH_AMPLITUDE = 24.0     # x 2 the prior mean of estimator.amplitude
TRUTH_BACKGROUND = 1.2     # 10 % of the prior peak
RTF = 5.0
DURATION = 250.0
FAR_START = (-60.0, -60.0, 0.0)   # ~117 m from the source (23, 23)
FAR_DURATION = 60.0


class TopicListener(SpinningNode):
    """A test-side subscriber of estimate/signal and estimate/field, spun in a thread."""

    def __init__(self, domain_id: int):
        """Join ``domain_id`` and keep every message with its header stamp (ns)."""
        super().__init__(domain_id, 'test_signal_listener')
        self.got = {topics.ESTIMATE_SIGNAL: {}, topics.ESTIMATE_FIELD: {}}
        for name, store in self.got.items():
            self.node.create_subscription(
                Vector3Stamped, name,
                lambda m, store=store: store.__setitem__(
                    m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                    (m.vector.x, m.vector.y, m.vector.z)), qos.STREAM)
        self.start()


def _read_bag(path: Path):
    out = {}
    with AnyReader([path]) as reader:
        for con, _, raw in reader.messages():
            # topics by their name relative to the (empty) namespace: 'measurement'
            out.setdefault(con.topic.lstrip('/'), []).append(
                reader.deserialize(raw, con.msgtype))
    return out


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _sim(out: Path, duration: float, *sets: str, listen: bool = True):
    """Run ``sim`` on unknown_field.yaml with ``--set``s; return (returncode, stderr, listener)."""
    mp = pytest.MonkeyPatch()
    listener = None
    with claim_domain() as claim:
        env = graph_env(claim.domain_id)
        mp.setenv('ROS_DOMAIN_ID', str(claim.domain_id))
        mp.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        mp.delenv('ROS_LOCALHOST_ONLY', raising=False)
        if listen:
            listener = TopicListener(claim.domain_id)
        argv = [sys.executable, '-m', 'srcseek_ros', 'sim', '--params', str(PRESET)]
        for setting in sets:
            argv += ['--set', setting]
        argv += ['--rtf', str(RTF), '--duration', str(duration), '--out', str(out),
                 '--domain-id', str(claim.domain_id)]
        try:
            proc = run_bringup(argv, env, 60 + 4 * duration / RTF, cwd=ROOT)
        finally:
            if listener is not None:
                listener.close()
            mp.undo()
    return proc.returncode, proc.stderr, listener


@pytest.mark.ros
def test_sim_with_a_stronger_field_and_a_background_converges_and_guidance_gets_signal(
        tmp_path):
    out = tmp_path / 'run'
    returncode, err, listener = _sim(out, DURATION, f'truth.amplitude={TRUTH_AMPLITUDE}',
                                     f'truth.background={TRUTH_BACKGROUND}')
    assert returncode == 0, err[-3000:]
    summary = yaml.safe_load((out / 'summary.json').read_text())
    # converges on the true source although the model's amplitude is half the truth's and
    # it knows no background (measured 0.41 m / 0.42 m after 250-300 s)
    assert summary['filter'] == 'extended'
    assert summary['terminal_error_m'] < 1.5, summary
    assert summary['final_distance_m'] < 3.0, summary

    bag = _read_bag(out / 'bag')
    measured = {_stamp_ns(m) for m in bag[topics.MEASUREMENT]}
    signal = listener.got[topics.ESTIMATE_SIGNAL]
    field = listener.got[topics.ESTIMATE_FIELD]
    # one estimate/signal per fused measurement, each stamped with a measurement
    assert len(signal) > 0.5 * len(measured), (len(signal), len(measured))
    assert set(signal) <= measured
    for above, samples, p_stationary in signal.values():
        assert 0 <= above <= samples <= 50 and 0.0 <= p_stationary <= 1.0
    # the field estimate, newest by stamp, has moved from the prior (A 12, b 0) to the truth
    # in what a path that ends circling the source observes: the peak A + b.  A and b apart
    # trade off there (b = -0.69 with A = 25.9 on one fresh-clone run, A + b = 25.19 against
    # 25.2); their separate convergence is the seeded core test's
    # (test_field_estimation::test_each_estimated_parameter_converges_in_a_closed_loop).
    amplitude, _, background = field[max(field)]
    peak = TRUTH_AMPLITUDE + TRUTH_BACKGROUND
    assert abs(amplitude + background - peak) < 0.1 * peak, field[max(field)]
    assert amplitude > 12.0 + 0.5 * (TRUTH_AMPLITUDE - 12.0), field[max(field)]

    # guidance's newest estimate/signal, as it reports it on /diagnostics, is one the
    # estimator published, with that message's state and stationary probability
    reported = [{kv.key: kv.value for kv in s.values}
                for m in bag[topics.DIAGNOSTICS.lstrip('/')] for s in m.status
                if s.name.endswith(': guidance')]
    reported = [r for r in reported if 'signal_stamp_ns' in r]
    assert reported, 'guidance never reported an estimate/signal'
    for r in reported:
        ns = int(r['signal_stamp_ns'])
        if ns not in signal:     # the listener matched late: before its first message
            assert ns < min(signal)
            continue
        above, samples, p_stationary = signal[ns]
        assert float(r['stationary_probability']) == pytest.approx(p_stationary, abs=1e-12)
        assert r['signal'] == classify(int(above), int(samples))
    # guidance takes only the newest estimate/signal (qos.LATEST, depth 1): a guidance
    # that lags skips older ones (measured 868 of 2,570 on a fresh-clone run), so the
    # count is only bounded; the stamps above are the check
    taken = max(int(r['signal_estimates']) for r in reported)
    assert 1 <= taken <= len(measured)


@pytest.mark.ros
def test_sim_starting_out_of_signal_range_explores_instead_of_waiting(tmp_path):
    """
    Readings that are only noise: the estimator skips them as weak yet publishes its state.

    The agent starts about 110 m from the source and 100 m from the prior mean, where the
    field is 0 to many digits: every reading is skipped as weak
    (``estimator.weak_signal_sigma``).  Guidance gets the (predicted) prior with each
    one, as the batch hands it, and explores by ``on_no_signal: explore``; were no estimate
    published it would wait at the start for one that never comes.
    """
    out = tmp_path / 'far'
    returncode, err, _ = _sim(out, FAR_DURATION, f'agent.start={list(FAR_START)}',
                              listen=False)
    assert returncode == 0, err[-3000:]
    bag = _read_bag(out / 'bag')
    measured = {_stamp_ns(m) for m in bag[topics.MEASUREMENT]}
    estimated = {_stamp_ns(m) for m in bag[topics.ESTIMATE]}
    assert len(measured) > 0.8 * FAR_DURATION / 0.1, len(measured)
    # an estimate for each fused measurement, by stamp (a loaded host may drop a few as
    # too old; were skipped readings not published, there would be none at all)
    assert estimated <= measured and len(estimated) > 0.5 * len(measured), \
        (len(estimated), len(measured))
    odom = sorted(bag[topics.ODOM], key=_stamp_ns)
    path = sum(math.dist((a.pose.pose.position.x, a.pose.pose.position.y),
                         (b.pose.pose.position.x, b.pose.pose.position.y))
               for a, b in zip(odom, odom[1:]))
    # 0.6 m/s for most of the run, exploring (it would not move from the start if waiting)
    assert path > 0.5 * 0.6 * FAR_DURATION, path
    est = max(bag[topics.ESTIMATE], key=_stamp_ns).pose.pose.position
    assert (est.x, est.y) == pytest.approx((15.0, 15.0), abs=1e-9)   # the prior, untouched
