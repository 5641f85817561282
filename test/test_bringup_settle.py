"""
The process bring-up settles the graph between stopping the producers and the consumers.

Guidance and the plant stop first; the field and the estimator then work off what they
hold before they are stopped, so a node behind the clock at a high real-time factor loses
nothing at the end.
"""

import os
import sys

import pytest

from srcseek_ros.bringup import common
from srcseek_ros.bringup.processes import ProcessGroup, SETTLE_BEFORE, STOP_ORDER

SLEEPER = [sys.executable, '-c', 'import time; time.sleep(60)']


def test_stop_all_settles_after_the_producers_and_before_the_consumers(tmp_path):
    names = [n for group in STOP_ORDER for n in group]
    running_at_settle = []
    with ProcessGroup(dict(os.environ), tmp_path, sigint_timeout=5.0) as group:
        for name in names:
            group.start(name, SLEEPER)

        def settle():
            running_at_settle.extend(n for n, c in group.children.items()
                                     if c.returncode is None)
        codes = group.stop_all(settle)
    assert sorted(running_at_settle) == sorted(SETTLE_BEFORE + ('recorder',))
    assert all(code is not None for code in codes.values())


class _Monitor:
    def __init__(self):
        self.estimates = 0
        self.last_estimate_wall = 0.0


class _Executor:
    """Delivers one estimate per spin for the first ``n`` spins (``n`` None: forever)."""

    def __init__(self, monitor, n):
        self.monitor, self.n, self.spins = monitor, n, 0

    def spin_once(self, timeout_sec):
        import time
        self.spins += 1
        if self.n is None or self.spins <= self.n:
            self.monitor.estimates += 1
            self.monitor.last_estimate_wall = time.monotonic()
        time.sleep(timeout_sec)


def test_settle_waits_until_the_estimates_stop():
    m = _Monitor()
    summary = {}
    common.settle_estimates(m, _Executor(m, 12), summary, quiet_s=0.1, limit_s=10.0)
    assert summary['estimates_after_stop'] == 12 and summary['settle_cut'] is False
    assert 0.1 <= summary['settle_s'] < 5.0


def test_settle_gives_up_at_its_limit():
    m = _Monitor()
    summary = {}
    common.settle_estimates(m, _Executor(m, None), summary, quiet_s=0.1, limit_s=0.5)
    assert summary['settle_cut'] is True and summary['estimates_after_stop'] > 5
    assert summary['settle_s'] >= 0.5


class _Group:
    def __init__(self):
        self.settle = 'not called'

    def dead(self):
        return []

    def describe_dead(self):
        return 'none'

    def stop_all(self, settle=None):
        self.settle = settle
        return {}

    def escalations(self):
        return {}


@pytest.mark.parametrize('ended, settles', [('duration', True), ('converged', True),
                                            ('interrupted', False), ('timeout', False),
                                            ('node_died', False)])
def test_finish_settles_only_a_run_that_ended_as_planned(tmp_path, ended, settles, capsys):
    group = _Group()

    def settle():
        pass
    common.finish(group, ended, {'bag': None, 'ended': ended}, tmp_path, settle)
    assert (group.settle is settle) == settles
    assert (tmp_path / 'summary.json').exists()
