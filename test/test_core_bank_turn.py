"""
The motion bank's turning members (``estimator.bank_turn_rate``): coordinated turns of known rate.

A turning member is a constant-velocity filter whose velocity turns at +omega or -omega.
Checked here: the turn against its closed form in every filter and backend, the fast
arithmetic against filterpy's on random inputs, the bank's layout and options with the
turning members, and which of them a circling source picks.
"""

from dataclasses import replace
import math

import numpy as np
import pytest

from srcseek_ros.core.bank import MotionModelBank
from srcseek_ros.core.coordinated_turn import turn_coefficients
from srcseek_ros.core.ekf import EstimatorConfig, SourceEstimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.params import ParamError, resolve
from srcseek_ros.core.particle import ParticleSourceEstimator
from srcseek_ros.core.scenario import estimator_config_from

FIELD = GaussianField(12.0, 14.0, 0.01)
REL = 1e-9
CV = EstimatorConfig(model='constant_velocity', process_noise=0.0, initial_estimate=(3.0, -2.0))


def _close(a, b, what):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = max(float(np.max(np.abs(b))), 1e-300)
    err = float(np.max(np.abs(a - b)))
    assert err <= REL * scale, f'{what}: differs by {err:.3g} (scale {scale:.3g})'


def test_turn_coefficients_are_the_closed_form():
    assert turn_coefficients(0.0, 0.1) == (0.1, 0.0, 1.0, 0.0)
    a, b, c, s = turn_coefficients(0.5, 2.0)
    assert (c, s) == (math.cos(1.0), math.sin(1.0))
    assert a == pytest.approx(math.sin(1.0) / 0.5)
    assert b == pytest.approx((1 - math.cos(1.0)) / 0.5)
    # a slow turn is nearly a straight line
    a, b, c, s = turn_coefficients(1e-6, 0.1)
    assert a == pytest.approx(0.1, rel=1e-12) and abs(b) < 1e-8 and abs(s) < 1e-6


def _circle(omega: float, steps: int, dt: float) -> tuple:
    """Return the closed form: from (3, -2) at (0.1, 0) m/s turning at omega, ``steps`` on."""
    t = steps * dt
    x = 3.0 + 0.1 * math.sin(omega * t) / omega
    y = -2.0 + 0.1 * (1.0 - math.cos(omega * t)) / omega
    return (x, y), (0.1 * math.cos(omega * t), 0.1 * math.sin(omega * t))


def _start(est) -> None:
    mean = est.state_mean()
    mean[2:4] = (0.1, 0.0)
    if isinstance(est, ParticleSourceEstimator):
        est._x[2] = 0.1
        est._x[3] = 0.0
        est._x[0] = 3.0
        est._x[1] = -2.0
        est._changed()
    else:
        est.set_state(mean, est.covariance)


@pytest.mark.parametrize('omega', [0.01, -0.05, 0.6])
@pytest.mark.parametrize('kind', ['fast', 'filterpy', 'unscented', 'particle'])
def test_a_turning_member_predicts_the_circle(kind, omega):
    if kind == 'particle':
        est = ParticleSourceEstimator(FIELD, replace(CV, filter_type='particle',
                                                     pf_particles=20), seed=0, turn_rate=omega)
    else:
        cfg = replace(CV, filter_type='unscented') if kind == 'unscented' \
            else replace(CV, backend=kind)
        est = SourceEstimator(FIELD, cfg, turn_rate=omega)
    _start(est)
    for _ in range(250):
        est.predict(0.1)
    (x, y), (vx, vy) = _circle(omega, 250, 0.1)
    np.testing.assert_allclose(est.position_xy(), (x, y), rtol=0, atol=1e-9)
    np.testing.assert_allclose(est.velocity(), (vx, vy), rtol=0, atol=1e-12)


def test_a_turning_member_needs_the_constant_velocity_model():
    with pytest.raises(ValueError, match='turn_rate needs the constant_velocity model'):
        SourceEstimator(FIELD, EstimatorConfig(), turn_rate=0.1)
    for bad in (math.nan, math.inf, 1.5, -2.0):
        with pytest.raises(ValueError, match='turn_rate must be finite and within'):
            SourceEstimator(FIELD, CV, turn_rate=bad)


@pytest.mark.parametrize('seed', range(8))
def test_the_fast_turn_equals_filterpy_on_random_inputs(seed):
    """Each predict and update of a turning member: fast = filterpy's EKF, from the same state."""
    rng = np.random.default_rng(seed)
    omega = float(rng.uniform(-1.0, 1.0))
    cfg = replace(CV, process_noise=float(rng.choice([0.0, 1e-5, 1e-2])),
                  initial_variance=float(rng.uniform(1.0, 60.0)))
    fast = SourceEstimator(FIELD, replace(cfg, backend='fast'), turn_rate=omega)
    slow = SourceEstimator(FIELD, replace(cfg, backend='filterpy'), turn_rate=omega)
    # a random state with correlated velocity and position
    mean = np.concatenate([rng.uniform(-10.0, 30.0, 2), rng.uniform(-0.3, 0.3, 2)])
    root = rng.standard_normal((4, 4))
    cov = root @ root.T + np.eye(4)
    fast.set_state(mean, cov)
    slow.set_state(mean, cov)
    for _ in range(60):
        dt = float(rng.choice([0.1, 0.1, 0.35, 1.0]))
        fast.predict(dt)
        slow.predict(dt)
        _close(fast.state_mean(), slow.state_mean(), 'mean after predict')
        _close(fast.covariance, slow.covariance, 'covariance after predict')
        assert np.array_equal(fast.covariance, fast.covariance.T)
        xy = tuple(rng.uniform(-10.0, 40.0, 2))
        z = FIELD.measure(xy, (10.0, 10.0), float(rng.standard_normal()))
        a, b = fast.update(z, xy), slow.update(z, xy)
        assert a.accepted == b.accepted
        _close(fast.state_mean(), slow.state_mean(), 'mean after update')
        _close(fast.covariance, slow.covariance, 'covariance after update')
        fast.set_state(slow.state_mean(), slow.covariance)


def test_bank_turn_rate_adds_the_two_turning_members():
    cfg = EstimatorConfig(model='bank', bank_mixing='imm', bank_turn_rate=0.02)
    b = MotionModelBank(FIELD, cfg)
    assert b.names == ('stationary', 'random_walk', 'constant_velocity', 'turn_left',
                       'turn_right')
    assert [m.turn_rate for m in b.members] == [0.0, 0.0, 0.0, 0.02, -0.02]
    assert all(m.config.process_noise == cfg.bank_cv_noise for m in b.members[2:])
    assert list(b.model_probabilities()) == list(b.names)
    assert MotionModelBank(FIELD, replace(cfg, bank_turn_rate=0.0)).names == \
        ('stationary', 'random_walk', 'constant_velocity')
    six = MotionModelBank(FIELD, replace(cfg, bank_manoeuvre_noise=1e-3))
    assert six.names == ('stationary', 'random_walk', 'constant_velocity', 'manoeuvre',
                         'turn_left', 'turn_right')
    assert [m.turn_rate for m in six.members] == [0.0, 0.0, 0.0, 0.0, 0.02, -0.02]
    assert six.members[3].config.process_noise == 1e-3


@pytest.mark.parametrize('plain', [True, False])
def test_the_manoeuvre_cap_and_its_switch_rate_stay_on_the_manoeuvre_member(plain):
    cfg = EstimatorConfig(model='bank', bank_mixing='imm', bank_turn_rate=0.02,
                          bank_manoeuvre_noise=1e-3, bank_manoeuvre_cap=0.3,
                          bank_manoeuvre_switch_rate=0.5)
    b = MotionModelBank(FIELD, cfg)
    b._plain = plain and b._plain
    b.probabilities = np.array([0.05, 0.05, 0.05, 0.7, 0.1, 0.05])
    capped = b._floored_list(b.probabilities.tolist()) if plain \
        else b._floored(b.probabilities).tolist()
    assert capped[3] == 0.3
    assert sum(capped) == pytest.approx(1.0)
    # the others keep their proportions
    np.testing.assert_allclose(np.array(capped)[[0, 1, 2, 4, 5]] / capped[0], [1, 1, 1, 2, 1])
    t = b._transition(1.0)
    assert t[3, 3] == pytest.approx(0.5) and t[0, 0] == pytest.approx(0.99)
    assert t[4, 4] == pytest.approx(0.99) and t.sum(axis=1) == pytest.approx(np.ones(6))


def _follow_the_circle(cfg: EstimatorConfig) -> tuple:
    """
    Track a source on the paper's circle (0.1 m/s, 0.01 rad/s counter-clockwise) for 300 s.

    The agent circles the source at 3 m.  Return the bank, its turn_left weight and its
    position error at each step.
    """
    b = MotionModelBank(FIELD, cfg)
    for m in b.members[2:]:   # every moving member starts on the source's velocity
        mean = m.state_mean()
        mean[2:4] = (0.0, 0.1)
        m.set_state(mean, m.covariance)
    rng = np.random.default_rng(3)
    left, errors = [], []
    for k in range(1, 3001):
        t = 0.1 * k
        source = (10.0 * math.cos(0.01 * t), 10.0 * math.sin(0.01 * t))
        agent = (source[0] + 3.0 * math.cos(0.6 * t), source[1] + 3.0 * math.sin(0.6 * t))
        b.predict(0.1)
        b.update(FIELD.measure(agent, source, float(rng.standard_normal())), agent)
        left.append(b.model_probabilities().get('turn_left', 0.0))
        errors.append(math.dist(b.position_xy(), source))
    return b, left, errors


CIRCLE = EstimatorConfig(model='bank', bank_mixing='imm', bank_turn_rate=0.01,
                         bank_cv_noise=1e-5, initial_estimate=(10.0, 0.0), initial_variance=1.0,
                         initial_velocity_variance=1e-4, process_noise=1e-5)


@pytest.mark.parametrize('kind', [{}, {'backend': 'filterpy'}, {'filter_type': 'unscented'}])
def test_a_counter_clockwise_source_is_the_left_turn(kind):
    b, left, errors = _follow_the_circle(replace(CIRCLE, **kind))
    probs = b.model_probabilities()
    assert probs['turn_left'] > probs['turn_right'] and probs['turn_left'] > 0.3, probs
    assert np.mean(left[1500:]) > 0.3
    assert errors[-1] < 1.0, errors[-1]


def test_the_turning_members_follow_the_circle_closer():
    """Over the second half the estimate is nearer the circling source than without them."""
    _, _, turning = _follow_the_circle(CIRCLE)
    _, _, straight = _follow_the_circle(replace(CIRCLE, bank_turn_rate=0.0))
    assert np.mean(turning[1500:]) < 0.9 * np.mean(straight[1500:])


@pytest.mark.parametrize('over, message', [
    ({'bank_turn_rate': -0.1}, 'bank_turn_rate must be finite and >= 0'),
    ({'bank_turn_rate': math.nan}, 'bank_turn_rate must be finite'),
    ({'bank_turn_rate': 1.5}, r'bank_turn_rate must be in \[0, 1.0\]'),
    ({'bank_turn_rate': 0.1, 'bank_floor': 0.21}, r'bank_floor must be in \[0, 1/5\)'),
    ({'bank_turn_rate': 0.1, 'bank_manoeuvre_noise': 1e-3, 'bank_floor': 0.17},
     r'bank_floor must be in \[0, 1/6\)'),
])
def test_bad_turn_rates_are_refused(over, message):
    with pytest.raises(ValueError, match=message):
        EstimatorConfig(model='bank', **over)


def test_the_parameter_reaches_the_bank():
    assert resolve({})['estimator.bank_turn_rate'] == 0.0
    p = resolve({'estimator.model': 'bank', 'estimator.bank_turn_rate': 0.01})
    assert estimator_config_from(p).bank_turn_rate == 0.01
    for bad in (-0.01, 2.0):
        with pytest.raises(ParamError, match='estimator.bank_turn_rate'):
            resolve({'estimator.bank_turn_rate': bad})
