"""Field model, Jacobian and Fisher information against finite differences."""

import math

import numpy as np
import pytest

from srcseek_ros.core.directions import choose_direction, d_est, d_info, joint_lambda
from srcseek_ros.core.field import GaussianField

FIELD = GaussianField(12.0, 14.0, 0.01)


def numeric_grad(f, p, eps=1e-6):
    p = np.asarray(p, dtype=float)
    g = np.zeros(2)
    for i in range(2):
        d = np.zeros(2)
        d[i] = eps
        g[i] = (f(p + d) - f(p - d)) / (2 * eps)
    return g


@pytest.mark.parametrize('x,s', [((0.0, 0.0), (23.0, 23.0)), ((5.0, -3.0), (4.0, 2.0)),
                                 ((30.0, 10.0), (15.0, 15.0)), ((1.0, 1.0), (1.5, 0.5))])
def test_jacobian_matches_finite_differences(x, s):
    analytic = FIELD.jacobian_s(x, s)[0]
    numeric = numeric_grad(lambda sv: FIELD.value(x, sv), s)
    np.testing.assert_allclose(analytic, numeric, rtol=1e-6, atol=1e-9)


def test_value_peaks_at_source():
    assert FIELD.value((3.0, 4.0), (3.0, 4.0)) == pytest.approx(12.0)
    assert FIELD.value((3.0 + 14.0, 4.0), (3.0, 4.0)) == pytest.approx(12.0 * math.exp(-0.5))


@pytest.mark.parametrize('x', [(0.0, 0.0), (10.0, 12.0), (40.0, -5.0), (22.0, 23.5)])
def test_fisher_trace_gradient_matches_finite_differences(x):
    s = (23.0, 23.0)
    analytic = FIELD.fisher_trace_gradient_x(x, s)
    numeric = numeric_grad(lambda xv: FIELD.fisher_trace(xv, s), x)
    np.testing.assert_allclose(analytic, numeric, rtol=1e-5, atol=1e-9)


def test_fisher_trace_is_trace_of_fisher():
    x, s = (2.0, 5.0), (10.0, 1.0)
    assert FIELD.fisher_trace(x, s) == pytest.approx(np.trace(FIELD.fisher(x, s)))


def test_d_info_changes_sign_at_sigma():
    s = np.array([0.0, 0.0])
    for r in (5.0, 10.0, 13.5):
        x = np.array([r, 0.0])
        assert d_info(FIELD, x, s) @ d_est(x, s) == pytest.approx(-1.0)
    for r in (14.5, 20.0, 35.0):
        x = np.array([r, 0.0])
        assert d_info(FIELD, x, s) @ d_est(x, s) == pytest.approx(1.0)
    # The gradient vanishes on the circle |x - s| = sigma, where tr J peaks.
    g = FIELD.fisher_trace_gradient_x((14.0, 0.0), s)
    assert np.linalg.norm(g) < 1e-9


@pytest.mark.parametrize('trace_p,c', [(60.0, 1.0), (0.05, 1.0), (1.0, 1.0), (3.0, 0.1)])
def test_lambda_readings(trace_p, c):
    paper = joint_lambda(trace_p, c, 'paper')
    text = joint_lambda(trace_p, c, 'text')
    assert paper == pytest.approx(trace_p / (trace_p + c))
    assert text == pytest.approx(c / (trace_p + c))
    assert paper + text == pytest.approx(1.0)
    with pytest.raises(ValueError):
        joint_lambda(trace_p, c, 'other')


def test_joint_direction_inside_sigma_depends_on_lambda_reading():
    x, s_hat = np.array([5.0, 0.0]), np.array([0.0, 0.0])
    # Small tr(P): the printed formula gives lambda ~ 0 -> d_info, pointing away.
    away = choose_direction('joint', FIELD, x, s_hat, 0.01, 1.0, 'paper').vector
    toward = choose_direction('joint', FIELD, x, s_hat, 0.01, 1.0, 'text').vector
    np.testing.assert_allclose(away, [1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(toward, [-1.0, 0.0], atol=1e-9)


def test_joint_falls_back_to_d_est_when_it_cancels():
    x, s_hat = np.array([5.0, 0.0]), np.array([0.0, 0.0])
    d = choose_direction('joint', FIELD, x, s_hat, 1.0, 1.0, 'paper')  # lambda = 1/2
    assert d.fallback
    np.testing.assert_allclose(d.vector, [-1.0, 0.0], atol=1e-9)


def test_degenerate_directions_fall_back_to_heading():
    d = choose_direction('est', FIELD, (1.0, 1.0), (1.0, 1.0), 1.0, heading=math.pi / 2)
    assert d.fallback
    np.testing.assert_allclose(d.vector, [0.0, 1.0], atol=1e-12)


@pytest.mark.parametrize('kwargs', [{'amplitude': 0.0}, {'sigma': -1.0},
                                    {'noise_variance': 0.0}, {'noise_bias': math.nan}])
def test_field_rejects_bad_parameters(kwargs):
    with pytest.raises(ValueError):
        GaussianField(**kwargs)
