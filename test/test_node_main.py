"""``run_node``, every node's ``main``: stop on a signal, and never hang in teardown."""

import signal
import subprocess
import sys
import textwrap
import time

import pytest

pytestmark = pytest.mark.ros

# A node whose teardown never returns, standing in for a DDS teardown that hangs.
_STUCK = textwrap.dedent("""
    import sys, time
    from rclpy.node import Node
    from srcseek_ros.nodes import _common
    _common.TEARDOWN_TIMEOUT_S = float(sys.argv[1])

    class Stuck(Node):
        def __init__(self):
            super().__init__('stuck_teardown')
            self.create_timer(0.05, self._ready)
            self._said = False

        def _ready(self):
            if not self._said:
                print('ready', flush=True)
                self._said = True

        def on_shutdown(self):
            print('on_shutdown done', flush=True)

        def destroy_node(self):
            if float(sys.argv[2]):
                time.sleep(float(sys.argv[2]))
            super().destroy_node()

    sys.exit(_common.run_node(Stuck, []))
""")


def _run(ros_env, timeout_s: float, hang_s: float):
    proc = subprocess.Popen([sys.executable, '-c', _STUCK, str(timeout_s), str(hang_s)],
                            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        assert proc.stdout.readline().strip() == 'ready'
        proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        out, err = proc.communicate(timeout=30)
        return proc.returncode, time.monotonic() - t0, out, err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_hung_teardown_dumps_stacks_and_exits_1(ros_env):
    """SIGTERM, then a teardown that never ends: stacks on stderr and exit 1 after the limit."""
    code, elapsed, out, err = _run(ros_env, 1.0, 600.0)
    assert code == 1, err
    assert 'on_shutdown done' in out  # what the node does on stopping ran first
    assert 'Timeout' in err and 'destroy_node' in err
    assert elapsed < 20.0


def test_normal_teardown_exits_0_without_a_dump(ros_env):
    """The watchdog is cancelled once teardown is done; a slowish one is not cut short."""
    code, _, out, err = _run(ros_env, 5.0, 0.5)
    assert code == 0, err
    assert 'on_shutdown done' in out and 'Timeout' not in err
