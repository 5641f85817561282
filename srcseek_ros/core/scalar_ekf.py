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
block (``x += dt v``; a turning member's coordinated turn of known rate), and ``Q`` is the
estimator's (block) diagonal; both enter through those shapes, not as matrices.

Equal to filterpy's result to rounding: test/test_core_fastpath.py compares the two
backends through the estimator's public API on random seeded inputs (1e-9 relative).
"""

from typing import List, Optional, Sequence

from srcseek_ros.core.coordinated_turn import turned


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
        # G = F P: rows 0 and 1 take dt times rows 2 and 3, the others are P's.
        g0 = [a + dt * b for a, b in zip(p[0], p[2])]
        g1 = [a + dt * b for a, b in zip(p[1], p[3])]
        # P = G F^T: columns 0 and 1 take dt times columns 2 and 3 (upper triangle, mirrored).
        row0 = [g0[0] + dt * g0[2], g0[1] + dt * g0[3]] + g0[2:]
        out = [row0, [row0[1], g1[1] + dt * g1[3]] + g1[2:]]
        for i in range(2, self.n):
            out.append([row[i] for row in out] + p[i][i:])
        self.p = self._white_acceleration(out, q11, q12, q22, q_rest)

    @staticmethod
    def _white_acceleration(out: list, q11: float, q12: float, q22: float,
                            q_rest: Sequence[float]) -> list:
        """Add ``Q`` (the white-acceleration blocks and ``q_rest``'s diagonal) to ``out``."""
        out[0][0] += q11
        out[1][1] += q11
        out[2][2] += q22
        out[3][3] += q22
        for i, j in ((0, 2), (1, 3)):
            out[i][j] += q12
            out[j][i] = out[i][j]
        for k, qk in enumerate(q_rest):
            out[4 + k][4 + k] += qk
        return out

    def predict_turn(self, turn: Sequence[float], q11: float, q12: float, q22: float,
                     q_rest: Sequence[float]) -> None:
        """
        Predict a coordinated turn of known rate: ``P = F P F^T + Q``, ``x = F x``.

        :meth:`predict_constant_velocity` with ``F``'s motion block ``[[1, 0, a, -b],
        [0, 1, b, a], [0, 0, c, -s], [0, 0, s, c]]``; ``turn`` is ``(a, b, c, s)`` of
        :func:`srcseek_ros.core.coordinated_turn.turn_coefficients`.
        """
        a, b, c, s = turn
        x = self.x
        dx, dy, x[2], x[3] = turned(x[2], x[3], turn)
        x[0] += dx
        x[1] += dy
        p = self.p
        # G = F P, rows 0-3 (they combine rows 0-3; the others are P's)
        p0, p1, p2, p3 = p[0], p[1], p[2], p[3]
        g = [[e + a * f - b * h for e, f, h in zip(p0, p2, p3)],
             [e + b * f + a * h for e, f, h in zip(p1, p2, p3)],
             [c * f - s * h for f, h in zip(p2, p3)],
             [s * f + c * h for f, h in zip(p2, p3)]]
        # P = G F^T: columns 0-3 likewise; the upper triangle, mirrored
        out = []
        for i, gi in enumerate(g):
            g0, g1, g2, g3 = gi[0], gi[1], gi[2], gi[3]
            row = [g0 + a * g2 - b * g3, g1 + b * g2 + a * g3,
                   c * g2 - s * g3, s * g2 + c * g3] + gi[4:]
            out.append([r[i] for r in out] + row[i:])
        for i in range(4, self.n):   # the parameters' rows: columns 0-3 are mirrored
            out.append([r[i] for r in out] + p[i][i:])
        self.p = self._white_acceleration(out, q11, q12, q22, q_rest)

    def project(self, h: Sequence[float], r: float) -> tuple:
        """
        Return ``(u, S)``: ``u = P H^T`` (a list) and ``S = H u + R``, for :meth:`update`.

        What :meth:`update` and :meth:`gain` compute first: a caller that needs ``S`` before
        it updates computes them once.
        """
        hz = [(j, hj) for j, hj in enumerate(h) if hj != 0.0]
        u = []
        for row in self.p:
            acc = 0.0
            for j, hj in hz:
                acc += row[j] * hj
            u.append(acc)
        s = 0.0
        for j, hj in hz:
            s += hj * u[j]
        return u, s + r

    def gain(self, h: Sequence[float], r: float) -> tuple:
        """Return ``(K, S)``: the gain ``P H^T / S`` (a list) and ``S = H P H^T + R``."""
        u, s = self.project(h, r)
        return [ui / s for ui in u], s

    def update(self, h: Sequence[float], y: float, r: float,
               projected: Optional[tuple] = None) -> None:
        """
        Fuse innovation ``y`` of a measurement with row ``h`` and variance ``r``.

        ``projected``: :meth:`project` of this ``h``, ``r`` and the current ``P``, if the
        caller has it (n > 2; the same numbers this computes otherwise).
        """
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
        u, s = self.project(h, r) if projected is None else projected
        si = 1.0 / s
        k = [ui * si for ui in u]
        self.x = [xi + ki * y for xi, ki in zip(self.x, k)]
        # the upper triangle (i <= j), mirrored: out[i][j] = out[j][i]
        out = []
        for i, (pi, ki, ui) in enumerate(zip(p, k, u)):
            ski = s * ki   # s * ki * kj = (s * ki) * kj
            out.append([row[i] for row in out]
                       + [a - ki * b - ui * c + ski * c
                          for a, b, c in zip(pi[i:], u[i:], k[i:])])
        self.p = out
