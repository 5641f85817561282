"""
Environment for the graph's processes: localhost-only discovery and a free domain id.

Every test and the default simulation run with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
and a domain id of their own, so DDS traffic stays on this host and parallel runs never
see each other.  A domain id is claimed with an exclusive lock file that names the owning
process; a claim whose owner has died is taken over.
"""

import errno
import os
from pathlib import Path
import random
import tempfile
from typing import Dict, Optional

# Domain ids whose DDS ports are safe on Linux (the ephemeral port range starts above them).
SAFE_DOMAIN_IDS = tuple(range(1, 102))
LOCK_DIR = Path(tempfile.gettempdir()) / 'srcseek_ros_domains'


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except OSError as e:
        return e.errno == errno.EPERM
    return True


class DomainClaim:
    """A claimed ROS domain id; release it with :meth:`release` (or use as a context)."""

    def __init__(self, domain_id: int, path: Optional[Path]):
        self.domain_id = domain_id
        self._path = path

    def release(self) -> None:
        """Give the domain id back."""
        if self._path is not None:
            try:
                self._path.unlink()
            except FileNotFoundError:
                pass
            self._path = None

    def __enter__(self) -> 'DomainClaim':
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def claim_domain(owner_pid: Optional[int] = None) -> DomainClaim:
    """Claim a domain id no other live srcseek_ros run on this host holds."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    pid = os.getpid() if owner_pid is None else owner_pid
    ids = list(SAFE_DOMAIN_IDS)
    random.Random(os.getpid() ^ int.from_bytes(os.urandom(4), 'little')).shuffle(ids)
    for domain_id in ids:
        path = LOCK_DIR / f'{domain_id}.lock'
        for _ in range(2):
            try:
                fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                try:
                    holder = int(path.read_text().strip() or '0')
                except (OSError, ValueError):
                    holder = 0
                if holder and _alive(holder):
                    break
                try:
                    path.unlink()
                except FileNotFoundError:
                    pass
                continue
            with os.fdopen(fd, 'w') as f:
                f.write(str(pid))
            return DomainClaim(domain_id, path)
    raise RuntimeError('no free ROS domain id on this host (all of 1-101 are claimed)')


def graph_env(domain_id: int, base: Optional[Dict[str, str]] = None) -> Dict[str, str]:
    """Build a process environment confined to this host and to ``domain_id``."""
    env = dict(os.environ if base is None else base)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_LOCALHOST_ONLY', None)
    env.setdefault('RCUTILS_LOGGING_BUFFERED_STREAM', '0')
    env['PYTHONUNBUFFERED'] = '1'
    pkg_root = str(Path(__file__).resolve().parent.parent)
    paths = [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p]
    if pkg_root not in paths:
        env['PYTHONPATH'] = os.pathsep.join([pkg_root] + paths)
    return env
