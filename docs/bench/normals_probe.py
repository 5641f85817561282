"""
Session 22: the cost of 4,000 standard normals (one particle-filter predict), by method.

Times, in one process and alternated, numpy's ziggurat (float64 and float32 draws), uniform
doubles alone, Box-Muller with float64 sine and cosine, Marsaglia's polar method with its
accepted pairs compacted, numpy's float32 sine alone, and the package's
``NormalDraws.add_scaled`` with either method; prints the best of REPEATS x 1,000 calls, in
microseconds, per repeat round.

    PYTHONPATH=. python docs/bench/normals_probe.py [ROUNDS]
"""

import math
import sys
import timeit

import numpy as np

from srcseek_ros.core.normals import NormalDraws

N = 2000   # particles: 4,000 normals
REPEATS = 9


def _methods() -> dict:
    g = np.random.default_rng(0)
    out2 = np.empty((N, 2))
    out32 = np.empty((N, 2), np.float32)
    u = np.empty((2, N))
    r = np.empty(N)
    pair = np.empty((2, N))
    m = int(N / (math.pi / 4) * 1.06) + 32   # polar: candidate pairs for N accepted
    pu, ps, pt = np.empty((2, m)), np.empty(m), np.empty(m)
    angle32 = (g.random(N) * 2.0 * math.pi).astype(np.float32)
    sin32 = np.empty(N, np.float32)
    rows = np.zeros((2, N))
    zig, bm = (NormalDraws(np.random.default_rng(1), k) for k in ('ziggurat', 'box_muller'))

    def box_muller_f64():
        g.random(out=u)
        np.subtract(1.0, u[0], out=r)
        np.log(r, out=r)
        np.multiply(r, -2.0, out=r)
        np.sqrt(r, out=r)
        np.multiply(u[1], 2.0 * math.pi, out=u[1])
        np.cos(u[1], out=pair[0])
        np.sin(u[1], out=pair[1])
        np.multiply(pair, r, out=pair)

    def polar():
        g.random(out=pu)
        np.multiply(pu, 2.0, out=pu)
        np.subtract(pu, 1.0, out=pu)
        s = np.multiply(pu[0], pu[0], out=ps)
        s += np.multiply(pu[1], pu[1], out=pt)
        idx = np.flatnonzero(s < 1.0)[:N]
        v = np.take(pu, idx, axis=1)
        ss = np.take(s, idx)
        f = np.log(ss)
        f *= -2.0
        f /= ss
        np.sqrt(f, out=f)
        v *= f

    return {'ziggurat float64': lambda: g.standard_normal(out=out2),
            'ziggurat float32': lambda: g.standard_normal(out=out32, dtype=np.float32),
            'uniform doubles alone': lambda: g.random(out=u),
            'box-muller float64 sin/cos': box_muller_f64,
            'polar, compacted': polar,
            'float32 sin alone (2,000)': lambda: np.sin(angle32, out=sin32),
            'NormalDraws ziggurat add_scaled': lambda: zig.add_scaled(rows, 0.03),
            'NormalDraws box_muller add_scaled': lambda: bm.add_scaled(rows, 0.03)}


def main(rounds: int = 3) -> None:
    """Print one line per round: every method's best time (us)."""
    methods = _methods()
    for k in range(rounds):
        times = {name: min(timeit.repeat(fn, number=1000, repeat=REPEATS)) / 1000 * 1e6
                 for name, fn in methods.items()}
        print(f'round {k}: ' + ', '.join(f'{n} {t:.1f}' for n, t in times.items()), flush=True)


if __name__ == '__main__':
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
