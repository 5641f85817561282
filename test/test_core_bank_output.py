"""
``estimator.bank_output_min_weight``: the bank publishes the mixture of its likely models.

Where the readings hardly tell the models apart the Markov switch keeps the losing models
near ``bank_switch_rate`` over the evidence rate, and the whole mixture carries their lag
(docs/BENCHMARKS.md part 6, Session 16).  The option leaves them out of what the bank
publishes; the weights and the IMM mixing are unchanged.
"""

from pathlib import Path

import numpy as np
import pytest
import traced_runs

from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.bank import MotionModelBank
from srcseek_ros.core.ekf import EstimatorConfig
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.params import ParamError, resolve
from srcseek_ros.core.scenario import estimator_config_from, scenario_from

FIELD = GaussianField(12.0, 14.0, 0.01)
CONFIG = Path(__file__).resolve().parents[1] / 'config'


def _bank(cut, **kw):
    cfg = EstimatorConfig(model='bank', bank_mixing='imm', initial_estimate=(20.0, 20.0),
                          initial_velocity_variance=0.01, bank_output_min_weight=cut, **kw)
    b = MotionModelBank(FIELD, cfg)
    rng = np.random.default_rng(3)
    for k in range(300):   # members apart: a source moving at 0.1 m/s, read from 4 m
        s = (23.0 + 0.01 * k, 23.0)
        xy = (s[0] + 4.0 * np.cos(0.06 * k), s[1] + 4.0 * np.sin(0.06 * k))
        if k:
            b.predict(0.1)
        b.update(FIELD.sample(xy, s, rng), xy)
    return b


def _published(b, probabilities):
    b.probabilities = np.array(probabilities)
    b._refresh()
    return b.position, b.velocity(), b.covariance


def _by_hand(b, w):
    """Return the mixture of the members by weights ``w`` (position, velocity), by hand."""
    w = np.asarray(w) / np.sum(w)
    xs = np.array([m.position for m in b.members])
    vs = np.array([m.velocity() for m in b.members])
    return w @ xs, w @ vs


@pytest.mark.parametrize('fast', [True, False])
def test_members_below_the_weight_are_left_out_of_the_published_moments(fast):
    b = _bank(0.2)
    b._plain = b._plain and fast
    assert len({tuple(m.position) for m in b.members}) == 3   # the members differ
    pos, vel, _ = _published(b, [0.1, 0.15, 0.75])   # only the constant-velocity member
    assert pos == pytest.approx(b.members[2].position, abs=1e-12)
    assert vel == pytest.approx(b.members[2].velocity(), abs=1e-12)
    pos, vel, _ = _published(b, [0.3, 0.1, 0.6])     # stationary and constant velocity
    want_pos, want_vel = _by_hand(b, [0.3, 0.0, 0.6])
    assert pos == pytest.approx(want_pos, abs=1e-12)
    assert vel == pytest.approx(want_vel, abs=1e-12)
    # the weights themselves are untouched
    assert b.model_probabilities()['random_walk'] == 0.1
    assert b.stationary_probability() == 0.3


def test_the_most_probable_model_is_always_published():
    b = _bank(0.9)
    pos, _, cov = _published(b, [0.3, 0.3, 0.4])
    assert pos == pytest.approx(b.members[2].position, abs=1e-12)
    assert cov[:2, :2] == pytest.approx(b.members[2].position_covariance, abs=1e-12)


def test_off_publishes_the_whole_mixture():
    b = _bank(0.0)
    pos, vel, _ = _published(b, [0.1, 0.15, 0.75])
    want_pos, want_vel = _by_hand(b, [0.1, 0.15, 0.75])
    assert pos == pytest.approx(want_pos, abs=1e-12)
    assert vel == pytest.approx(want_vel, abs=1e-12)
    assert b._output_weights() is b.probabilities


def test_the_weights_and_mixing_do_not_depend_on_the_option():
    a, b = _bank(0.0), _bank(0.5)
    assert np.array_equal(a.probabilities, b.probabilities)
    for x, y in zip(a.members, b.members):
        assert np.array_equal(x.state_mean(), y.state_mean())


@pytest.mark.parametrize('bad', [-0.1, 1.0, float('nan'), float('inf')])
def test_bad_values_are_refused(bad):
    with pytest.raises(ValueError, match='bank_output_min_weight'):
        EstimatorConfig(bank_output_min_weight=bad)
    if bad == bad and abs(bad) != float('inf'):
        with pytest.raises(ParamError, match='estimator.bank_output_min_weight'):
            resolve({'estimator.bank_output_min_weight': bad})


def test_the_parameter_is_declared_with_the_whole_mixture_by_default():
    assert resolve({})['estimator.bank_output_min_weight'] == 0.0
    p = resolve({'estimator.model': 'bank', 'estimator.bank_output_min_weight': 0.2})
    assert estimator_config_from(p).bank_output_min_weight == 0.2


def test_the_wide_straight_source_is_no_longer_trailed():
    """
    Straight source, sigma x 2, seed 31 (part 6): the whole mixture ends 4.0 m out.

    Its stationary and random-walk members hold 0.13 each 2 m behind the source; published
    without them (below 0.2) the estimate lags 0.4 m instead of 1.1 m and the agent ends
    within 3 m (1.9 m).
    """
    cell = next(c for c in mismatch.CELLS if c.key == 'sigma_x2')
    p = traced_runs.cell_params(CONFIG, str(CONFIG / 'unknown_field.yaml'), 'straight', cell,
                                'extended')
    p['estimator.bank_output_min_weight'] = 0.0
    before = closed_loop.run(scenario_from(p), seed=31)
    p['estimator.bank_output_min_weight'] = 0.2
    after = closed_loop.run(scenario_from(p), seed=31)
    assert before['final_distance_m'] > 3.5
    assert after['final_distance_m'] < 2.5
