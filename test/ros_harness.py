"""
Shared helpers of the ROS tests: node processes, a test-side driver node, spinning.

Every process a test starts here is stopped in a ``finally``: SIGINT, then SIGKILL of its
whole process group after a grace period, so a failing or timed-out test never leaves a
node running.
"""

from contextlib import contextmanager
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time
from typing import Dict, List, Optional, Sequence

from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
import yaml

ROOT = Path(__file__).resolve().parent.parent


def nested(flat: Dict[str, object]) -> Dict[str, object]:
    """Turn dotted names into the nested mapping of a params file."""
    out: Dict[str, object] = {}
    for name, value in flat.items():
        *parents, leaf = name.split('.')
        d = out
        for p in parents:
            d = d.setdefault(p, {})
        d[leaf] = value
    return out


def write_params(path: Path, params: Dict[str, object]) -> Path:
    """Write ``params`` (dotted names) as a ROS 2 params file under ``/**``."""
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': nested(params)}}))
    return path


def stop_process(proc: subprocess.Popen, sig: int = signal.SIGINT,
                 timeout: float = 15.0) -> Optional[int]:
    """Send ``sig``, wait ``timeout`` s, then SIGKILL the process group; return the code."""
    if proc.poll() is None:
        try:
            proc.send_signal(sig)
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            pass
    kill_group(proc)
    return proc.returncode


def kill_group(proc: subprocess.Popen) -> None:
    """SIGKILL the process and, if it leads one, its process group (and its children's)."""
    pids = [proc.pid] + descendants(proc.pid)
    for pid in pids:
        for kill in (lambda p: os.killpg(p, signal.SIGKILL), lambda p: os.kill(
                p, signal.SIGKILL)):
            try:
                kill(pid)
            except (ProcessLookupError, PermissionError, OSError):
                pass
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        pass


def children(pid: int) -> List[int]:
    """Pids whose parent is ``pid`` (from /proc)."""
    out = []
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat', 'r') as f:
                stat = f.read()
        except OSError:
            continue
        fields = stat[stat.rfind(')') + 2:].split()
        if int(fields[1]) == pid:
            out.append(int(entry))
    return out


def descendants(pid: int) -> List[int]:
    """Every pid below ``pid`` in the process tree."""
    out, todo = [], [pid]
    while todo:
        for c in children(todo.pop()):
            out.append(c)
            todo.append(c)
    return out


def child_by_executable(pid: int, name: str) -> Optional[int]:
    """Pid of the child of ``pid`` running ``python -m srcseek_ros NAME``, if any."""
    for c in children(pid):
        try:
            argv = Path(f'/proc/{c}/cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        if b'srcseek_ros' in argv and name.encode() in argv:
            return c
    return None


@contextmanager
def process(argv: Sequence[str], env: Dict[str, str], log_path: Path,
            stop_signal: int = signal.SIGINT, stop_timeout: float = 15.0):
    """Run ``argv`` with output to ``log_path``; always stopped (then killed) at exit."""
    log = open(log_path, 'w+')
    proc = subprocess.Popen(list(argv), env=env, cwd=str(ROOT), stdout=log,
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            process_group=0)
    try:
        yield proc
    finally:
        stop_process(proc, stop_signal, stop_timeout)
        log.close()


def node_argv(name: str, params_file: Optional[Path] = None,
              extra: Sequence[str] = ()) -> List[str]:
    """``python -m srcseek_ros NAME --ros-args [--params-file FILE] EXTRA``."""
    argv = [sys.executable, '-m', 'srcseek_ros', name, '--ros-args']
    if params_file is not None:
        argv += ['--params-file', str(params_file)]
    return argv + list(extra)


@contextmanager
def node_process(name, env, params, tmp_path, extra: Sequence[str] = (), tag: str = ''):
    """Run ``python -m srcseek_ros NAME`` with ``params`` in a params file; SIGINT at exit."""
    label = tag or name
    path = write_params(tmp_path / f'{label}.yaml', params)
    with process(node_argv(name, path, extra), env, tmp_path / f'{label}.log') as proc:
        yield proc


def run_node_once(name: str, env: Dict[str, str], params: Dict[str, object],
                  tmp_path: Path, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """Run a node that is expected to exit by itself (e.g. on a bad parameter)."""
    path = write_params(tmp_path / f'{name}_once.yaml', params)
    proc = subprocess.Popen(node_argv(name, path), env=env, cwd=str(ROOT),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            process_group=0)
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            kill_group(proc)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


class SpinningNode:
    """A test-side node in ``domain_id``, spun in a thread while a bring-up runs."""

    def __init__(self, domain_id: int, name: str):
        """Join ``domain_id`` (localhost discovery comes from the environment)."""
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)

    def start(self) -> None:
        """Start spinning (after the subscriptions are made)."""
        self.thread.start()

    def _spin(self):
        while self.ctx.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - context shut down under us
                return

    def close(self):
        """Stop spinning and leave the domain."""
        rclpy.try_shutdown(context=self.ctx)
        self.thread.join(timeout=5.0)


def run_bringup(argv: Sequence[str], env: Dict[str, str], timeout: float,
                cwd: Optional[Path] = None) -> subprocess.CompletedProcess:
    """Run a bring-up; on timeout SIGINT it (it stops its children), then kill the tree."""
    proc = subprocess.Popen(list(argv), env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, process_group=0, cwd=None if cwd is None else str(cwd))
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            kill_group(proc)
            out, err = proc.communicate()
        pytest.fail(f'{argv[3]} did not finish in {timeout} s; stderr: {err[-2000:]}')
    finally:
        kill_group(proc)
    return subprocess.CompletedProcess(list(argv), proc.returncode, out, err)


@pytest.fixture
def driver(in_process_ros):
    """Provide a test-side rclpy node and executor in this test's domain."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('test_driver', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    yield node, ex
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def spin_until(ex, cond, timeout, proc=None):
    """Spin ``ex`` until ``cond()`` holds or ``timeout`` wall s pass; return ``cond()``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f'node exited with {proc.returncode}')
        ex.spin_once(timeout_sec=0.02)
    return cond()


def spin_for(ex, seconds):
    """Spin ``ex`` for ``seconds`` wall s."""
    spin_until(ex, lambda: False, seconds)


class DiagnosticsWatch:
    """Keep the latest /diagnostics values of every node status, by status-name suffix."""

    def __init__(self, node):
        """Subscribe ``node`` to /diagnostics."""
        from diagnostic_msgs.msg import DiagnosticArray
        self.latest: Dict[str, Dict[str, str]] = {}
        self.levels: Dict[str, int] = {}
        self.messages: Dict[str, str] = {}
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on, 10)

    def _on(self, msg) -> None:
        for s in msg.status:
            key = s.name.rsplit(': ', 1)[-1]
            self.latest[key] = {kv.key: kv.value for kv in s.values}
            self.levels[key] = int.from_bytes(s.level, 'little') if isinstance(
                s.level, bytes) else int(s.level)
            self.messages[key] = s.message

    def get(self, who: str, key: str, default=None):
        """Latest value of ``key`` reported by ``who`` (e.g. 'estimator')."""
        return self.latest.get(who, {}).get(key, default)

    def count(self, who: str, key: str) -> int:
        """Latest integer counter ``key`` of ``who`` (0 if not reported yet)."""
        try:
            return int(self.get(who, key, 0))
        except ValueError:
            return 0


def stream_mcap_messages(path) -> List[tuple]:
    """``(topic, data)`` of an .mcap read front to back, as far as it goes (unfinished too)."""
    got = []
    with open(path, 'rb') as f:
        try:
            for _, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                got.append((channel.topic, message.data))
        except EndOfFile:
            pass
    return got


def start_sim_past(ex, node, argv: Sequence[str], env: Dict[str, str], seconds: float,
                   timeout: float = 120.0, until=None) -> subprocess.Popen:
    """
    Start ``sim`` (own process group); spin until its /clock passes ``seconds``.

    With ``until`` (a callable), also until it returns true: sim time alone does not say
    what the graph has done by then on a busy host (discovery can take seconds of it).
    """
    from rosgraph_msgs.msg import Clock
    from srcseek_ros.nodes import qos, topics
    clocks = []
    node.create_subscription(Clock, topics.CLOCK, clocks.append, qos.CLOCK)
    proc = subprocess.Popen(list(argv), env=env, cwd=str(ROOT), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, process_group=0)
    try:
        def past() -> bool:
            c = clocks[-1].clock if clocks else None
            return (c is not None and c.sec + c.nanosec * 1e-9 > seconds
                    and (until is None or until()))

        ok = spin_until(ex, past, timeout, proc)
    except BaseException:
        kill_group(proc)
        raise
    if not ok:
        kill_group(proc)
        raise AssertionError(f'sim clock did not pass {seconds} s within {timeout} s')
    return proc
