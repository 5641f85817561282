"""Shared pieces of the benchmark: scenario presets, the worker pool, progress, statistics."""

import math
from pathlib import Path
import sys
import time
from typing import Callable, Dict, Iterable, List, Optional, Sequence, Union

import numpy as np

from srcseek_ros.batch import load_scenario_params
from srcseek_ros.montecarlo import Engine

# Where a part's runs go: a pool size (multiprocessing, the default) or an engine.
Workers = Union[int, Engine]

MOTIONS = ('stationary', 'straight', 'circular')
STRATEGIES = ('est', 'info', 'joint')
MAX_WORKERS = 2

# The paper read literally: always reverse at the ray crossing, lambda as printed, no
# robustness options.  The EKF's process noise is not stated in the paper; the project's
# q from config/ is kept (stated in the report).
PAPER_READING = {
    'guidance.switching': 'literal',
    'guidance.lambda_mode': 'paper',
    'guidance.lambda_c': 1.0,
    'guidance.min_turn_deg': 0.0,
    'estimator.model': 'random_walk',
    'estimator.max_step_m': 0.0,
    'estimator.gate_sigma': 0.0,
}


def default_config_dir() -> Path:
    """``config/`` of the source tree this package was imported from."""
    return Path(__file__).resolve().parents[2] / 'config'


def scenario_file(config_dir: Path, motion: str) -> Path:
    """Return the params file of one of the paper's three source motions."""
    return Path(config_dir) / f'paper_{motion}.yaml'


def preset_params(config_dir: Path, motion: str, preset: str,
                  extra: Optional[Dict[str, object]] = None,
                  duration: Optional[float] = None) -> Dict[str, object]:
    """
    Resolve the parameters of ``motion`` under a preset.

    Presets: ``recommended`` is is the config/ file as it stands; ``paper`` overlays
    :data:`PAPER_READING` with the paper's stopping rule for the stationary source and
    ``never`` for the moving ones (the paper's rule would end tracking); ``paper_nostop``
    is the paper reading with ``never``.
    """
    overrides: Dict[str, object] = {}
    if preset in ('paper', 'paper_nostop'):
        overrides.update(PAPER_READING)
        stop = 'paper' if (preset == 'paper' and motion == 'stationary') else 'never'
        overrides['guidance.stop_rule'] = stop
    elif preset != 'recommended':
        raise ValueError(f'unknown preset {preset!r}')
    overrides.update(extra or {})
    if duration is not None:
        overrides['sim.duration'] = duration
    return load_scenario_params(str(scenario_file(config_dir, motion)), overrides)


def straight_line_time(p: Dict[str, object]) -> float:
    """``|x0 - s0| / u``: the time a straight dash to the source's start would take (s)."""
    x0 = p['agent.start']
    s0 = p['source.start']
    return math.hypot(s0[0] - x0[0], s0[1] - x0[1]) / p['agent.speed']


class Progress:
    """Progress of a batch of tasks on stderr (in place on a terminal, else every 10%)."""

    def __init__(self, label: str, total: int, stream=None):
        """Start counting ``total`` tasks under ``label``."""
        self.label = label
        self.total = max(total, 1)
        self.done = 0
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, 'isatty') and self.stream.isatty()
        self.t0 = time.perf_counter()
        self._last_decile = -1

    def step(self, note: str = '') -> None:
        """One more task finished."""
        self.done += 1
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / self.done * (self.total - self.done)
        line = (f'[{self.label}] {self.done}/{self.total} {elapsed:.0f} s elapsed, '
                f'~{eta:.0f} s left {note}')
        decile = 10 * self.done // self.total
        if self.tty:
            end = '\n' if self.done >= self.total else ''
            print('\r' + line.ljust(100), end=end, file=self.stream, flush=True)
        elif decile != self._last_decile or self.done >= self.total:
            self._last_decile = decile
            print(line, file=self.stream, flush=True)


def run_tasks(func: Callable, tasks: Sequence, workers: Workers, label: str) -> List:
    """
    ``func`` over ``tasks``, results in order, with a progress line.

    ``workers`` is a pool size (up to :data:`MAX_WORKERS` processes, the bench's default)
    or an :class:`~srcseek_ros.montecarlo.Engine` (a Dask cluster, local or by address).
    """
    if not isinstance(workers, Engine):
        workers = Engine('pool', workers=max(1, min(int(workers), MAX_WORKERS)))
    progress = Progress(label, len(tasks))
    return workers.map_tasks(func, tasks, lambda done, total, result: progress.step())


def finite(values: Iterable) -> np.ndarray:
    """Return the finite numbers among ``values`` (``None`` and non-finite dropped)."""
    return np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)


def quantiles(values: Iterable, unreached_inf: bool = False) -> Dict[str, Optional[float]]:
    """
    Median, mean and 90th percentile; ``None`` values count as +inf if ``unreached_inf``.

    With ``unreached_inf`` the mean is over the finite values only and a quantile that
    falls on an unreached run is ``None`` (JSON has no infinity).
    """
    vals = list(values)
    if unreached_inf:
        arr = np.array([math.inf if v is None else v for v in vals], dtype=float)
    else:
        arr = finite(vals)
    if arr.size == 0:
        return {'median': None, 'mean': None, 'p90': None, 'n': 0}
    fin = arr[np.isfinite(arr)]

    def q(pct):
        v = float(np.percentile(arr, pct, method='lower' if unreached_inf else 'linear'))
        return v if math.isfinite(v) else None

    return {'median': q(50), 'mean': float(np.mean(fin)) if fin.size else None,
            'p90': q(90), 'n': int(arr.size)}


def rate(flags: Iterable[bool]) -> Optional[float]:
    """Fraction of true flags (``None`` for none)."""
    flags = list(flags)
    return float(np.mean(flags)) if flags else None
