"""
The particle filter's normal draws (``estimator.pf_normals``): Box-Muller against closed forms.

``box_muller`` must give standard normal pairs (moments, the distribution, the squared radius
of a pair exponential with mean 2, the pair's parts uncorrelated), equal the float64
transform of the same uniforms but for the float32 angle, and add to the cloud what it
draws; ``ziggurat`` must be numpy's draws, in the order the filter made them before.
"""

import math

import numpy as np
import pytest
from scipy import stats

from srcseek_ros.core.normals import NormalDraws, NORMALS

N = 200_000


def _draws(method: str, shape, seed: int = 5) -> np.ndarray:
    return NormalDraws(np.random.default_rng(seed), method).draw(shape)


def test_box_muller_draws_are_standard_normal():
    z = _draws('box_muller', (N,))
    # mean sd 1 / sqrt(N) = 0.0022; the sample variance's sd sqrt(2 / N) = 0.0032
    assert abs(z.mean()) < 5.0 / math.sqrt(N)
    assert abs(z.var() - 1.0) < 5.0 * math.sqrt(2.0 / N)
    assert abs(stats.skew(z)) < 5.0 * math.sqrt(6.0 / N)
    assert abs(stats.kurtosis(z)) < 5.0 * math.sqrt(24.0 / N)
    # Kolmogorov-Smirnov: the statistic's 1e-6 critical value is about 2.7 / sqrt(N)
    assert stats.kstest(z, 'norm').statistic < 2.7 / math.sqrt(N)
    # the tails: P(|z| > 3) = 0.0027, its binomial sd 1.2e-4
    tail = float(np.mean(np.abs(z) > 3.0))
    assert abs(tail - 2.0 * stats.norm.sf(3.0)) < 5.0 * math.sqrt(0.0027 / N)


def test_box_muller_pairs_are_independent_normals():
    z = _draws('box_muller', (2, N // 2))
    a, b = z
    # a pair's squared radius is chi-squared with 2 degrees: exponential of mean 2
    r2 = a * a + b * b
    assert stats.kstest(r2, 'expon', args=(0.0, 2.0)).statistic < 2.7 / math.sqrt(N // 2)
    assert abs(np.corrcoef(a, b)[0, 1]) < 5.0 / math.sqrt(N // 2)
    assert abs(np.corrcoef(a * a, b * b)[0, 1]) < 5.0 / math.sqrt(N // 2)


def test_box_muller_is_the_float64_transform_but_for_the_float32_angle():
    m = 50_000
    z = _draws('box_muller', (2, m), seed=11)
    u = np.random.default_rng(11).random((2, m))
    radius = np.sqrt(-2.0 * np.log(1.0 - u[0]))
    angle = 2.0 * math.pi * u[1]
    # float32 rounds the angle by 2.4e-7 rad at most (below 2 pi), its cosine and sine err
    # by a few float32 ulps: the pair lies within 1e-6 of the radius of the exact one
    assert np.max(np.abs(z[0] - radius * np.cos(angle)) / np.maximum(radius, 1e-300)) < 1e-6
    assert np.max(np.abs(z[1] - radius * np.sin(angle)) / np.maximum(radius, 1e-300)) < 1e-6


@pytest.mark.parametrize('shape', [(1,), (7,), (3, 5), (500, 3)])
def test_box_muller_fills_any_shape_and_consumes_whole_pairs(shape):
    rng = np.random.default_rng(2)
    z = NormalDraws(rng, 'box_muller').draw(shape)
    assert z.shape == shape and np.all(np.isfinite(z))
    size = int(np.prod(shape))
    expected = np.random.default_rng(2)
    expected.random((2, (size + 1) // 2))
    assert rng.random() == expected.random()   # two uniforms a pair, nothing else


def test_box_muller_adds_what_it_draws():
    n, scale = 2000, 0.03
    rows = np.full((2, n), 5.0)
    NormalDraws(np.random.default_rng(4), 'box_muller').add_scaled(rows, scale)
    drawn = _draws('box_muller', (2, n), seed=4) * scale
    # the scale is folded into the radius: the same numbers to rounding
    np.testing.assert_allclose(rows - 5.0, drawn, rtol=1e-9, atol=1e-15)


def test_ziggurat_is_numpys_draws_in_the_filters_order():
    n, scale = 300, 0.2
    rows = np.zeros((2, n))
    NormalDraws(np.random.default_rng(8), 'ziggurat').add_scaled(rows, scale)
    # the filter's draws of before: an (n, 2) array, scaled, its transpose added
    before = (np.random.default_rng(8).standard_normal((n, 2)) * scale).T
    assert np.array_equal(rows, before)
    assert np.array_equal(_draws('ziggurat', (4, 3), seed=1),
                          np.random.default_rng(1).standard_normal((4, 3)))


@pytest.mark.parametrize('method', NORMALS)
def test_the_draws_are_fixed_by_the_seed(method):
    a, b = (NormalDraws(np.random.default_rng(3), method) for _ in range(2))
    rows_a, rows_b = np.zeros((2, 100)), np.zeros((2, 100))
    for _ in range(3):
        a.add_scaled(rows_a, 0.1)
        b.add_scaled(rows_b, 0.1)
    assert np.array_equal(rows_a, rows_b)
    assert np.array_equal(a.draw((10, 3)), b.draw((10, 3)))


def test_an_unknown_method_is_refused_with_one_line():
    with pytest.raises(ValueError, match='pf_normals must be one of') as err:
        NormalDraws(np.random.default_rng(0), 'polar')
    assert '\n' not in str(err.value)
