"""
A closed loop whose measurements come from a different field than the estimator's model.

Test helper (and a measurement script) for the estimated field parameters, until the
truth model of the simulated world is merged: the same core objects as
``core.closed_loop.run`` (estimator, guidance, unicycle), measurements drawn from
``truth`` plus a constant ``background``.

    python test/field_loop.py config/unknown_field.yaml --seeds 20 --amplitude 2 \
        --sigma 1 --background 0.1     # factors of the model's A and sigma, b / A
"""

import argparse
from dataclasses import replace
import math
import statistics
import sys

import numpy as np

from srcseek_ros.core import params as core_params
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.guidance import LoopSwitchingGuidance
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.core.unicycle import propagate


def run(sc, truth: GaussianField, background: float = 0.0, seed: int = 0,
        strategy: str = 'est', duration=None) -> dict:
    """Run once; measurements from ``truth`` + ``background``; return final figures."""
    rng = np.random.default_rng(seed)
    est = make_estimator(sc.field, sc.estimator, seed)
    guidance = LoopSwitchingGuidance(sc.field, replace(sc.guidance, strategy=strategy))
    pose, dt = sc.start, sc.control_period
    duration = sc.duration if duration is None else duration
    next_meas, last_t = 0.0, None
    t = 0.0
    time_to_2m = None
    for k in range(int(round(duration / dt))):
        t = k * dt
        src = sc.source.position(t)
        if time_to_2m is None and math.dist(pose.xy, src) <= 2.0:
            time_to_2m = t
        command = guidance.step(t, pose, dt)
        if guidance.converged:
            break
        if t + 1e-9 >= next_meas:
            z = (truth.value(pose.xy, src) + background + truth.noise_bias
                 + math.sqrt(truth.noise_variance) * float(rng.standard_normal()))
            if last_t is not None:
                est.predict(t - last_t)
            est.update(z, pose.xy)
            last_t = t
            next_meas += sc.measurement_period
            guidance.observe(z)
            guidance.set_estimate(est.position_xy(), est.trace_position_covariance())
        pose = propagate(pose, command.v, command.omega, dt)
    src = sc.source.position(t)
    return {'final_distance_m': math.dist(pose.xy, src),
            'terminal_error_m': math.dist(est.position_xy(), src),
            'time_to_2m_s': time_to_2m, 'field': est.field_estimate(),
            'stationary_probability': est.stationary_probability(),
            'signal': est.signal_state(), 'estimator': est}


def main(argv=None) -> int:
    """Run seeds of one mismatch cell and print success and median errors."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('params')
    ap.add_argument('--seeds', type=int, default=20)
    ap.add_argument('--amplitude', type=float, default=1.0, help='truth A / model A')
    ap.add_argument('--sigma', type=float, default=1.0, help='truth sigma / model sigma')
    ap.add_argument('--background', type=float, default=0.0, help='truth b / model A')
    ap.add_argument('--strategy', default='est')
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE')
    a = ap.parse_args(argv)
    import yaml
    values = core_params.read_params_file(a.params)
    for item in a.set:
        name, _, text = item.partition('=')
        values[name] = yaml.safe_load(text)
    sc = scenario_from(core_params.resolve(values, strict=False))
    f = sc.field
    truth = replace(f, amplitude=f.amplitude * a.amplitude, sigma=f.sigma * a.sigma)
    runs = [run(sc, truth, a.background * f.amplitude, seed) for seed in range(a.seeds)]
    ok = sum(r['final_distance_m'] <= 3.0 for r in runs)
    med = statistics.median(r['terminal_error_m'] for r in runs)
    amp = statistics.median(r['field'].amplitude for r in runs)
    sig = statistics.median(r['field'].sigma for r in runs)
    bg = statistics.median(r['field'].background for r in runs)
    print(f'success {ok}/{len(runs)}  median terminal error {med:.3f} m  '
          f'median A {amp:.3g} (truth {truth.amplitude:.3g})  sigma {sig:.3g} '
          f'(truth {truth.sigma:.3g})  b {bg:.3g} (truth {a.background * f.amplitude:.3g})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
