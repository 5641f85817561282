"""
The particle filter's standard normal draws: numpy's ziggurat, or Box-Muller from uniforms.

The particle filter draws two normals per particle each predict (4,000 at 2,000 particles),
and numpy's ``Generator.standard_normal`` (a ziggurat) costs about five uniform doubles a
draw on this host: about half the filter's step (docs/BENCHMARKS.md part 3a, session 22).

``box_muller`` makes each pair from two uniform doubles ``u``, ``v`` of the same generator:
``sqrt(-2 ln(1 - u)) (cos 2 pi v, sin 2 pi v)``, the radius in float64, the angle rounded
to float32 and its cosine and sine taken by numpy's float32 (vectorised) kernels, about
ten nanoseconds less a pair.  The pairs are exactly standard normal but for that angle:
the direction is resolved to about 1e-7 rad (float32 rounding and cosine error), nothing
beside the spread a particle filter draws them for.  ``ziggurat`` is numpy's draw, as before.
Both are fixed by the generator's seed.
"""

import math
from typing import Dict, Tuple

import numpy as np

NORMALS = ('ziggurat', 'box_muller')
_TWO_PI = 2.0 * math.pi


class NormalDraws:
    """Standard normals from ``rng`` by ``method`` (one of :data:`NORMALS`)."""

    def __init__(self, rng: np.random.Generator, method: str = 'box_muller'):
        if method not in NORMALS:
            raise ValueError(f'estimator pf_normals must be one of {NORMALS}, got {method!r}')
        self.rng = rng
        self.method = method
        # Work buffers by row length (the filter's particle count): no allocation a predict.
        self._buffers: Dict[int, Tuple[np.ndarray, ...]] = {}

    def draw(self, shape) -> np.ndarray:
        """Return a fresh array of standard normals of ``shape``."""
        if self.method == 'ziggurat':
            return self.rng.standard_normal(shape)
        size = int(np.prod(shape))
        half = (size + 1) // 2
        u = self.rng.random((2, half))
        radius, cos, sin = self._pairs(u, -2.0, np.empty(half, np.float32),
                                       np.empty(half, np.float32))
        out = np.empty(2 * half)
        np.multiply(radius, cos, out=out[:half])
        np.multiply(radius, sin, out=out[half:])
        return out[:size].reshape(shape)

    def add_scaled(self, rows: np.ndarray, scale: float) -> None:
        """
        Add ``scale`` times standard normals to both rows of ``rows`` (2 x n), in place.

        The particle filter's random-walk noise, once a predict: ``ziggurat`` draws an
        ``(n, 2)`` array and adds its transpose (the draws of before, in their order);
        ``box_muller`` adds a pair's cosine to row 0 and its sine to row 1.
        """
        n = rows.shape[1]
        if self.method == 'ziggurat':
            noise, = self._buffer(n)
            self.rng.standard_normal(out=noise)
            noise *= scale
            rows += noise.T
            return
        u, angle, cos, term = self._buffer(n)
        self.rng.random(out=u)
        radius, cos, sin = self._pairs(u, -2.0 * scale * scale, angle, cos)
        rows[0] += np.multiply(radius, cos, out=term)
        rows[1] += np.multiply(radius, sin, out=term)

    def _buffer(self, n: int) -> Tuple[np.ndarray, ...]:
        """Return the method's work buffers for rows of ``n`` (ziggurat: the draw; else four)."""
        buf = self._buffers.get(n)
        if buf is None:
            buf = self._buffers[n] = ((np.empty((n, 2)),) if self.method == 'ziggurat' else
                                      (np.empty((2, n)), np.empty(n, np.float32),
                                       np.empty(n, np.float32), np.empty(n)))
        return buf

    @staticmethod
    def _pairs(u: np.ndarray, factor: float, angle: np.ndarray, cos: np.ndarray):
        """
        Box-Muller in place in ``u`` (2 x m uniforms in [0, 1)), ``angle`` and ``cos`` (float32).

        Return the radius ``sqrt(factor ln(1 - u[0]))`` (``factor`` = -2 scale^2) and the
        angle's cosine and sine: ``1 - u`` lies in (0, 1], so the logarithm is finite.
        """
        radius = np.subtract(1.0, u[0], out=u[0])
        np.log(radius, out=radius)
        radius *= factor
        np.sqrt(radius, out=radius)
        np.multiply(u[1], _TWO_PI, out=angle, casting='same_kind')
        np.cos(angle, out=cos)
        sin = np.sin(angle, out=angle)
        return radius, cos, sin
