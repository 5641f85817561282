"""
The EKF's predict and update for one scalar measurement, in plain floats.

``estimator.backend: fast``.  The same algorithm as ``filterpy.kalman.ExtendedKalmanFilter``
as :class:`~srcseek_ros.core.ekf.SourceEstimator` drives it: predict ``x = F x``,
``P = F P F^T + Q``; update ``S = H P H^T + R``, ``K = P H^T S^-1``, ``x = x + K y`` and
the Joseph form ``P = (I - K H) P (I - K H)^T + K R K^T``.  With one scalar measurement
``H`` is a row, so with ``u = P H^T`` the Joseph form expands exactly, for any gain, to
``P - K u^T - u K^T + (H u + R) K K^T``: O(n^2) float operations where filterpy's n x n
numpy products (n = 2 .. 7 here) cost far more in call overhead than in arithmetic.  The
covariance is computed on its upper triangle and mirrored, so it is symmetric by
construction (no re-symmetrising).  ``F`` is the identity except the constant-velocity
block (``x += dt v``), and ``Q`` is the estimator's (block) diagonal; both enter through
those shapes, not as matrices.

Equal to filterpy's result to rounding: test/test_core_fastpath.py compares the two
backends through the estimator's public API on random seeded inputs (1e-9 relative).
"""

from typing import List, Sequence


class ScalarEKF:
    """State ``x`` (list of n floats) and covariance ``p`` (n x n nested lists, symmetric)."""

    def __init__(self, n: int):
        self.n = n
        self.x: List[float] = [0.0] * n
        self.p: List[List[float]] = [[0.0] * n for _ in range(n)]

    def assign(self, x: Sequence[float], p) -> None:
        """Adopt mean ``x`` and covariance ``p`` (any nested sequence, e.g. a numpy array)."""
        n = self.n
        self.x = [float(v) for v in x]
        self.p = [[float(p[i][j]) for j in range(n)] for i in range(n)]

    def add_diagonal(self, q: Sequence[float]) -> None:
        """``P += diag(q)``: the predict of a random walk (``F = I``, ``Q`` diagonal)."""
        p = self.p
        for i, qi in enumerate(q):
            p[i][i] += qi

    def predict_constant_velocity(self, dt: float, q11: float, q12: float, q22: float,
                                  q_rest: Sequence[float]) -> None:
        """
        Constant velocity over ``dt``: ``x, y += dt vx, dt vy``; ``P = F P F^T + Q``.

        ``Q`` is the white-acceleration block (``q11`` position, ``q12`` cross, ``q22``
        velocity, per axis) and ``q_rest`` the diagonal of the states after the four.
        """
        x = self.x
        x[0] += dt * x[2]
        x[1] += dt * x[3]
        p = self.p
        n = self.n
        # G = F P: rows 0 and 1 take dt times rows 2 and 3.
        g0 = [p[0][j] + dt * p[2][j] for j in range(n)]
        g1 = [p[1][j] + dt * p[3][j] for j in range(n)]
        g = [g0, g1] + [list(row) for row in p[2:]]
        # P = G F^T: columns 0 and 1 take dt times columns 2 and 3 (upper triangle, mirrored).
        out = [[0.0] * n for _ in range(n)]
        for i in range(n):
            gi = g[i]
            for j in range(i, n):
                if j == 0:
                    v = gi[0] + dt * gi[2]
                elif j == 1:
                    v = gi[1] + dt * gi[3]
                else:
                    v = gi[j]
                out[i][j] = out[j][i] = v
        out[0][0] += q11
        out[1][1] += q11
        out[2][2] += q22
        out[3][3] += q22
        for i, j in ((0, 2), (1, 3)):
            out[i][j] += q12
            out[j][i] = out[i][j]
        for k, qk in enumerate(q_rest):
            out[4 + k][4 + k] += qk
        self.p = out

    def innovation_variance(self, h: Sequence[float], r: float) -> float:
        """``H P H^T + R`` for the row ``h``."""
        p = self.p
        n = self.n
        total = 0.0
        for i in range(n):
            hi = h[i]
            if hi != 0.0:
                row = p[i]
                total += hi * sum(row[j] * h[j] for j in range(n))
        return total + r

    def gain(self, h: Sequence[float], r: float) -> tuple:
        """Return ``(K, S)``: the gain ``P H^T / S`` (a list) and ``S = H P H^T + R``."""
        p = self.p
        n = self.n
        nz = [j for j in range(n) if h[j] != 0.0]
        u = [sum(p[i][j] * h[j] for j in nz) for i in range(n)]
        s = sum(h[j] * u[j] for j in nz) + r
        return [ui / s for ui in u], s

    def update(self, h: Sequence[float], y: float, r: float) -> None:
        """Fuse innovation ``y`` of a measurement with row ``h`` and variance ``r``."""
        n = self.n
        p = self.p
        if n == 2:
            h0, h1 = h[0], h[1]
            u0 = p[0][0] * h0 + p[0][1] * h1
            u1 = p[1][0] * h0 + p[1][1] * h1
            s = h0 * u0 + h1 * u1 + r
            si = 1.0 / s
            k0 = u0 * si
            k1 = u1 * si
            self.x = [self.x[0] + k0 * y, self.x[1] + k1 * y]
            p00 = p[0][0] - 2.0 * k0 * u0 + s * k0 * k0
            p01 = p[0][1] - k0 * u1 - u0 * k1 + s * k0 * k1
            p11 = p[1][1] - 2.0 * k1 * u1 + s * k1 * k1
            self.p = [[p00, p01], [p01, p11]]
            return
        nz = [j for j in range(n) if h[j] != 0.0]
        u = [sum(p[i][j] * h[j] for j in nz) for i in range(n)]
        s = sum(h[j] * u[j] for j in nz) + r
        si = 1.0 / s
        k = [ui * si for ui in u]
        self.x = [xi + ki * y for xi, ki in zip(self.x, k)]
        out = [[0.0] * n for _ in range(n)]
        for i in range(n):
            ki = k[i]
            ui = u[i]
            pi = p[i]
            for j in range(i, n):
                kj = k[j]
                out[i][j] = out[j][i] = pi[j] - ki * u[j] - ui * kj + s * ki * kj
        self.p = out
