"""Property-based tests: whatever finite input arrives, the core stays well-behaved."""

import math

from hypothesis import given, settings, strategies as st
import numpy as np

from srcseek_ros.core.ekf import EstimatorConfig, SourceEstimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.guidance import GuidanceConfig, LoopSwitchingGuidance
from srcseek_ros.core.unicycle import Pose2D, propagate

FIELD = GaussianField(12.0, 14.0, 0.01)
coord = st.floats(-1e4, 1e4, allow_nan=False)
reading = st.floats(-1e6, 1e6, allow_nan=False)
step = st.tuples(reading, coord, coord, st.floats(1e-3, 10.0))


@settings(max_examples=60, deadline=None)
@given(st.lists(step, min_size=1, max_size=60),
       st.sampled_from(['random_walk', 'constant_velocity']),
       st.floats(0.0, 10.0), st.floats(0.0, 10.0))
def test_ekf_covariance_stays_finite_symmetric_positive_definite(steps, model, gate, weak):
    ekf = SourceEstimator(FIELD, EstimatorConfig(model=model, gate_sigma=gate,
                                                 weak_signal_sigma=weak))
    for z, x, y, dt in steps:
        ekf.predict(dt)
        ekf.update(z, (x, y))
        p = ekf.covariance
        assert np.all(np.isfinite(p)) and np.all(np.isfinite(ekf.position))
        assert np.array_equal(p, p.T)
        assert np.all(np.linalg.eigvalsh(p) > 0.0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(coord, coord, reading, st.floats(0.0, 1e6)), min_size=1,
                max_size=150),
       st.sampled_from(['est', 'info', 'joint']), st.sampled_from(['literal', 'zigzag']),
       st.sampled_from(['paper', 'text']), st.floats(0.01, 5.0), st.floats(0.01, 5.0))
def test_guidance_command_stays_within_limits(inputs, strategy, switching, mode, u, w):
    cfg = GuidanceConfig(strategy=strategy, switching=switching, lambda_mode=mode, speed=u,
                         turn_rate=w, stop_rule='never')
    g = LoopSwitchingGuidance(FIELD, cfg)
    pose = Pose2D(0.0, 0.0, 0.0)
    for k, (ex, ey, z, trace_p) in enumerate(inputs):
        g.set_estimate((ex, ey), trace_p)
        g.observe(z)
        command = g.step(k * 0.1, pose, 0.1)
        assert math.isfinite(command.v) and math.isfinite(command.omega)
        assert 0.0 <= command.v <= u + 1e-12
        assert abs(command.omega) <= w + 1e-12
        pose = propagate(pose, command.v, command.omega, 0.1)
