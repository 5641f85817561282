"""
Would numba make the particle filter fast enough?  A/B of one step, in one process.

    python -m venv /tmp/nb && /tmp/nb/bin/pip install numba filterpy scipy pyyaml
    PYTHONPATH=. /tmp/nb/bin/python docs/bench/pf_numba_probe.py [REPEATS]

numba is not a dependency of the package (docs/BENCHMARKS.md part 3a says why), so this
probe runs in a venv of its own.  One ``@njit`` kernel does the particle filter's whole step
for 2,000 particles on the stationary model (random-walk draws, field, log-weights,
normalisation, effective sample size, weighted mean and covariance); it is timed against
the package's numpy filter (predict + update + the moments guidance reads), alternating
1,000 steps of each per repeat.  CPU time (``time.process_time``), so a loaded host counts
only the work.  Prints the medians and the load average.
"""

import math
import os
import statistics
import sys
import time

import numba
import numpy as np

from srcseek_ros.core.ekf import EstimatorConfig
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.field import GaussianField

PARTICLES = 2000
STEPS = 1000


@numba.njit(cache=True)
def kernel_step(x, w, rng, sd, z, ax, ay, amp, two_s2, r):  # pragma: no cover - compiled
    """Move, weigh and summarise the cloud ``x`` (2 x n) with weights ``w``, in place."""
    n = x.shape[1]
    for i in range(n):
        x[0, i] += rng.standard_normal() * sd
        x[1, i] += rng.standard_normal() * sd
    top = -1e300
    for i in range(n):
        dx = ax - x[0, i]
        dy = ay - x[1, i]
        e = z - amp * math.exp(-(dx * dx + dy * dy) / two_s2)
        lw = math.log(max(w[i], 1e-300)) - e * e / (2.0 * r)
        w[i] = lw
        top = max(top, lw)
    total = 0.0
    for i in range(n):
        w[i] = math.exp(w[i] - top)
        total += w[i]
    sq = m0 = m1 = 0.0
    for i in range(n):
        w[i] /= total
        sq += w[i] * w[i]
        m0 += w[i] * x[0, i]
        m1 += w[i] * x[1, i]
    c00 = c01 = c11 = 0.0
    for i in range(n):
        d0 = x[0, i] - m0
        d1 = x[1, i] - m1
        c00 += w[i] * d0 * d0
        c01 += w[i] * d0 * d1
        c11 += w[i] * d1 * d1
    return 1.0 / sq, m0, m1, c00, c01, c11


def main(repeats: int = 6) -> None:
    """Time both and print one line each."""
    field = GaussianField()
    pf = make_estimator(field, EstimatorConfig(filter_type='particle', pf_particles=PARTICLES))
    pf.reset()
    rng = np.random.default_rng(0)
    x = rng.normal(15.0, 5.0, (2, PARTICLES))
    w = np.full(PARTICLES, 1.0 / PARTICLES)
    sd = math.sqrt(pf.config.process_noise * 0.1)
    args = (field.amplitude, 2.0 * field.sigma ** 2, field.noise_variance)
    t0 = time.perf_counter()
    kernel_step(x, w, rng, sd, 5.0, 10.0, 10.0, *args)
    print(f'numba first call (compile or cache load): {time.perf_counter() - t0:.2f} s')
    cpu = {'numpy': [], 'numba': []}
    for _ in range(repeats):
        t0 = time.process_time()
        for k in range(STEPS):
            pf.predict(0.1)
            pf.update(5.0 + 0.01 * (k % 7), (10.0, 10.0))
            pf.position, pf.position_covariance
        cpu['numpy'].append(time.process_time() - t0)
        t0 = time.process_time()
        for k in range(STEPS):
            kernel_step(x, w, rng, sd, 5.0 + 0.01 * (k % 7), 10.0, 10.0, *args)
            if k % 50 == 0:   # a resample's flat weights, so the cloud keeps its spread
                w[:] = 1.0 / PARTICLES
        cpu['numba'].append(time.process_time() - t0)
    for name, v in cpu.items():
        print(f'{name}: {1e6 * statistics.median(v) / STEPS:.1f} us CPU per step (median of '
              f'{repeats}; min {1e6 * min(v) / STEPS:.1f})')
    print(f'numba {numba.__version__}, numpy {np.__version__}, load {os.getloadavg()}')


if __name__ == '__main__':
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 6)
