"""The D-optimal direction: analytic gradient against a numeric one, and closed forms."""

import math

import numpy as np
import pytest

from srcseek_ros.core.directions import choose_direction, d_info, information_direction
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.information import (d_optimal, FieldModel, information_gain,
                                          information_gain_gradient_x, state_covariance)

FIELD = GaussianField(12.0, 14.0, 0.01)
POSITION_ONLY = FieldModel(12.0, 14.0, 0.01)
AUGMENTED = FieldModel(12.0, 14.0, 0.01, background=0.5, amplitude_sd=3.0, sigma_sd=4.0,
                       background_sd=0.3)
S_HAT = (23.0, 23.0)


def numeric_gradient(model, x, s, p, h=1e-5):
    """Central differences of the information gain in the agent position."""
    out = np.zeros(2)
    for i in range(2):
        lo, hi = list(x), list(x)
        lo[i] -= h
        hi[i] += h
        out[i] = (information_gain(model, hi, s, p) - information_gain(model, lo, s, p)) / (2 * h)
    return out


def rotated(major: float, minor: float, angle: float) -> np.ndarray:
    """Return a covariance with ``major`` variance along ``angle`` and ``minor`` across it."""
    c, s = math.cos(angle), math.sin(angle)
    r = np.array([[c, -s], [s, c]])
    return r @ np.diag([major, minor]) @ r.T


@pytest.mark.parametrize('model', [POSITION_ONLY, AUGMENTED])
@pytest.mark.parametrize('x', [(0.0, 0.0), (20.0, 25.0), (23.5, 22.0), (40.0, 10.0)])
def test_analytic_gradient_matches_a_numeric_gradient(model, x):
    rng = np.random.default_rng(7)
    a = rng.standard_normal((2, 2))
    p = state_covariance(a @ a.T + 0.5 * np.eye(2), model)
    analytic = information_gain_gradient_x(model, x, S_HAT, p)
    numeric = numeric_gradient(model, x, S_HAT, p)
    assert analytic == pytest.approx(numeric, rel=1e-5, abs=1e-10)


def test_gain_is_the_log_det_increase_of_the_information_matrix():
    """``log det(P^-1 + J) - log det P^-1 = log(1 + H P H^T / R)`` (determinant lemma)."""
    p = state_covariance(rotated(9.0, 1.0, 0.4), AUGMENTED)
    x = (18.0, 26.0)
    hv = AUGMENTED.jacobian(x, S_HAT)
    info = np.linalg.inv(p)
    j = np.outer(hv, hv) / AUGMENTED.noise_variance
    want = np.linalg.slogdet(info + j)[1] - np.linalg.slogdet(info)[1]
    assert information_gain(AUGMENTED, x, S_HAT, p) == pytest.approx(want, rel=1e-10)


@pytest.mark.parametrize('distance, outward', [(5.0, True), (13.0, True), (15.0, False),
                                               (30.0, False)])
@pytest.mark.parametrize('bearing', [0.0, 1.0, -2.5])
def test_isotropic_covariance_gives_a_radial_direction_flipping_at_sigma(distance, outward,
                                                                         bearing):
    """Isotropic P: radial, away from the estimate inside sigma, towards it outside."""
    x = (S_HAT[0] + distance * math.cos(bearing), S_HAT[1] + distance * math.sin(bearing))
    d = d_optimal(POSITION_ONLY, x, S_HAT, 4.0 * np.eye(2))
    radial = np.array([math.cos(bearing), math.sin(bearing)])
    assert d == pytest.approx(radial if outward else -radial, abs=1e-9)
    # ... which is the paper's grad tr J for this field.
    assert d == pytest.approx(d_info(FIELD, x, S_HAT), abs=1e-9)


@pytest.mark.parametrize('axis', [0.0, 0.5, 2.0])
def test_elongated_covariance_turns_the_direction_onto_its_major_axis(axis):
    """Near the estimate the direction lies along P's major axis, not along the radius."""
    p = rotated(20.0, 0.05, axis)
    # agent 2 m out, 50 deg off the major axis: the radial direction is far from the axis.
    bearing = axis + math.radians(50.0)
    x = (S_HAT[0] + 2.0 * math.cos(bearing), S_HAT[1] + 2.0 * math.sin(bearing))
    d = d_optimal(POSITION_ONLY, x, S_HAT, p)
    along = abs(d[0] * math.cos(axis) + d[1] * math.sin(axis))
    assert along > math.cos(math.radians(2.0))
    radial = np.array([math.cos(bearing), math.sin(bearing)])
    assert float(d @ radial) > 0.0   # the half of the axis on the agent's side


def test_an_estimated_spread_turns_the_direction_outward_between_sigma_and_sigma_root2():
    """
    Isotropic P, estimated sigma: still radial, but a new sign between sigma and 1.41 sigma.

    Position information peaks at r = sigma (outside it: go in); ``(dh/dsigma)^2 ~
    r^4 exp(-r^2/sigma^2)`` peaks at r = sqrt(2) sigma (inside it: go out).  At r = 16 m
    an uncertain sigma outweighs the position and the direction points away.
    """
    x = (S_HAT[0] + 16.0, S_HAT[1])
    p_pos = 4.0 * np.eye(2)
    assert d_optimal(POSITION_ONLY, x, S_HAT, p_pos) == pytest.approx([-1.0, 0.0])
    unsure = FieldModel(12.0, 14.0, 0.01, sigma_sd=5.0)
    assert d_optimal(unsure, x, S_HAT, state_covariance(p_pos, unsure)) == pytest.approx(
        [1.0, 0.0])
    sure = FieldModel(12.0, 14.0, 0.01, sigma_sd=0.5)
    assert d_optimal(sure, x, S_HAT, state_covariance(p_pos, sure)) == pytest.approx(
        [-1.0, 0.0])


def test_an_estimated_amplitude_moves_the_direction_off_the_position_only_one():
    """Anisotropic P plus estimated A and sigma: neither radial nor the position-only one."""
    x = (S_HAT[0] + 10.0, S_HAT[1] + 3.0)
    p_aniso = rotated(6.0, 1.0, 1.2)
    model = FieldModel(12.0, 14.0, 0.01, amplitude_sd=4.0, sigma_sd=5.0)
    a = d_optimal(POSITION_ONLY, x, S_HAT, p_aniso)
    b = d_optimal(model, x, S_HAT, state_covariance(p_aniso, model))
    radial = np.array([10.0, 3.0]) / math.hypot(10.0, 3.0)
    assert abs(float(a @ b)) < 1.0 - 1e-3
    assert abs(float(b @ radial)) < 1.0 - 1e-3


def test_state_covariance_is_block_diagonal_over_the_estimated_parameters():
    p = state_covariance(np.diag([2.0, 3.0]), AUGMENTED)
    assert p == pytest.approx(np.diag([2.0, 3.0, 9.0, 16.0, 0.09]))
    assert state_covariance(np.eye(2), POSITION_ONLY).shape == (2, 2)


def test_direction_vanishes_on_the_estimate_and_falls_back_to_the_heading():
    assert d_optimal(POSITION_ONLY, S_HAT, S_HAT, np.eye(2)) is None
    chosen = choose_direction('info', FIELD, S_HAT, S_HAT, 2.0, heading=0.5,
                              info_direction='d_optimal')
    assert chosen.fallback
    assert chosen.vector == pytest.approx([math.cos(0.5), math.sin(0.5)])


def test_information_direction_without_covariance_uses_an_isotropic_one():
    x = (10.0, 20.0)
    a = information_direction('d_optimal', FIELD, x, S_HAT, 8.0)
    b = d_optimal(POSITION_ONLY, x, S_HAT, 4.0 * np.eye(2))
    assert a == pytest.approx(b)
    with pytest.raises(ValueError, match='info_direction'):
        information_direction('other', FIELD, x, S_HAT, 8.0)


@pytest.mark.parametrize('kwargs', [{'amplitude': 0.0}, {'sigma': -1.0},
                                    {'noise_variance': math.nan}, {'sigma_sd': -0.1},
                                    {'background': math.inf}])
def test_field_model_rejects_nonsense(kwargs):
    base = {'amplitude': 12.0, 'sigma': 14.0, 'noise_variance': 0.01}
    base.update(kwargs)
    with pytest.raises(ValueError, match='field model'):
        FieldModel(**base)
