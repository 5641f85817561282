"""
Part 6 - the mismatch matrix: the true field differs from the configured model.

Every cell sets the world (``truth.*``) apart from what a configuration believes
(``field.*``): amplitude x {0.25, 0.5, 1, 2, 4}, sigma x {0.5, 0.7, 1, 1.5, 2}, a
background of {0, 10 %, 50 %} of the peak, an anisotropic truth (``sigma_x = 2 sigma_y``,
same area as the model: ``sqrt(2) sigma`` by ``sigma / sqrt(2)``, axes along x and y), and
a start 3 sigma from the source (on the paper's bearing, same heading) with a broad prior
(``P0 = 400 m^2``).  The truth is always the paper's field scaled by the cell, whatever the
configuration believes, so every configuration faces the same world.  Each cell runs the
three source motions of the paper (``source.*`` of ``config/paper_<motion>.yaml``) for
each configuration (``paper`` = each motion's own paper file; any other params file gets
the paper file's ``source.*``) and each filter: N seeds for the configuration's own
filter, N / 5 for the others.  Any other configuration starts where the paper's agent
starts and measures the paper's world; its model and prior are its own.
"""

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

from srcseek_ros.batch import load_scenario_params
from srcseek_ros.bench.common import (MOTIONS, preset_params, quantiles, rate, run_tasks,
                                      scenario_file, straight_line_time)
from srcseek_ros.core import closed_loop
from srcseek_ros.core.ekf import FILTERS
from srcseek_ros.core.metrics import SUCCESS_DISTANCE_M
from srcseek_ros.core.scenario import scenario_from

PAPER = 'paper'
UNKNOWN_FIELD = 'unknown_field.yaml'
OTHER_FILTER_DIVISOR = 5
FAR_START_SIGMAS = 3.0
BROAD_PRIOR_M2 = 400.0
RUNS_FILE = 'mismatch_runs.json'   # every run of the part, beside bench.json


@dataclass(frozen=True)
class Cell:
    """One kind of mismatch: ``group`` (amplitude, sigma, background, shape, start), value."""

    group: str
    value: float

    @property
    def key(self) -> str:
        """Return a short name, e.g. ``amplitude_x0.5``, ``background_10pct``."""
        if self.group in ('amplitude', 'sigma'):
            return f'{self.group}_x{self.value:g}'
        if self.group == 'background':
            return f'background_{100 * self.value:.0f}pct'
        return self.group

    @property
    def label(self) -> str:
        """Return the row label of the report."""
        if self.group in ('amplitude', 'sigma'):
            return f'{self.group} x {self.value:g}'
        if self.group == 'background':
            return f'background {100 * self.value:.0f} % of the peak'
        return {'anisotropic': 'anisotropic (sigma_x = 2 sigma_y)',
                'far_start': 'start 3 sigma out, P0 = 400 m^2'}[self.group]

    def as_dict(self) -> Dict[str, object]:
        """Return the cell as ``bench.json`` and the mismatch figure describe it."""
        return {'key': self.key, 'group': self.group, 'value': self.value, 'label': self.label}


CELLS: Tuple[Cell, ...] = tuple(
    [Cell('amplitude', v) for v in (0.25, 0.5, 1.0, 2.0, 4.0)]
    + [Cell('sigma', v) for v in (0.5, 0.7, 1.0, 1.5, 2.0)]
    + [Cell('background', v) for v in (0.0, 0.1, 0.5)]
    + [Cell('anisotropic', 1.0), Cell('far_start', 1.0)])
GROUPS = ('amplitude', 'sigma', 'background', 'anisotropic', 'far_start')


def select_cells(names: Optional[Sequence[str]]) -> List[Cell]:
    """Return the cells named by key or group (all for None); unknown names: ValueError."""
    if not names:
        return list(CELLS)
    known = {c.key for c in CELLS} | set(GROUPS)
    bad = [n for n in names if n not in known]
    if bad:
        raise ValueError(f'unknown mismatch cell(s) {bad}: use a group ({", ".join(GROUPS)}) '
                         f'or a cell ({", ".join(c.key for c in CELLS)})')
    return [c for c in CELLS if c.key in names or c.group in names]


def default_configs(config_dir: Path) -> List[str]:
    """Return the paper's files, and ``unknown_field.yaml`` where it exists."""
    out = [PAPER]
    if (Path(config_dir) / UNKNOWN_FIELD).exists():
        out.append(str(Path(config_dir) / UNKNOWN_FIELD))
    return out


def config_name(config: str) -> str:
    """Return ``paper`` or the file's stem."""
    return PAPER if config == PAPER else Path(config).stem


def world_overrides(paper: Dict[str, object], cell: Cell) -> Dict[str, object]:
    """Return the ``truth.*`` (and start, prior) settings of ``cell``, from the paper."""
    a = float(paper['field.amplitude'])
    sigma = float(paper['field.sigma'])
    out: Dict[str, object] = {
        'truth.amplitude': a, 'truth.sigma_x': sigma, 'truth.sigma_y': sigma,
        'truth.background': 0.0, 'truth.sensor.noise_variance': paper['field.noise_variance']}
    if cell.group == 'amplitude':
        out['truth.amplitude'] = a * cell.value
    elif cell.group == 'sigma':
        out['truth.sigma_x'] = out['truth.sigma_y'] = sigma * cell.value
    elif cell.group == 'background':
        out['truth.background'] = a * cell.value
    elif cell.group == 'anisotropic':
        out['truth.sigma_x'] = sigma * math.sqrt(2.0)
        out['truth.sigma_y'] = sigma / math.sqrt(2.0)
    elif cell.group == 'far_start':
        s0 = paper['source.start']
        x0 = paper['agent.start']
        bearing = math.atan2(x0[1] - s0[1], x0[0] - s0[0])
        r = FAR_START_SIGMAS * sigma
        out['agent.start'] = [s0[0] + r * math.cos(bearing), s0[1] + r * math.sin(bearing),
                              x0[2]]
        out['estimator.initial_variance'] = BROAD_PRIOR_M2
    return out


def cell_params(config_dir: Path, config: str, motion: str, cell: Cell, kind: str,
                duration: Optional[float] = None) -> Dict[str, object]:
    """Resolve the parameters of one configuration, motion, cell and filter."""
    paper = preset_params(config_dir, motion, 'recommended', duration=duration)
    over: Dict[str, object] = {}
    if config != PAPER:  # the paper's world and geometry, the configuration's beliefs
        over.update({n: v for n, v in paper.items() if n.startswith('source.')})
        over['agent.start'] = paper['agent.start']
    over.update(world_overrides(paper, cell))
    path = str(scenario_file(config_dir, motion)) if config == PAPER else config
    own = load_scenario_params(path, {})
    # the true sensor mean is the paper's: truth bias = paper bias - the believed one
    over['truth.sensor.bias'] = float(paper['field.noise_bias']) - float(own['field.noise_bias'])
    over['estimator.filter'] = kind
    if duration is not None:
        over['sim.duration'] = duration
    return load_scenario_params(path, over)


@dataclass(frozen=True)
class MismatchTask:
    """One seeded run of one cell."""

    config: str
    motion: str
    cell: str
    kind: str
    seed: int
    params: dict


def run_cell(task: MismatchTask) -> dict:
    """Run one task; keep the terminal figures."""
    r = closed_loop.run(scenario_from(task.params), seed=task.seed)
    t2 = r['time_to_2m_s']
    return {'config': task.config, 'motion': task.motion, 'cell': task.cell,
            'filter': task.kind, 'seed': task.seed,
            'terminal_error_m': r['terminal_error_m'],
            'final_distance_m': r['final_distance_m'],
            'time_to_2m_ratio': None if t2 is None else t2 / straight_line_time(task.params),
            'sim_time_s': r['sim_time_s'], 'wall_time_s': r['wall_time_s'],
            'position_resets': r['position_resets'],
            'stopped': r['stopped_early'], 'resumes': r['resumes'],
            'found_refusals': r['found_refusals'], 'level_refusals': r['level_refusals']}


def summarize(runs: List[dict]) -> dict:
    """Return success, median terminal error, time to 2 m over the straight-line time."""
    return {
        'runs': len(runs),
        'success_rate': rate(r['final_distance_m'] is not None
                             and r['final_distance_m'] <= SUCCESS_DISTANCE_M for r in runs),
        'terminal_error_m': quantiles(r['terminal_error_m'] for r in runs),
        'time_to_2m_ratio': quantiles((r['time_to_2m_ratio'] for r in runs),
                                      unreached_inf=True),
    }


def run_part(config_dir: Path, configs: Sequence[str], seeds: int, workers,
             duration: Optional[float] = None, motions: Sequence[str] = MOTIONS,
             cells: Optional[Sequence[Cell]] = None,
             filters: Sequence[str] = FILTERS, seed_start: int = 0) -> dict:
    """
    Run the matrix; return one row per configuration, motion, cell and filter.

    Each cell runs seeds ``seed_start, seed_start + 1, ...`` (``seeds`` of them for the
    configuration's own filter, a fifth for the others), so a matrix can be split into
    seed ranges and its records joined: a seed's run is the same in any range.

    ``run_records`` holds every run's terminal figures (:func:`run_cell`), for
    ``mismatch_runs.json`` beside ``bench.json``: which seeds failed a cell, and how far out.
    """
    cells = list(CELLS if cells is None else cells)
    if isinstance(seed_start, bool) or not isinstance(seed_start, int) or seed_start < 0:
        raise ValueError(f'seed_start must be an integer >= 0, got {seed_start!r}')
    other_seeds = max(1, seeds // OTHER_FILTER_DIVISOR)
    tasks: List[MismatchTask] = []
    own_filter: Dict[str, str] = {}
    # The matched world appears in three groups (x1, x1, 0 %): run it once.
    same_as: Dict[tuple, tuple] = {}
    first: Dict[tuple, tuple] = {}
    for config in configs:
        name = config_name(config)
        path = str(scenario_file(config_dir, MOTIONS[0])) if config == PAPER else config
        own_filter[name] = str(load_scenario_params(path, {})['estimator.filter'])
        for motion in motions:
            for cell in cells:
                for kind in filters:
                    p = cell_params(config_dir, config, motion, cell, kind, duration)
                    here = (name, motion, cell.key, kind)
                    same_as[here] = first.setdefault(
                        (name, motion, kind, tuple(sorted(p.items()))), here)
                    if same_as[here] != here:
                        continue
                    n = seeds if kind == own_filter[name] else other_seeds
                    tasks += [MismatchTask(name, motion, cell.key, kind, s, p)
                              for s in range(seed_start, seed_start + n)]
    runs = run_tasks(run_cell, tasks, workers, 'part 6 mismatch')
    groups: Dict[tuple, List[dict]] = {}
    for r in runs:
        groups.setdefault((r['config'], r['motion'], r['cell'], r['filter']), []).append(r)
    rows = []
    for here, source in same_as.items():
        config, motion, cell, kind = here
        rows.append({'config': config, 'motion': motion, 'cell': cell, 'filter': kind,
                     'default_filter': kind == own_filter[config],
                     'same_runs_as': None if source == here else source[2],
                     **summarize(groups[source])})
    return {'seeds': seeds, 'other_filter_seeds': other_seeds, 'seed_start': seed_start,
            'configs': [config_name(c) for c in configs],
            'config_files': {config_name(c): (PAPER if c == PAPER else str(Path(c).resolve()))
                             for c in configs},
            'default_filter': own_filter, 'motions': list(motions), 'filters': list(filters),
            'cells': [c.as_dict() for c in cells],
            'rows': rows, 'runs': len(runs), 'run_records': runs}
