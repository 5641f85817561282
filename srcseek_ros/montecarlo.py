"""
Where Monte Carlo seeds run: in this process, a process pool, or Dask distributed.

One function, :func:`map_ordered`, maps a picklable function over tasks (seeds or task
tuples) and returns the results in task order, whatever ran them.  The in-process path
needs no scheduler and imports no Dask; ``distributed`` is imported only for a local
cluster (``--workers N``) or an existing one (``--cluster tcp://host:8786``).  Every run
is seeded, so the engine changes the wall time and nothing else: :func:`run_differences`
compares two batches field by field, wall-time fields aside.
"""

import importlib
import math
import multiprocessing
import os
import socket
import time
from typing import Callable, List, Optional, Sequence
from urllib.parse import urlsplit

# How long to wait for an existing scheduler before giving up (s).
CONNECT_TIMEOUT_S = 5.0

# How long a scheduler may be without workers before giving up (s).
WORKER_TIMEOUT_S = 30.0

# Run fields that measure the machine, not the run: they may differ between engines.
WALL_FIELDS = frozenset({'wall_time_s', 'realtime_factor', 'wall_time_total_s',
                         'us_per_step'})

# Imported on every Dask worker when the engine connects (numpy, scipy, filterpy with it).
WARM_MODULE = 'srcseek_ros.core.closed_loop'

ProgressFn = Callable[[int, int, object], None]


class ClusterError(Exception):
    """A cluster address that does not parse or answer; the message is one line."""


def parse_address(text: str) -> str:
    """Check ``tcp://host:port`` (or ``tls://``) and return it; :class:`ClusterError` if not."""
    parts = urlsplit(text.strip())
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme not in ('tcp', 'tls') or not parts.hostname or port is None or \
            not 0 < port < 65536 or parts.path not in ('', '/'):
        raise ClusterError(f'--cluster expects tcp://HOST:PORT (e.g. tcp://127.0.0.1:8786), '
                           f'got {text!r}')
    return f'{parts.scheme}://{parts.netloc}'


class Engine:
    """
    Where tasks run: ``inprocess``, ``pool`` (multiprocessing), ``local`` or ``address``.

    ``local`` starts a Dask ``LocalCluster`` of ``workers`` processes with one thread each
    on first use; ``address`` connects to a running scheduler.  Use as a context manager
    (or call :meth:`close`) so the cluster and client go away with the run.
    """

    def __init__(self, mode: str = 'inprocess', workers: int = 1,
                 address: Optional[str] = None):
        """Describe the engine; nothing starts until the first :meth:`map_tasks`."""
        if mode not in ('inprocess', 'pool', 'local', 'address'):
            raise ValueError(f'unknown engine mode {mode!r}')
        if mode == 'address':
            address = parse_address(address or '')
        self.mode = mode
        self.workers = max(1, int(workers))
        self.address = address
        self._client = None
        self._cluster = None
        self.start_s = 0.0  # wall time spent starting or connecting to the cluster

    @classmethod
    def from_options(cls, workers: Optional[int], cluster: Optional[str]) -> 'Engine':
        """``--cluster`` wins, then ``--workers N`` (a local cluster), else in process."""
        if cluster:
            return cls('address', address=cluster)
        if workers:
            return cls('local', workers=workers)
        return cls('inprocess')

    def describe(self) -> str:
        """One phrase for reports: where the tasks ran."""
        return {'inprocess': 'in process', 'pool': f'{self.workers}-process pool',
                'local': f'local Dask cluster of {self.workers} worker processes',
                'address': f'Dask cluster at {self.address}'}[self.mode]

    def client(self):
        """Return the Dask client, starting or connecting on first use."""
        if self._client is not None:
            return self._client
        t0 = time.perf_counter()
        if self.mode == 'address':
            _check_reachable(self.address)
        from distributed import Client, LocalCluster
        if self.mode == 'local':
            self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1,
                                         processes=True, dashboard_address=None)
            self._client = Client(self._cluster)
        else:
            try:
                self._client = Client(self.address, timeout=f'{CONNECT_TIMEOUT_S:g}s')
            except (OSError, TimeoutError) as e:
                raise ClusterError(f'cannot reach the Dask scheduler at {self.address} within '
                                   f'{CONNECT_TIMEOUT_S:g} s ({type(e).__name__}); is '
                                   f'`dask scheduler` running there?') from None
            try:
                self._client.wait_for_workers(1, timeout=WORKER_TIMEOUT_S)
            except (OSError, TimeoutError):
                self.close()
                raise ClusterError(f'the Dask scheduler at {self.address} has no workers '
                                   f'(none joined within {WORKER_TIMEOUT_S:g} s); start '
                                   f'`dask worker {self.address}` on the worker hosts') from None
        # Import the closed loop on every worker now, not inside the first timed task; a
        # worker without the package fails here with one line, not in every task.
        try:
            self._client.run(importlib.import_module, WARM_MODULE)
        except ImportError as e:
            where = self.describe()
            self.close()
            raise ClusterError(f'a worker of the {where} cannot import {WARM_MODULE} ({e}); '
                               f'install srcseek_ros on every worker host') from None
        self.start_s += time.perf_counter() - t0
        return self._client

    def map_tasks(self, func: Callable, tasks: Sequence,
                  progress: Optional[ProgressFn] = None) -> List:
        """``func`` over ``tasks``, results in task order; ``progress(done, total, result)``."""
        tasks = list(tasks)
        if self.mode == 'inprocess' or (self.mode == 'pool' and self.workers == 1) or \
                not tasks:
            return _in_process(func, tasks, progress)
        if self.mode == 'pool':
            return _on_pool(func, tasks, min(self.workers, len(tasks)), progress)
        return _on_dask(self.client(), func, tasks, progress)

    def close(self) -> None:
        """Close the client and any local cluster (a later :meth:`map_tasks` starts anew)."""
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._client = self._cluster = None

    def __enter__(self) -> 'Engine':
        """Return self."""
        return self

    def __exit__(self, *exc) -> None:
        """Close the cluster."""
        self.close()


def map_ordered(func: Callable, tasks: Sequence, engine: Optional[Engine] = None,
                progress: Optional[ProgressFn] = None) -> List:
    """``func`` over ``tasks`` on ``engine`` (default: in this process), in task order."""
    return (engine or Engine()).map_tasks(func, tasks, progress)


def _check_reachable(address: str) -> None:
    """Fail fast with one line if nothing accepts TCP connections at ``address``."""
    parts = urlsplit(address)
    try:
        with socket.create_connection((parts.hostname, parts.port), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as e:
        raise ClusterError(f'cannot reach the Dask scheduler at {address}: '
                           f'{e.strerror or type(e).__name__}; is `dask scheduler` running '
                           f'there?') from None


def _in_process(func: Callable, tasks: List, progress: Optional[ProgressFn]) -> List:
    results = []
    for task in tasks:
        results.append(func(task))
        if progress is not None:
            progress(len(results), len(tasks), results[-1])
    return results


def _indexed(item):
    func, i, task = item
    return i, func(task)


def _on_pool(func: Callable, tasks: List, workers: int,
             progress: Optional[ProgressFn]) -> List:
    results: List = [None] * len(tasks)
    ctx = multiprocessing.get_context('fork' if os.name == 'posix' else 'spawn')
    with ctx.Pool(workers) as pool:
        for done, (i, res) in enumerate(pool.imap_unordered(
                _indexed, [(func, i, t) for i, t in enumerate(tasks)]), start=1):
            results[i] = res
            if progress is not None:
                progress(done, len(tasks), res)
    return results


def _on_dask(client, func: Callable, tasks: List, progress: Optional[ProgressFn]) -> List:
    from distributed import as_completed
    # pure=False: equal tasks (a repeated seed) still each run, as in process.
    futures = client.map(func, tasks, pure=False)
    index = {f.key: i for i, f in enumerate(futures)}
    results: List = [None] * len(tasks)
    try:
        for done, fut in enumerate(as_completed(futures), start=1):
            try:
                results[index[fut.key]] = fut.result()
            except RuntimeError as e:
                if 'deserializ' not in str(e):
                    raise
                raise ClusterError(f'the Dask scheduler cannot unpickle the tasks '
                                   f'({str(e).splitlines()[0]}); install srcseek_ros on the '
                                   f'scheduler host too') from None
            if progress is not None:
                progress(done, len(tasks), results[index[fut.key]])
    finally:
        client.cancel(futures)
    return results


def run_differences(a: Sequence[dict], b: Sequence[dict],
                    ignore: frozenset = WALL_FIELDS, limit: int = 10) -> List[str]:
    """
    Where two lists of run dicts differ, fields in ``ignore`` aside (empty: identical).

    Values compare exactly (floats bit for bit, NaN equal to NaN); nested dicts and lists
    are walked.  At most ``limit`` differences are listed, each as ``path: a != b``.
    """
    out: List[str] = []
    if len(a) != len(b):
        return [f'run count: {len(a)} != {len(b)}']
    for i, (ra, rb) in enumerate(zip(a, b)):
        _diff(ra, rb, f'[{i}]', ignore, out, limit)
        if len(out) >= limit:
            break
    return out[:limit]


def _diff(a, b, path: str, ignore: frozenset, out: List[str], limit: int) -> None:
    if len(out) >= limit:
        return
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b), key=str):
            if key in ignore:
                continue
            if key not in a or key not in b:
                out.append(f'{path}.{key}: only in {"b" if key not in a else "a"}')
            else:
                _diff(a[key], b[key], f'{path}.{key}', ignore, out, limit)
        return
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            out.append(f'{path}: length {len(a)} != {len(b)}')
            return
        for i, (x, y) in enumerate(zip(a, b)):
            _diff(x, y, f'{path}[{i}]', ignore, out, limit)
        return
    a, b = (v.tolist() if hasattr(v, 'tolist') else v for v in (a, b))
    if isinstance(a, (list, dict)) or isinstance(b, (list, dict)):
        if type(a) is not type(b):
            out.append(f'{path}: {type(a).__name__} != {type(b).__name__}')
        else:
            _diff(a, b, path, ignore, out, limit)
        return
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return
    if type(a) is not type(b) or a != b:
        out.append(f'{path}: {a!r} != {b!r}')
