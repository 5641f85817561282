"""
Child node processes: start without a shell, watch for early deaths, stop in order.

What a launch file would do, for a machine without ``launch``.  Each child runs in its own
process group, so a Ctrl-C on the terminal reaches only the bring-up, which then stops the
children in the order that keeps the robot safe and the bag complete: guidance first (it
publishes a zero Twist on SIGINT), then the plant, field and estimator, the recorder last.
A child that ignores SIGINT gets SIGTERM, then SIGKILL, after the stated timeouts.
"""

from dataclasses import dataclass, field as dc_field
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Callable, Dict, IO, List, Optional, Sequence

# Shutdown order: earlier groups are stopped (and waited for) before later ones.  Guidance
# first (it sends a zero Twist), then the plant, so simulated time stops before the sensor
# does and the bag holds truth and measurements for every pose; the recorder last.
STOP_ORDER = (('guidance',), ('plant',), ('field', 'estimator'), ('recorder',))
# The group before which ``stop_all``'s ``settle`` runs: nothing new is produced any more
# (guidance and the plant have stopped), and what the field and estimator still hold can
# be worked off and recorded.
SETTLE_BEFORE = ('field', 'estimator')


def executor_args(executor: str = 'single') -> List[str]:
    """Return the node's arguments before ``--ros-args`` for ``executor`` (none: single)."""
    if executor not in ('single', 'events'):
        raise ValueError(f'executor {executor!r}: single or events')
    if executor == 'single':
        return []
    return ['--executor', executor]


def node_command(executable: str, params_file: Optional[str] = None,
                 params: Optional[Dict[str, object]] = None,
                 remaps: Sequence[str] = (), namespace: str = '',
                 executor: str = 'single') -> List[str]:
    """
    ``python -m srcseek_ros NAME [--executor events] --ros-args ...`` for one node.

    A list, no shell.  ``executor`` ``events`` is passed on to the node.
    """
    cmd = [sys.executable, '-m', 'srcseek_ros', executable, *executor_args(executor),
           '--ros-args']
    if params_file:
        cmd += ['--params-file', str(params_file)]
    for name, value in (params or {}).items():
        cmd += ['-p', f'{name}:={ros_value(value)}']
    if namespace:
        cmd += ['-r', f'__ns:={namespace}']
    for rule in remaps:
        cmd += ['-r', rule]
    return cmd


def ros_value(value) -> str:
    """Format a value as ``-p name:=VALUE`` reads it (YAML): lower-case bools, [lists]."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(ros_value(v) for v in value) + ']'
    return str(value)


@dataclass
class Child:
    """One started node process."""

    name: str
    argv: List[str]
    popen: subprocess.Popen
    log_path: Optional[Path]
    started: float = dc_field(default_factory=time.monotonic)
    stopping: bool = False
    signals: List[str] = dc_field(default_factory=list)

    @property
    def returncode(self) -> Optional[int]:
        """Exit code (negative: killed by that signal), None while it runs."""
        return self.popen.poll()


class ProcessGroup:
    """The bring-up's children; use as a context so they are stopped on any exit."""

    def __init__(self, env: Dict[str, str], log_dir: Optional[Path] = None,
                 sigint_timeout: float = 10.0, sigterm_timeout: float = 5.0):
        """Children get ``env``; their output goes to ``log_dir/NAME.log`` (or ours)."""
        self.env = env
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.sigint_timeout = sigint_timeout
        self.sigterm_timeout = sigterm_timeout
        self.children: Dict[str, Child] = {}
        self._logs: List[IO] = []

    def start(self, name: str, argv: List[str]) -> Child:
        """Start one child (names are unique) in a process group of its own."""
        if name in self.children:
            raise ValueError(f'a child named {name!r} is already running')
        out: Optional[IO] = None
        log_path = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            log_path = self.log_dir / f'{name}.log'
            out = open(log_path, 'w', encoding='utf-8')
            self._logs.append(out)
        popen = subprocess.Popen(argv, env=self.env, stdin=subprocess.DEVNULL,
                                 stdout=out, stderr=subprocess.STDOUT if out else None,
                                 process_group=0)
        child = Child(name, list(argv), popen, log_path)
        self.children[name] = child
        return child

    def dead(self) -> List[Child]:
        """Children that exited although nobody asked them to."""
        return [c for c in self.children.values()
                if not c.stopping and c.returncode is not None]

    def describe_dead(self) -> str:
        """One line naming each child that died early, with its exit code and log."""
        parts = []
        for c in self.dead():
            where = f', log {c.log_path}' if c.log_path else ''
            parts.append(f'{c.name} exited early with code {c.returncode}{where}')
        return '; '.join(parts)

    def log_tail(self, name: str, lines: int = 15) -> str:
        """Return the last lines of a child's log (for error reports)."""
        child = self.children.get(name)
        if child is None or child.log_path is None or not child.log_path.exists():
            return ''
        text = child.log_path.read_text(encoding='utf-8', errors='replace')
        return '\n'.join(text.splitlines()[-lines:])

    def _signal(self, child: Child, sig: int) -> None:
        if child.returncode is None:
            child.signals.append(signal.Signals(sig).name)
            try:
                os.kill(child.popen.pid, sig)
            except ProcessLookupError:
                pass

    def _wait(self, children: Sequence[Child], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(c.returncode is not None for c in children):
                return True
            time.sleep(0.02)
        return all(c.returncode is not None for c in children)

    def stop_group(self, names: Sequence[str]) -> None:
        """SIGINT these children, then SIGTERM, then SIGKILL, each after its timeout."""
        group = [self.children[n] for n in names if n in self.children]
        for c in group:
            c.stopping = True
        for sig, timeout in ((signal.SIGINT, self.sigint_timeout),
                             (signal.SIGTERM, self.sigterm_timeout),
                             (signal.SIGKILL, self.sigterm_timeout)):
            running = [c for c in group if c.returncode is None]
            if not running:
                return
            for c in running:
                self._signal(c, sig)
            if self._wait(running, timeout):
                return

    def stop_all(self, settle: Optional[Callable[[], None]] = None) -> Dict[str, int]:
        """
        Stop every child in :data:`STOP_ORDER` (unknown names last); return exit codes.

        ``settle`` runs before the :data:`SETTLE_BEFORE` group is stopped.
        """
        ordered = [n for group in STOP_ORDER for n in group]
        for group in STOP_ORDER:
            if settle is not None and group == SETTLE_BEFORE:
                settle()
            self.stop_group(group)
        self.stop_group([n for n in self.children if n not in ordered])
        for f in self._logs:
            f.close()
        self._logs.clear()
        return self.exit_codes()

    def exit_codes(self) -> Dict[str, Optional[int]]:
        """Exit code of every child (None while running)."""
        return {n: c.returncode for n, c in self.children.items()}

    def escalations(self) -> Dict[str, List[str]]:
        """Signals each child needed before it exited (more than SIGINT means it hung)."""
        return {n: list(c.signals) for n, c in self.children.items()}

    def __enter__(self) -> 'ProcessGroup':
        """Use the group as a context."""
        return self

    def __exit__(self, *exc) -> None:
        """Stop every child on leaving the context."""
        self.stop_all()


def clean_exit(code: Optional[int]) -> bool:
    """Whether an exit code after SIGINT means a clean stop (0, or the SIGINT code)."""
    return code in (0, -signal.SIGINT, 128 + signal.SIGINT)
