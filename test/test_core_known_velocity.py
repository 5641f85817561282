"""The random walk's known drift (``estimator.known_velocity``): the paper's known ``f``."""

from dataclasses import replace
import math
import statistics

import numpy as np
import pytest

from srcseek_ros.batch import load_scenario_params
from srcseek_ros.core import closed_loop
from srcseek_ros.core.ekf import EstimatorConfig
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.metrics import SUCCESS_DISTANCE_M
from srcseek_ros.core.params import ParamError
from srcseek_ros.core.scenario import scenario_from

FIELD = GaussianField(12.0, 14.0, 0.01)
DRIFT = (0.1, -0.05)
FILTERS = [('extended', 'fast'), ('extended', 'filterpy'), ('unscented', 'fast'),
           ('particle', 'fast')]


def _pair(kind, backend):
    base = EstimatorConfig(filter_type=kind, backend=backend, pf_particles=500)
    return (make_estimator(FIELD, base, 3),
            make_estimator(FIELD, replace(base, known_velocity=DRIFT), 3))


@pytest.mark.parametrize('kind,backend', FILTERS)
def test_the_prediction_moves_the_estimate_by_the_known_velocity(kind, backend):
    """The estimate moves to s + v dt; the covariance (or the spread) as without the drift."""
    still, drifting = _pair(kind, backend)
    dts = [0.1] * 20 + [0.35, 1.0]
    for dt in dts:
        still.predict(dt)
        drifting.predict(dt)
    moved = np.array(drifting.position) - np.array(still.position)
    assert moved == pytest.approx(np.array(DRIFT) * sum(dts), abs=1e-9)
    assert np.allclose(drifting.position_covariance, still.position_covariance, atol=1e-9)
    assert np.array_equal(drifting.velocity(), np.array(DRIFT))
    assert np.array_equal(still.velocity(), np.zeros(2))


@pytest.mark.parametrize('kind,backend', FILTERS)
def test_the_update_sees_the_moved_prediction(kind, backend):
    """A filter with the drift follows a source moving at it closer than one without."""
    errors = []
    for est in _pair(kind, backend):
        rng = np.random.default_rng(0)
        source = np.array([15.0, 15.0])     # the prior's mean
        for k in range(600):
            est.predict(0.1)
            source = source + 0.1 * np.array(DRIFT)
            agent = source + 6.0 * np.array([math.cos(0.06 * k), math.sin(0.06 * k)])
            est.update(FIELD.measure(tuple(agent), tuple(source),
                                     float(rng.standard_normal())), tuple(agent))
        errors.append(math.dist(est.position, source))
    lagging, following = errors    # 60 s at 0.11 m/s: about 0.39 m against 0.17 m
    assert following < 0.25 < 0.3 < lagging


@pytest.mark.parametrize('model', ['constant_velocity', 'bank'])
def test_a_model_that_estimates_its_motion_refuses_a_known_velocity(model):
    with pytest.raises(ValueError, match='known_velocity'):
        EstimatorConfig(model=model, known_velocity=(0.1, 0.0))
    EstimatorConfig(model=model, known_velocity=(0.0, 0.0))


@pytest.mark.parametrize('bad', [(math.nan, 0.0), (0.0, math.inf), (0.1,)])
def test_a_known_velocity_that_makes_no_sense_is_refused(bad):
    with pytest.raises(ValueError, match='known_velocity'):
        EstimatorConfig(known_velocity=bad)


def test_the_params_file_refuses_a_non_finite_known_velocity():
    with pytest.raises(ParamError, match='estimator.known_velocity'):
        load_scenario_params('config/paper_straight.yaml',
                             {'estimator.known_velocity': [math.nan, 0.0]})


def test_the_paper_straight_file_predicts_with_the_known_f():
    """
    ``paper_straight.yaml`` follows its source without the random walk's lag.

    Seeds 0-5 of the file: every run ends within the success distance, median terminal
    error 0.19 m; the same file with ``f = 0`` (no drift) lags, 0.73 m.
    """
    p = load_scenario_params('config/paper_straight.yaml', {})
    assert tuple(p['estimator.known_velocity']) == (0.1, 0.0)
    assert (p['source.speed'], p['source.heading']) == (0.1, 0.0)   # the world's motion
    runs = {kv: [closed_loop.run(scenario_from({**p, 'estimator.known_velocity': kv}), seed=s)
                 for s in range(6)]
            for kv in ((0.1, 0.0), (0.0, 0.0))}
    known, lagging = runs[(0.1, 0.0)], runs[(0.0, 0.0)]
    assert all(r['final_distance_m'] <= SUCCESS_DISTANCE_M for r in known)
    assert statistics.median(r['terminal_error_m'] for r in known) < 0.3
    assert statistics.median(r['terminal_error_m'] for r in lagging) > 0.5
