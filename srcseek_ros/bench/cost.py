"""
Part 3a - compute cost of the core: EKF update, guidance step, batch speed, profile, bank.

Every figure is measured in this process on one core (the part runs while no worker pool
is alive).  The estimators are measured side by side in the same run: the EKF on both
backends (``fast``, the default, and ``filterpy``) and the particle filter.
"""

import cProfile
from dataclasses import replace
import io
import math
from pathlib import Path
import pstats
import time
from typing import Dict, List, Optional

import numpy as np

from srcseek_ros.batch import load_scenario_params
from srcseek_ros.bench.common import preset_params
from srcseek_ros.core import closed_loop
from srcseek_ros.core.ekf import BACKENDS
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.guidance import estimator_reader, LoopSwitchingGuidance
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.core.unicycle import Pose2D, propagate


def _loop_poses(n: int, dt: float = 0.1) -> List[Pose2D]:
    """Make a unicycle circle near the paper's source (1 m loops), ``n`` poses."""
    pose = Pose2D(20.0, 20.0, 0.0)
    out = []
    for _ in range(n):
        out.append(pose)
        pose = propagate(pose, 0.6, 0.6, dt)
    return out


def ekf_update_us(sc, n: int = 5000, repeats: int = 5) -> Dict[str, float]:
    """Wall time of one predict + update of ``sc``'s estimator (microseconds per measurement)."""
    poses = _loop_poses(n)
    rng = np.random.default_rng(0)
    truth = sc.source.position(0.0)
    zs = [sc.field.measure(p.xy, truth, float(u)) for p, u in zip(poses, rng.standard_normal(n))]
    times = []
    for _ in range(repeats):
        ekf = make_estimator(sc.field, sc.estimator, 0)
        t0 = time.perf_counter()
        for p, z in zip(poses, zs):
            ekf.predict(0.1)
            ekf.update(z, p.xy)
        times.append((time.perf_counter() - t0) / n * 1e6)
    return {'median_us': float(np.median(times)), 'min_us': float(np.min(times)),
            'measurements': n, 'repeats': repeats}


def bank_step_us(sc, n: int = 3000) -> Dict[str, float]:
    """
    Wall and CPU time of one estimator step as the batch simulator runs it (us).

    Predict + update + the estimate guidance reads (:func:`estimator_reader`), the mean
    over ``n`` steps of a 1 m loop near the source; meant for the motion bank
    (``config/unknown_field.yaml``), whose mixture moments are computed when read.  CPU
    time (``time.process_time``) leaves out the waits for a core on a loaded host.
    """
    pose = Pose2D(20.0, 20.0, 0.0)
    rng = np.random.default_rng(0)
    truth = sc.source.position(0.0)
    inputs = []
    for _ in range(n):
        inputs.append((pose.xy, sc.field.measure(pose.xy, truth,
                                                 float(rng.standard_normal()))))
        pose = propagate(pose, 0.6, 0.6, 0.1)
    est = make_estimator(sc.field, sc.estimator, 0)
    read = estimator_reader(est)
    t0, c0 = time.perf_counter(), time.process_time()
    for xy, z in inputs:
        est.predict(0.1)
        est.update(z, xy)
        read()
    return {'wall_us': (time.perf_counter() - t0) / n * 1e6,
            'cpu_us': (time.process_time() - c0) / n * 1e6, 'steps': n,
            'members': len(getattr(est, 'members', (est,)))}


ESTIMATORS = ('ekf_fast', 'ekf_filterpy', 'pf', 'pf_fused', 'pf_reference', 'pf_fast')
# The particle filter's steps (``pf`` is the one the config sets): kernel and process-noise
# interval and normals (estimator.pf_kernel, estimator.pf_noise_every, estimator.pf_normals:
# None keeps the config's); part 3a runs those in ESTIMATORS, docs/bench/pf_step_ab.py all.
# pf_reference is the filter before session 9, pf_fused the files' step before session 22.
PF_STEPS = {'pf_reference': ('reference', 1, 'ziggurat'), 'pf_fused': ('fused', 1, 'ziggurat'),
            'pf_fast': ('fused', 10, None)}


def with_estimator(sc, kind: str):
    """
    Return ``sc`` with estimator ``kind`` (one of :data:`ESTIMATORS`).

    ``pf`` is the particle filter as the config sets it; the keys of :data:`PF_STEPS` the
    particle filter with that step.
    """
    if kind == 'pf':
        return replace(sc, estimator=replace(sc.estimator, filter_type='particle'))
    if kind in PF_STEPS:
        kernel, every, normals = PF_STEPS[kind]
        return replace(sc, estimator=replace(sc.estimator, filter_type='particle',
                                             pf_kernel=kernel, pf_noise_every=every,
                                             pf_normals=normals or sc.estimator.pf_normals))
    backend = kind.split('_', 1)[-1]
    if not kind.startswith('ekf_') or backend not in BACKENDS:
        raise ValueError(f'unknown estimator {kind!r}; one of {ESTIMATORS}')
    return replace(sc, estimator=replace(sc.estimator, filter_type='extended',
                                         backend=backend))


def guidance_step_us(sc, n: int = 5000, repeats: int = 5) -> Dict[str, float]:
    """Wall time of one guidance tick: ``step`` + ``observe`` + ``set_estimate`` (us)."""
    times = []
    truth = sc.source.position(0.0)
    for _ in range(repeats):
        g = LoopSwitchingGuidance(sc.field, sc.guidance)
        pose = sc.start
        spent = 0.0
        dt = sc.control_period
        for k in range(n):
            z = sc.field.value(pose.xy, truth)
            t0 = time.perf_counter()
            cmd = g.step(k * dt, pose, dt)
            g.observe(z)
            g.set_estimate((truth[0] + 0.5, truth[1] - 0.5), 1.0)
            spent += time.perf_counter() - t0
            pose = propagate(pose, cmd.v, cmd.omega, dt)
        times.append(spent / n * 1e6)
    return {'median_us': float(np.median(times)), 'min_us': float(np.min(times)),
            'ticks': n, 'repeats': repeats}


def plant_sensor_floor_us(sc, n: int = 5000) -> float:
    """Per-step cost of the plant and sensor alone (no estimator, no guidance), us."""
    rng = np.random.default_rng(0)
    noise = rng.standard_normal(n).tolist()
    pose = sc.start
    t0 = time.perf_counter()
    for k in range(n):
        truth = sc.source.position(k * 0.1)
        sc.field.measure(pose.xy, truth, noise[k])
        pose = propagate(pose, 0.6, 0.6, 0.1)
    return (time.perf_counter() - t0) / n * 1e6


def batch_speed(config_dir: Path, duration: Optional[float], seeds=(0, 1, 2),
                estimator: str = 'ekf_fast') -> Dict[str, dict]:
    """Sim seconds per wall second of whole runs (recommended preset, joint, one core)."""
    out = {}
    for motion in ('stationary', 'straight', 'circular'):
        p = preset_params(config_dir, motion, 'recommended',
                          {'guidance.stop_rule': 'never'}, duration)
        sc = with_estimator(scenario_from(p), estimator)
        sim = wall = 0.0
        steps = 0
        for seed in seeds:
            r = closed_loop.run(sc, seed=seed, strategy='joint')
            sim += r['sim_time_s']
            wall += r['wall_time_s']
            steps += int(round(r['sim_time_s'] / sc.control_period))
        out[motion] = {'sim_s': sim, 'wall_s': wall, 'sim_s_per_wall_s': sim / wall,
                       'us_per_step': wall / steps * 1e6, 'runs': len(seeds)}
    return out


# Part 3a's closed loops: every estimator once a repeat, the repeats' median per source.
SPEED_REPEATS = 5


def alternated_speeds(config_dir: Path, duration: Optional[float], seeds, kinds,
                      repeats: int = SPEED_REPEATS) -> Dict[str, Dict[str, dict]]:
    """
    :func:`batch_speed` of every estimator in ``kinds``, the kinds alternated ``repeats`` times.

    This host's speed drifts by up to 2x within seconds (docs/BENCHMARKS.md part 3, session
    22), so one pass per estimator compares moments as much as estimators; in alternation
    each repeat samples them all under the same drift.  Per kind and source: the figures of
    the repeat with the median speed (``repeats`` odd: the median itself), with
    ``sim_s_per_wall_s_range`` (slowest, fastest) and ``repeats``.
    """
    if repeats < 1:
        raise ValueError(f'repeats must be >= 1, got {repeats}')
    runs: Dict[str, List[Dict[str, dict]]] = {kind: [] for kind in kinds}
    for _ in range(repeats):
        for kind in kinds:
            runs[kind].append(batch_speed(config_dir, duration, seeds, kind))
    out: Dict[str, Dict[str, dict]] = {}
    for kind, passes in runs.items():
        out[kind] = {}
        for motion in passes[0]:
            ordered = sorted((p[motion] for p in passes), key=lambda b: b['sim_s_per_wall_s'])
            middle = dict(ordered[len(ordered) // 2])
            middle['sim_s_per_wall_s_range'] = [ordered[0]['sim_s_per_wall_s'],
                                                ordered[-1]['sim_s_per_wall_s']]
            middle['repeats'] = repeats
            out[kind][motion] = middle
    return out


def profile_run(config_dir: Path, duration: Optional[float], top: int = 15,
                estimator: str = 'ekf_fast') -> dict:
    """Profile one circular-source run (recommended preset, joint): where time goes."""
    p = preset_params(config_dir, 'circular', 'recommended', duration=duration)
    sc = with_estimator(scenario_from(p), estimator)
    prof = cProfile.Profile()
    prof.enable()
    closed_loop.run(sc, seed=0, strategy='joint')
    prof.disable()
    stats = pstats.Stats(prof, stream=io.StringIO())
    total = stats.total_tt
    rows = []
    for (filename, line, name), (cc, nc, tt, ct, _) in stats.stats.items():
        rows.append({'function': f'{Path(filename).name}:{line}({name})', 'calls': nc,
                     'tottime_s': tt, 'cumtime_s': ct,
                     'tottime_pct': 100.0 * tt / total if total else math.nan})
    rows.sort(key=lambda r: -r['tottime_s'])
    groups: Dict[str, float] = {}
    for (filename, _, _), (_, _, tt, _, _) in stats.stats.items():
        groups[_bucket(filename)] = groups.get(_bucket(filename), 0.0) + tt
    return {'estimator': estimator, 'total_s': total, 'top': rows[:top],
            'by_module_pct': {k: 100.0 * v / total for k, v in
                              sorted(groups.items(), key=lambda kv: -kv[1])}}


def _bucket(filename: str) -> str:
    """Which part of the stack a profiled function belongs to."""
    f = filename.replace('\\', '/')
    if 'filterpy' in f:
        return 'filterpy'
    if '/numpy/' in f or f.startswith('~') or f == '~':
        return 'numpy and builtins'
    if 'srcseek_ros/core/' in f:
        return 'srcseek_ros.core.' + Path(f).stem
    if '/scipy/' in f:
        return 'scipy'
    return 'other'


def run_part(config_dir: Path, duration: Optional[float], quick: bool) -> dict:
    """
    All of part 3a, every estimator in the same run.

    ``ekf_update``, ``batch`` and ``profile`` are the default estimator's (the EKF, backend
    fast); ``*_by_estimator`` hold ``ekf_fast``, ``ekf_filterpy`` and ``pf`` side by side.
    """
    sc = scenario_from(preset_params(config_dir, 'stationary', 'recommended', duration=duration))
    n = 1000 if quick else 5000
    seeds = (0,) if quick else (0, 1, 2)
    updates = {kind: ekf_update_us(with_estimator(sc, kind),
                                   n // 5 if kind.startswith('pf') else n)
               for kind in ESTIMATORS}
    guid = guidance_step_us(sc, n)
    floor = plant_sensor_floor_us(sc, n)
    speeds = alternated_speeds(config_dir, duration, seeds, ESTIMATORS,
                               1 if quick else SPEED_REPEATS)
    profiles = {kind: profile_run(config_dir, duration, estimator=kind)
                for kind in ('ekf_fast', 'pf')}
    bank = scenario_from(load_scenario_params(str(config_dir / 'unknown_field.yaml'), {}))
    return {'bank_step': bank_step_us(bank, n // 2),
            'ekf_update': updates['ekf_fast'], 'update_by_estimator': updates,
            'pf_particles': sc.estimator.pf_particles,
            'guidance_step': guid, 'plant_sensor_us_per_step': floor,
            'batch': speeds['ekf_fast'], 'batch_by_estimator': speeds,
            'profile': profiles['ekf_fast'], 'profile_pf': profiles['pf']}
