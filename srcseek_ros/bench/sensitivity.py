"""
Part 4 - sensitivity and robustness: one parameter at a time around the presets.

Every sweep starts from the recommended preset (config/ as it stands) of the stationary
and the circular source (the easiest and the hardest case) and changes one parameter;
the lambda sweep does so under both lambda readings.  A further sweep moves the agent's
start to 20 poses around the source.
"""

from dataclasses import dataclass, field as dc_field
import math
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from srcseek_ros.bench.common import (preset_params, quantiles, rate, run_tasks, STRATEGIES,
                                      Workers)
from srcseek_ros.core import closed_loop
from srcseek_ros.core.metrics import SUCCESS_DISTANCE_M
from srcseek_ros.core.scenario import scenario_from

SWEEP_MOTIONS = ('stationary', 'circular')
WORKS = 0.8
BREAKS = 0.5
POSE_COUNT = 20
POSE_HEADING_SEED = 20240


@dataclass(frozen=True)
class Sweep:
    """One parameter, its values, which strategies it concerns, and named variants."""

    name: str
    parameter: str
    values: Tuple[float, ...]
    strategies: Tuple[str, ...] = STRATEGIES
    variants: Dict[str, dict] = dc_field(default_factory=lambda: {'': {}})
    logx: bool = True
    label: str = ''


SWEEPS = (
    Sweep('lambda_c', 'guidance.lambda_c', (0.01, 0.1, 1.0, 10.0, 100.0), ('joint',),
          {'lambda paper': {'guidance.lambda_mode': 'paper'},
           'lambda text': {'guidance.lambda_mode': 'text'}}, True, 'c in lambda (m^2)'),
    Sweep('process_noise', 'estimator.process_noise', (1e-4, 1e-3, 1e-2, 1e-1),
          label='EKF q (m^2/s)'),
    Sweep('measurement_period', 'sim.measurement_period', (0.1, 0.2, 0.5, 1.0),
          label='measurement period (s)'),
    Sweep('noise_variance', 'field.noise_variance', (0.01, 0.1, 1.0),
          label='noise variance R (x1, x10, x100)'),
    Sweep('sigma', 'field.sigma', (7.0, 14.0, 28.0), label='field sigma (m), model matched'),
)


@dataclass(frozen=True)
class SensTask:
    """One seeded run of the sensitivity study."""

    motion: str
    strategy: str
    seed: int
    params: dict


def run_sens(task: SensTask) -> dict:
    """Run one task; terminal figures only."""
    r = closed_loop.run(scenario_from(task.params), seed=task.seed, strategy=task.strategy)
    return {'terminal_error_m': r['terminal_error_m'], 'final_distance_m': r['final_distance_m'],
            'stopped_early': r['stopped_early'], 'loops': r['loops']}


def start_poses(p: dict, count: int = POSE_COUNT) -> List[Tuple[float, float, float]]:
    """
    ``count`` start poses on the circle of radius ``|x0 - s0|`` around the source start.

    Headings: the bearing to the source plus an offset drawn uniformly from [-pi, pi)
    with a fixed seed (:data:`POSE_HEADING_SEED`), so some poses face away from it.
    """
    s0 = p['source.start']
    x0 = p['agent.start']
    r = math.hypot(s0[0] - x0[0], s0[1] - x0[1])
    offsets = np.random.default_rng(POSE_HEADING_SEED).uniform(-math.pi, math.pi, count)
    poses = []
    for k in range(count):
        th = 2.0 * math.pi * k / count + math.atan2(x0[1] - s0[1], x0[0] - s0[0])
        x = s0[0] + r * math.cos(th)
        y = s0[1] + r * math.sin(th)
        bearing = math.atan2(s0[1] - y, s0[0] - x)
        yaw = math.atan2(math.sin(bearing + offsets[k]), math.cos(bearing + offsets[k]))
        poses.append((round(x, 6), round(y, 6), round(yaw, 6)))
    return poses


def _summary(results: List[dict]) -> dict:
    return {
        'runs': len(results),
        'success_rate': rate(r['final_distance_m'] is not None
                             and r['final_distance_m'] <= SUCCESS_DISTANCE_M for r in results),
        'terminal_error_m': quantiles(r['terminal_error_m'] for r in results),
        'final_distance_m': quantiles(r['final_distance_m'] for r in results),
        'stopped_early_rate': rate(bool(r['stopped_early']) for r in results),
    }


def _judge(rows: List[dict], values: Sequence[float]) -> dict:
    """Values where success >= WORKS, and those where it is below BREAKS."""
    by_value = {r['value']: r['success_rate'] for r in rows}
    works = [v for v in values if by_value.get(v) is not None and by_value[v] >= WORKS]
    broken = [v for v in values if by_value.get(v) is not None and by_value[v] < BREAKS]
    return {'works_at': works, 'breaks_at': broken}


def run_part(config_dir: Path, seeds: List[int], pose_seeds: List[int], workers: Workers,
             duration: Optional[float] = None,
             motions: Sequence[str] = SWEEP_MOTIONS) -> dict:
    """Run every sweep; return per-point summaries and judgements."""
    jobs: List[Tuple[dict, SensTask]] = []
    for sweep in SWEEPS:
        for variant, extra in sweep.variants.items():
            for motion in motions:
                for value in sweep.values:
                    over = dict(extra)
                    over[sweep.parameter] = value
                    p = preset_params(config_dir, motion, 'recommended', over, duration)
                    for strategy in sweep.strategies:
                        meta = {'sweep': sweep.name, 'variant': variant, 'value': value,
                                'motion': motion, 'strategy': strategy}
                        for seed in seeds:
                            jobs.append((meta, SensTask(motion, strategy, seed, p)))
    for motion in motions:
        base = preset_params(config_dir, motion, 'recommended', duration=duration)
        for k, pose in enumerate(start_poses(base)):
            p = preset_params(config_dir, motion, 'recommended', {'agent.start': list(pose)},
                              duration)
            for strategy in STRATEGIES:
                meta = {'sweep': 'start_pose', 'variant': '', 'value': k, 'motion': motion,
                        'strategy': strategy, 'pose': list(pose)}
                for seed in pose_seeds:
                    jobs.append((meta, SensTask(motion, strategy, seed, p)))
    # The same run appears in several sweeps (each sweep passes through the preset).
    unique: Dict[tuple, int] = {}
    tasks: List[SensTask] = []
    for _, task in jobs:
        key = (task.motion, task.strategy, task.seed, tuple(sorted(task.params.items())))
        if key not in unique:
            unique[key] = len(tasks)
            tasks.append(task)
    results = run_tasks(run_sens, tasks, workers, 'part 4 sensitivity')
    groups: Dict[tuple, dict] = {}
    for meta, task in jobs:
        key = (meta['sweep'], meta['variant'], meta['value'], meta['motion'], meta['strategy'])
        g = groups.setdefault(key, {'meta': meta, 'results': []})
        g['results'].append(results[unique[(task.motion, task.strategy, task.seed,
                                            tuple(sorted(task.params.items())))]])
    rows = [dict(g['meta'], **_summary(g['results'])) for g in groups.values()]
    judged = []
    for sweep in SWEEPS:
        for variant in sweep.variants:
            for motion in motions:
                for strategy in sweep.strategies:
                    sel = [r for r in rows if r['sweep'] == sweep.name
                           and r['variant'] == variant and r['motion'] == motion
                           and r['strategy'] == strategy]
                    judged.append(dict({'sweep': sweep.name, 'variant': variant,
                                        'motion': motion, 'strategy': strategy},
                                       **_judge(sel, sweep.values)))
    poses = {}
    for motion in motions:
        for strategy in STRATEGIES:
            sel = [r for r in rows if r['sweep'] == 'start_pose' and r['motion'] == motion
                   and r['strategy'] == strategy]
            ok = [r['value'] for r in sel if r['success_rate'] >= WORKS]
            poses[f'{motion}/{strategy}'] = {
                'poses': len(sel), 'poses_success_ge_80pct': len(ok),
                'mean_success_rate': float(np.mean([r['success_rate'] for r in sel]))
                if sel else None,
                'failing_poses': [r['pose'] for r in sel if r['success_rate'] < BREAKS]}
    return {'seeds': list(seeds), 'pose_seeds': list(pose_seeds), 'motions': list(motions),
            'unique_runs': len(tasks), 'rows': rows, 'judgement': judged,
            'start_poses': poses,
            'sweeps': [{'name': s.name, 'parameter': s.parameter, 'values': list(s.values),
                        'strategies': list(s.strategies), 'variants': list(s.variants),
                        'label': s.label, 'logx': s.logx} for s in SWEEPS]}
