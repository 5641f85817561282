"""The fast EKF (plain floats) equals filterpy's EKF to 1e-9 relative; the loop's fast parts."""

import dataclasses
from dataclasses import replace
import math
import pickle

from hypothesis import example, given, settings, strategies as st
import numpy as np
import pytest

from srcseek_ros.core import closed_loop, params as core_params
from srcseek_ros.core.ekf import accepted, EstimatorConfig, SourceEstimator, UpdateResult
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import FieldModelConfig, ParameterPrior
from srcseek_ros.core.guidance import estimator_inputs, estimator_reader
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.core.source_motion import SourceMotion
from srcseek_ros.core.unicycle import Pose2D, propagate

FIELD = GaussianField(12.0, 14.0, 0.01)
REL = 1e-9


def _close(fast, slow, what):
    """``fast`` equals ``slow`` to REL of the largest magnitude in ``slow``."""
    fast = np.asarray(fast, dtype=float)
    slow = np.asarray(slow, dtype=float)
    scale = max(float(np.max(np.abs(slow))), 1e-300)
    err = float(np.max(np.abs(fast - slow)))
    assert err <= REL * scale, f'{what}: differs by {err:.3g} (scale {scale:.3g})'


def _same_state(fast, slow):
    assert fast.backend == 'fast' and slow.backend == 'filterpy'
    _close(fast.state_mean(), slow.state_mean(), 'state mean')
    _close(fast.covariance, slow.covariance, 'covariance')
    _close(fast.position_covariance, slow.position_covariance, 'position covariance')
    _close(fast.position_xy(), slow.position_xy(), 'position')
    _close(fast.trace_position_covariance(), slow.trace_position_covariance(), 'tr P')
    cov = fast.covariance
    assert np.array_equal(cov, cov.T)
    assert (fast.updates, fast.rejected, fast.skipped_weak) == \
        (slow.updates, slow.rejected, slow.skipped_weak)
    assert fast.parameter_resets == slow.parameter_resets
    assert fast.signal_state() == slow.signal_state()
    fe, fs = fast.field_estimate(), slow.field_estimate()
    _close([fe.amplitude, fe.sigma, fe.background, fe.amplitude_sd, fe.sigma_sd,
            fe.background_sd], [fs.amplitude, fs.sigma, fs.background, fs.amplitude_sd,
                                fs.sigma_sd, fs.background_sd], 'field estimate')


def _same_result(a, b):
    assert (a.accepted, a.clipped, a.uninformative) == (b.accepted, b.clipped, b.uninformative)
    _close([a.innovation, a.nis, a.variance], [b.innovation, b.nis, b.variance], 'result')


def _prior(mode, mean, sd, q):
    return ParameterPrior(mode, mean, sd, q)


estimated = st.booleans()
config = st.builds(
    lambda model, ea, es, eb, gate, weak, step, q, est, var, a_mean, s_mean, kv: EstimatorConfig(
        model=model, initial_estimate=est, initial_variance=var, process_noise=q,
        max_step_m=step, gate_sigma=gate, weak_signal_sigma=weak,
        known_velocity=kv if model == 'random_walk' else (0.0, 0.0),
        field_model=FieldModelConfig(
            _prior('estimated' if ea else 'known', a_mean, 0.8, 1e-5),
            _prior('estimated' if es else 'known', s_mean, 0.4, 1e-5),
            _prior('estimated' if eb else 'known', 0.0, 1.0, 1e-5))),
    st.sampled_from(['random_walk', 'constant_velocity']), estimated, estimated, estimated,
    st.one_of(st.just(0.0), st.floats(0.5, 5.0)), st.one_of(st.just(0.0), st.floats(0.5, 3.0)),
    st.one_of(st.just(0.0), st.floats(0.01, 2.0)), st.floats(0.0, 0.1),
    st.tuples(st.floats(-30.0, 50.0), st.floats(-30.0, 50.0)), st.floats(0.5, 100.0),
    st.floats(4.0, 40.0), st.floats(5.0, 30.0),
    # the random walk's known drift (the paper's f): off, or a velocity of up to 0.3 m/s
    st.one_of(st.just((0.0, 0.0)), st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3))))
# one step: dt (0 = no predict), agent position, unit noise or an outlier, variance override
step = st.tuples(st.one_of(st.just(0.0), st.floats(0.01, 2.0)),
                 st.floats(-40.0, 60.0), st.floats(-40.0, 60.0),
                 st.one_of(st.floats(-3.0, 3.0), st.floats(-50.0, 50.0)),
                 st.one_of(st.none(), st.floats(1e-3, 1.0)))


# the case of the docstring below: ungated outliers, the two drift apart by step 15
DRIFT = (EstimatorConfig(
    model='random_walk', initial_estimate=(36.4921875, 4.1875), initial_variance=29.5234375,
    process_noise=0.0, max_step_m=0.0, gate_sigma=0.0, weak_signal_sigma=0.0,
    field_model=FieldModelConfig(_prior('estimated', 35.29723064233684, 0.8, 1e-5),
                                 _prior('estimated', 29.0, 0.4, 1e-5),
                                 _prior('known', 0.0, 1.0, 1e-5))), (10.0, 0.0), [
    (1.0625, 39.482487657591804, 6.327881427924403, -20.109375, 0.10851038614158005),
    (0.6875, 0.0, 0.0, 0.0, 0.193359375),
    (0.0, 47.276625205696874, 4.083233304906614, 2.0, 0.596420150424486),
    (0.0, 0.0, 20.0, -0.34375, 0.21875), (1.5, -39.4453125, 20.0, -1.65625, None),
    (0.0625, 0.0, -14.0, -0.5, None), (0.9375, 0.0, -34.75, 0.0, None),
    (0.265625, 0.0, -32.984375, -44.0, None), (0.0, -31.0, 0.0, 39.0, None),
    (0.0, -25.0, 0.0, 0.0, None), (0.0, 40.0, 37.0, -36.0, None), (0.0, 0.0, 0.0, 0.0, None),
    (0.0, 3.0, 0.0, 0.0, None), (0.0, 0.0, 1.0, 0.0, None), (0.0, 4.0, 0.0, 9.0, None),
    (0.0, -11.0, 0.0, 0.0, None)])


@settings(max_examples=300, deadline=None, derandomize=True)
@example(*DRIFT)
@given(config, st.tuples(st.floats(-10.0, 40.0), st.floats(-10.0, 40.0)),
       st.lists(step, min_size=1, max_size=40))
def test_fast_backend_equals_filterpy_on_random_inputs(cfg, source, steps):
    """
    Each step of the fast backend equals filterpy's from the same state, to REL.

    After each step the fast filter is put back on filterpy's state (``set_state``, as the
    bank's mixing does), so every step is compared on the same inputs.  Run on without
    that, two correct float orders drift apart wherever ungated outliers drive the filter
    (gate off, NIS up to 1e4 accepted: 2e-16 relative at step 1, 5e-14 after a NIS of 167,
    4.5e-7 by step 15 of a case hypothesis found in one test order and not in another);
    the 400 steps of the next test (an outlier in nine, the gate on and off) run on without
    it.
    """
    fast = SourceEstimator(FIELD, replace(cfg, backend='fast'))
    slow = SourceEstimator(FIELD, replace(cfg, backend='filterpy'))
    _same_state(fast, slow)
    for dt, ax, ay, noise, variance in steps:
        fast.predict(dt)
        slow.predict(dt)
        _same_state(fast, slow)
        z = FIELD.measure((ax, ay), source, noise)
        _same_result(fast.update(z, (ax, ay), variance), slow.update(z, (ax, ay), variance))
        _same_state(fast, slow)
        fast.set_state(slow.state_mean(), slow.covariance)


def test_random_inputs_reach_the_gate_the_weak_skip_the_clip_and_the_resets():
    """The paths the property test must cover are taken (a test that cannot miss them)."""
    seen = set()
    field_model = FieldModelConfig(_prior('estimated', 12.0, 0.8, 1e-5),
                                   _prior('estimated', 14.0, 0.4, 1e-5),
                                   _prior('estimated', 0.0, 1.0, 1e-5))
    screened = EstimatorConfig(gate_sigma=2.0, weak_signal_sigma=2.0, max_step_m=0.05,
                               field_model=field_model)
    for cfg in (screened, replace(screened, gate_sigma=0.0)):
        fast = SourceEstimator(FIELD, cfg)
        slow = SourceEstimator(FIELD, replace(cfg, backend='filterpy'))
        rng = np.random.default_rng(5)
        for k in range(400):
            xy = tuple(rng.uniform(-40.0, 60.0, 2))
            noise = float(rng.standard_normal()) * (30.0 if k % 9 == 0 else 1.0)
            z = 1e6 if k == 200 else FIELD.measure(xy, (23.0, 23.0), noise)
            fast.predict(0.1)
            slow.predict(0.1)
            a = fast.update(z, xy)
            _same_result(a, slow.update(z, xy))
            _same_state(fast, slow)
            seen.add('clipped' if a.clipped else 'weak' if a.uninformative else
                     'accepted' if a.accepted else 'gated')
    assert seen == {'clipped', 'weak', 'accepted', 'gated'}
    assert sum(fast.parameter_resets.values()) > 0   # the 1e6 reading, ungated


@pytest.mark.parametrize('model', ['random_walk', 'constant_velocity'])
def test_bank_members_follow_the_backend(model):
    cfg = EstimatorConfig(model='bank')
    fast = make_estimator(FIELD, cfg)
    slow = make_estimator(FIELD, replace(cfg, backend='filterpy'))
    assert {m.backend for m in fast.members} == {'fast'}
    assert {m.backend for m in slow.members} == {'filterpy'}
    rng = np.random.default_rng(2)
    for _ in range(300):
        xy = tuple(rng.uniform(0.0, 40.0, 2))
        z = FIELD.measure(xy, (23.0, 23.0), float(rng.standard_normal()))
        fast.predict(0.1)
        slow.predict(0.1)
        fast.update(z, xy)
        slow.update(z, xy)
    _close(fast.state_mean(), slow.state_mean(), 'bank mean')
    _close(fast.covariance, slow.covariance, 'bank covariance')
    _close(fast.probabilities, slow.probabilities, 'model probabilities')


@pytest.mark.parametrize('motion', ['stationary', 'straight', 'circular'])
def test_closed_loop_runs_agree_between_backends(motion):
    values = core_params.read_params_file(f'config/paper_{motion}.yaml')
    values['guidance.stop_rule'] = 'never'
    sc = scenario_from(core_params.resolve(values, strict=False))
    assert sc.estimator.backend == 'fast'   # the default
    fast = closed_loop.run(sc, seed=4, duration=200.0)
    slow = closed_loop.run(replace(sc, estimator=replace(sc.estimator, backend='filterpy')),
                           seed=4, duration=200.0)
    assert [s['loop'] for s in fast['switches']] == [s['loop'] for s in slow['switches']]
    _close([s['time_s'] for s in fast['switches']], [s['time_s'] for s in slow['switches']],
           'switch times')
    _close(fast['final_estimate'], slow['final_estimate'], 'final estimate')
    _close(fast['final_agent'], slow['final_agent'], 'final agent')
    _close(fast['final_trace_p'], slow['final_trace_p'], 'final tr P')


def test_unknown_backend_is_refused():
    with pytest.raises(ValueError, match='backend'):
        EstimatorConfig(backend='numba')
    with pytest.raises(core_params.ParamError, match='estimator.backend'):
        core_params.resolve({'estimator.backend': 'numba'})
    assert core_params.PARAMS['estimator.backend'].default == 'fast'
    assert math.isfinite(SourceEstimator(FIELD).trace_position_covariance())


# -- the closed loop's cheap constructions (issue 12 item 1): the same objects -----------

def test_propagated_poses_are_ordinary_frozen_poses():
    pose = propagate(Pose2D(1.0, 2.0, 0.3), 0.6, 0.5, 0.1)
    again = Pose2D(pose.x, pose.y, pose.yaw)
    assert pose == again and hash(pose) == hash(again) and repr(pose) == repr(again)
    assert type(pose) is Pose2D and pose.xy == (pose.x, pose.y)
    with pytest.raises(dataclasses.FrozenInstanceError):
        pose.x = 0.0
    assert dataclasses.replace(pose, yaw=1.0) == Pose2D(pose.x, pose.y, 1.0)
    assert pickle.loads(pickle.dumps(pose)) == pose
    straight = propagate(pose, 0.6, 0.0, 0.1)
    assert straight == Pose2D(pose.x + 0.06 * math.cos(pose.yaw),
                              pose.y + 0.06 * math.sin(pose.yaw), pose.yaw)
    assert -math.pi <= propagate(Pose2D(0.0, 0.0, 3.1), 0.6, 0.6, 0.5).yaw < math.pi


def test_accepted_update_results_are_ordinary_results():
    fast = accepted(0.25, 1.5, True, 0.02)
    plain = UpdateResult(True, 0.25, 1.5, True, variance=0.02)
    assert fast == plain and hash(fast) == hash(plain) and repr(fast) == repr(plain)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.nis = 0.0
    assert pickle.loads(pickle.dumps(fast)) == plain


@pytest.mark.parametrize('motion', ['stationary', 'straight', 'circular'])
def test_source_position_as_floats_equals_the_array(motion):
    src = SourceMotion(motion, (23, 23.0), 0.0 if motion == 'stationary' else 0.1, 0.4,
                       0.01 if motion == 'circular' else 0.0)
    for t in (0.0, 0.1, 37.3, 600.0):
        xy = src.position_xy(t)
        assert all(type(v) is float for v in xy)
        assert np.array_equal(src.position(t), np.array(xy))


def test_estimator_reader_gives_what_each_estimator_says():
    for cfg in (EstimatorConfig(), EstimatorConfig(model='constant_velocity'),
                EstimatorConfig(filter_type='particle', pf_particles=200),
                EstimatorConfig(model='bank')):
        est = make_estimator(FIELD, cfg, 1)
        read = estimator_reader(est)
        for k in range(3):
            est.predict(0.1)
            est.update(FIELD.measure((10.0 + k, 12.0), (23.0, 23.0), 0.3), (10.0 + k, 12.0))
            got = read()
            once = estimator_inputs(est)
            assert list(got) == list(once)
            for key, value in once.items():
                if isinstance(value, np.ndarray):
                    assert np.array_equal(got[key], value), key
                else:
                    assert got[key] == value, key
            assert got['position'] == est.position_xy()
            assert got['trace_p'] == est.trace_position_covariance()
            assert np.array_equal(got['covariance'], est.position_covariance)
            assert got['covariance'].shape == (2, 2)
            assert got['signal'] == est.signal_state()
            assert got['stationary_probability'] == est.stationary_probability()
            assert np.array_equal(got['velocity'], est.velocity())
