"""
The closed loop's per-step shortcuts (BENCHMARKS part 3a, "Session 10"): the same numbers.

Each shortcut replaces work done at every step by work done once (thresholds, flags, bound
methods, an unrolled reader); these tests hold them to the expressions they replace,
including the edge values where a naive shortcut would differ (thresholds whose square
underflows, covariances the reader must convert, a truth without a second source, the
sensor's block of normals running out).
"""

import math

import numpy as np
import pytest

from srcseek_ros.core import params as core_params
from srcseek_ros.core.ekf import EstimatorConfig
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.guidance import _OPTIONAL_INPUTS, estimator_reader
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.core.source_motion import SourceMotion
from srcseek_ros.core.world import TrueField

FIELD = GaussianField(12.0, 14.0, 0.01)


def test_the_reader_gives_every_optional_input_by_its_key():
    est = make_estimator(FIELD, EstimatorConfig(), 0)
    got = estimator_reader(est)()
    assert list(got) == ['position', 'trace_p', 'covariance'] + [k for k, _ in _OPTIONAL_INPUTS]
    for key, name in _OPTIONAL_INPUTS:
        want = getattr(est, name)()
        if isinstance(want, np.ndarray):
            assert np.array_equal(got[key], want), key
        else:
            assert got[key] == want, key


@pytest.mark.parametrize('cov', [np.eye(3) * 2.0, np.eye(2, dtype=np.float32) * 2.0,
                                 (np.eye(2) * 2.0).astype('>f8'), [[2.0, 0.0], [0.0, 2.0]]])
def test_the_reader_converts_what_is_not_a_native_2x2_float_array(cov):
    class Plain:
        position_covariance = cov

        def position_xy(self):
            return (1.0, 2.0)

        def trace_position_covariance(self):
            return 4.0

    got = estimator_reader(Plain())()['covariance']
    assert type(got) is np.ndarray and got.shape == (2, 2)
    assert got.dtype == np.float64 and got.dtype.isnative
    assert np.array_equal(got, np.eye(2) * 2.0)


def test_a_native_2x2_float_array_is_handed_on_as_is():
    est = make_estimator(FIELD, EstimatorConfig(), 0)
    cov = est.position_covariance
    assert type(cov) is np.ndarray and cov.shape == (2, 2) and cov.dtype == np.float64
    assert np.array_equal(cov, np.eye(2) * EstimatorConfig().initial_variance)


@pytest.mark.parametrize('gate, weak', [(3.0, 2.0), (1e-200, 1e-320), (0.0, 0.0)])
def test_the_screens_follow_the_configured_thresholds(gate, weak):
    """Gate ``nis > g^2`` and floor ``w sd``, on whenever g, w > 0 (even if g^2 underflows)."""
    est = make_estimator(FIELD, EstimatorConfig(gate_sigma=gate, weak_signal_sigma=weak), 0)
    rng = np.random.default_rng(3)
    sd = math.sqrt(FIELD.noise_variance)
    for _ in range(200):
        z = float(rng.uniform(-0.5, 12.0))
        value = float(rng.uniform(0.0, 12.0))
        s = float(rng.uniform(0.005, 5.0))
        rejected, skipped = est.rejected, est.skipped_weak
        innovation, nis, refusal = est._screen(z, value, s)
        assert innovation == z - (value + 0.0 + FIELD.noise_bias)
        assert nis == innovation * innovation / s
        floor = weak * sd
        is_weak = weak > 0.0 and value < floor and z - FIELD.noise_bias < floor
        is_gated = not is_weak and gate > 0.0 and nis > gate * gate
        assert (refusal is not None) == (is_weak or is_gated)
        assert est.skipped_weak - skipped == int(is_weak)
        assert est.rejected - rejected == int(is_gated)
    if gate == 1e-200:   # g^2 underflows to 0: every measurement with an innovation is gated
        assert est.rejected == 200


@pytest.mark.parametrize('second', [0.0, 3.0])
def test_the_true_field_is_the_sum_of_its_parts(second):
    truth = TrueField(12.0, 14.0, 9.0, 0.3, 0.5, second, 2.0, (1.0, -2.0))
    rng = np.random.default_rng(5)
    for _ in range(500):
        x = tuple(rng.uniform(-60.0, 60.0, 2))
        s = tuple(rng.uniform(-10.0, 10.0, 2))
        want = truth.main_value(x, s) + truth.background + truth.second_value(x, s)
        assert truth.value(x, s) == want


@pytest.mark.parametrize('motion', ['stationary', 'straight', 'circular'])
def test_the_source_position_is_its_closed_form(motion):
    """The factors derived once give the expressions computed at every call, bit for bit."""
    rng = np.random.default_rng(11)
    for _ in range(50):
        speed, heading = float(rng.uniform(0.0, 0.5)), float(rng.uniform(-4.0, 4.0))
        w = float(rng.uniform(0.005, 0.1)) * (1 if rng.random() < 0.5 else -1)
        src = SourceMotion(motion, (float(rng.uniform(-30, 30)), 23.0), speed, heading,
                           w if motion == 'circular' else 0.0)
        for t in rng.uniform(0.0, 900.0, 5):
            t = float(t)
            x0, y0 = src.start
            if motion == 'stationary':
                want = (x0, y0)
            elif motion == 'straight':
                want = (x0 + speed * math.cos(heading) * t, y0 + speed * math.sin(heading) * t)
            else:
                r, th = speed / w, heading + w * t
                want = (x0 + r * (math.sin(th) - math.sin(heading)),
                        y0 - r * (math.cos(th) - math.cos(heading)))
            assert src.position_xy(t) == want
    assert SourceMotion('straight', (1.0, 2.0), 0.0, 0.3).position_xy(50.0) == (1.0, 2.0)


def test_the_sensor_reads_its_block_of_normals_in_order():
    """The plain sensor's inlined draw: field + bias + sd u, u the block's next normal."""
    world = scenario_from(core_params.resolve(
        core_params.read_params_file('config/paper_circular.yaml'), strict=False)).truth
    a, b = world.sensor(7), world.sensor(7)
    assert a._plain
    for k in range(5000):   # past the first block of normals (NORMAL_BLOCK)
        x, s = (10.0 + 0.01 * k, 12.0), (23.0, 23.0)
        want = b._f.value(x, s) + b._e.bias + b._sd * b._unit_normal()
        assert a.measure(x, s, 0.1 * k) == want
    assert a.readings == 5000
