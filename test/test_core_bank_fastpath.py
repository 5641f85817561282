"""
The motion bank's float arithmetic equals its numpy arithmetic (issue 12 item 1, 1e-9).

With EKF members on the ``fast`` backend the bank mixes, weights and moment-matches in
plain floats on the members' lists; ``MotionModelBank._float_arithmetic = False`` runs the
numpy arithmetic of before on the same members (the reference, and what every other
member type runs).  Both run side by side on random seeded inputs, step by step, and in
whole closed loops of ``config/unknown_field.yaml``.
"""

from dataclasses import replace
import math
from pathlib import Path

import numpy as np
import pytest

from srcseek_ros.batch import load_scenario_params
from srcseek_ros.core import closed_loop
from srcseek_ros.core.bank import MotionModelBank
from srcseek_ros.core.ekf import EstimatorConfig
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import FieldModelConfig, ParameterPrior
from srcseek_ros.core.guidance import estimator_inputs
from srcseek_ros.core.scenario import scenario_from

CONFIG = Path(__file__).resolve().parents[1] / 'config'
FIELD = GaussianField(12.0, 14.0, 0.01)
REL = 1e-9


def _close(fast, slow, what, floor=1e-300):
    """``fast`` equals ``slow`` to REL of the largest of ``slow`` and ``floor``."""
    fast = np.asarray(fast, dtype=float)
    slow = np.asarray(slow, dtype=float)
    assert fast.shape == slow.shape, what
    scale = max(float(np.max(np.abs(slow))), floor)
    err = float(np.max(np.abs(fast - slow)))
    assert err <= REL * scale, f'{what}: differs by {err:.3g} (scale {scale:.3g})'


def _pair(cfg):
    """Return (float bank, numpy bank) of ``cfg``, each asserted to run its arithmetic."""
    fast = MotionModelBank(FIELD, cfg)
    slow = MotionModelBank(FIELD, cfg)
    slow._plain = False
    assert fast._plain and not slow._plain
    return fast, slow


def _same(fast, slow):
    """Assert the two banks agree on all that guidance, the node and the members show."""
    got, want = estimator_inputs(fast), estimator_inputs(slow)
    assert list(got) == list(want)
    for key, value in want.items():
        if key == 'field':
            names = ('amplitude', 'sigma', 'background', 'amplitude_sd', 'sigma_sd',
                     'background_sd', 'log_amplitude_sd', 'log_sigma_sd')
            _close([getattr(got[key], n) for n in names], [getattr(value, n) for n in names],
                   'field estimate')
        elif key == 'signal':
            assert got[key] == value
        else:
            _close(got[key], value, key)
    assert type(got['position'][0]) is float and type(got['trace_p']) is float
    assert got['covariance'].shape == (2, 2) and got['covariance'].dtype == np.float64
    for name in ('state_mean', 'velocity', 'velocity_covariance'):
        _close(getattr(fast, name)(), getattr(slow, name)(), name)
    _close(fast.covariance, slow.covariance, 'covariance')
    _close(fast.position, slow.position, 'position')
    cov = fast.covariance
    assert np.array_equal(cov, cov.T)
    _close(fast.probabilities, slow.probabilities, 'probabilities')
    assert type(fast.probabilities) is np.ndarray
    for a, b in zip(fast.members, slow.members):
        _close(a.state_mean(), b.state_mean(), 'member mean')
        _close(a.covariance, b.covariance, 'member covariance')
        assert np.array_equal(a.covariance, a.covariance.T)
    assert (fast.updates, fast.rejected, fast.skipped_weak, fast.speed_resets) == \
        (slow.updates, slow.rejected, slow.skipped_weak, slow.speed_resets)
    assert fast.parameter_resets == slow.parameter_resets
    assert fast.model_probabilities().keys() == slow.model_probabilities().keys()


def _config(rng, mixing):
    """Draw a bank configuration: field parameters, noises, screens, floor, speed limit."""
    modes = rng.integers(0, 2, 3)
    fm = FieldModelConfig(
        ParameterPrior('estimated' if modes[0] else 'known', 12.0, 1.0, 1e-5),
        ParameterPrior('estimated' if modes[1] else 'known', 14.0, 0.5, 1e-5),
        ParameterPrior('estimated' if modes[2] else 'known', 0.0, 1.0, 1e-5))
    return EstimatorConfig(
        model='bank', field_model=fm, bank_mixing=mixing,
        initial_estimate=tuple(rng.uniform(5.0, 35.0, 2)),
        initial_variance=float(rng.uniform(5.0, 60.0)),
        initial_velocity_variance=float(rng.choice([0.01, 0.04])),
        process_noise=float(rng.uniform(0.0, 0.05)),
        bank_stationary_noise=float(rng.choice([0.0, 1e-5])),
        bank_cv_noise=float(rng.choice([1e-5, 1e-3])),
        bank_switch_rate=float(rng.choice([0.0, 0.01, 0.5])),
        bank_floor=float(rng.choice([0.0, 0.01, 0.1])),
        bank_max_speed=float(rng.choice([0.0, 0.05, 0.3])),
        gate_sigma=float(rng.choice([0.0, 3.0])),
        weak_signal_sigma=float(rng.choice([0.0, 2.0])),
        max_step_m=float(rng.choice([0.0, 0.5])))


@pytest.mark.parametrize('manoeuvre', [
    {},
    {'bank_manoeuvre_noise': 1e-3},
    {'bank_manoeuvre_noise': 1e-3, 'bank_manoeuvre_switch_rate': 0.2},
    {'bank_manoeuvre_noise': 1e-3, 'bank_manoeuvre_cap': 0.5},
    {'bank_output_min_weight': 0.2},
    {'bank_manoeuvre_noise': 1e-3, 'bank_output_min_weight': 0.3},
    {'bank_turn_rate': 0.01},
    {'bank_turn_rate': 0.3, 'bank_manoeuvre_noise': 1e-3, 'bank_manoeuvre_cap': 0.5},
])
@pytest.mark.parametrize('mixing', ['imm', 'none'])
@pytest.mark.parametrize('seed', range(6))
def test_float_bank_equals_the_numpy_bank_on_random_inputs(seed, mixing, manoeuvre):
    rng = np.random.default_rng(100 * seed + (mixing == 'imm'))
    # a manoeuvre member: the four-member bank (a second, noisier constant-velocity
    # member), also with its own switch rate out (an asymmetric Markov switch) or a cap;
    # bank_output_min_weight: the published moments of the likely members only;
    # bank_turn_rate: two turning members (five or six)
    cfg = replace(_config(rng, mixing), **manoeuvre)
    assert len(MotionModelBank(FIELD, cfg).members) == \
        3 + ('bank_manoeuvre_noise' in manoeuvre) + 2 * ('bank_turn_rate' in manoeuvre)
    fast, slow = _pair(cfg)
    _same(fast, slow)
    source = rng.uniform(0.0, 40.0, 2)
    velocity = rng.uniform(-0.15, 0.15, 2) * rng.integers(0, 2)
    for k in range(400):
        dt = float(rng.choice([0.1, 0.1, 0.1, 0.0, 0.35]))
        fast.predict(dt)
        slow.predict(dt)
        _same(fast, slow)
        s = source + velocity * 0.1 * k
        xy = tuple(s + rng.uniform(-15.0, 15.0, 2))
        noise = float(rng.standard_normal()) * (20.0 if k % 37 == 0 else 1.0)
        z = FIELD.measure(xy, tuple(s), noise)
        variance = None if k % 5 else float(rng.uniform(1e-3, 0.1))
        a, b = fast.update(z, xy, variance), slow.update(z, xy, variance)
        assert (a.accepted, a.clipped, a.uninformative) == (b.accepted, b.clipped,
                                                            b.uninformative)
        _close([a.innovation, a.nis, a.variance], [b.innovation, b.nis, b.variance], 'result')
        _same(fast, slow)


def _random_runs(**over):
    """Yield ``(cfg, float bank, k)`` after each of the 400 readings of the 12 random runs."""
    for seed in range(6):
        for mixing in ('imm', 'none'):
            rng = np.random.default_rng(100 * seed + (mixing == 'imm'))
            cfg = replace(_config(rng, mixing), **over)
            fast, _ = _pair(cfg)
            source = rng.uniform(0.0, 40.0, 2)
            velocity = rng.uniform(-0.15, 0.15, 2) * rng.integers(0, 2)
            for k in range(400):
                fast.predict(float(rng.choice([0.1, 0.1, 0.1, 0.0, 0.35])))
                s = source + velocity * 0.1 * k
                xy = tuple(s + rng.uniform(-15.0, 15.0, 2))
                z = FIELD.measure(xy, tuple(s), float(rng.standard_normal())
                                  * (20.0 if k % 37 == 0 else 1.0))
                fast.update(z, xy, None if k % 5 else float(rng.uniform(1e-3, 0.1)))
                yield cfg, fast, k


def test_random_inputs_reach_the_speed_reset_the_floor_and_the_screens():
    """What the comparison must cover is taken: a test that cannot miss those paths."""
    seen = {'speed_resets': 0, 'rejected': 0, 'skipped_weak': 0, 'floor': 0, 'imm': 0}
    for cfg, fast, k in _random_runs():
        floor = cfg.bank_floor
        seen['floor'] += floor > 0.0 and bool(np.isclose(fast.probabilities, floor).any())
        if k == 399:
            seen['speed_resets'] += fast.speed_resets
            seen['rejected'] += fast.rejected
            seen['skipped_weak'] += fast.skipped_weak
            seen['imm'] += fast._mixing
    assert all(v > 0 for v in seen.values()), seen


def test_random_inputs_leave_members_out_of_the_published_moments():
    """bank_output_min_weight acts in the comparison: members are left out, and not all."""
    left_out = [int((fast._output_weights() == 0.0).sum()) for _, fast, _ in
                _random_runs(bank_output_min_weight=0.2)]
    assert max(left_out) == 2 and 0 in left_out and 1 in left_out


def test_random_inputs_reach_the_manoeuvre_cap_and_its_own_switch_rate():
    """The comparison's manoeuvre options act: the cap is hit, the switch rate is used."""
    capped = sum(bool(fast.probabilities[3] == 0.5) for _, fast, _ in
                 _random_runs(bank_manoeuvre_noise=1e-3, bank_manoeuvre_cap=0.5))
    assert capped > 0
    cfg = replace(EstimatorConfig(model='bank'), bank_manoeuvre_noise=1e-3,
                  bank_manoeuvre_switch_rate=0.2)
    assert MotionModelBank(FIELD, cfg)._asymmetric
    assert not MotionModelBank(FIELD, replace(cfg, bank_manoeuvre_switch_rate=0.0))._asymmetric


def test_a_non_finite_mixture_is_refused_as_before():
    cfg = EstimatorConfig(model='bank', bank_mixing='imm')
    for plain in (True, False):
        b = MotionModelBank(FIELD, cfg)
        b._plain = plain
        cov = b.members[1].covariance
        cov[0, 0] = 1e308
        b.members[1].set_state(b.members[1].state_mean(), cov)
        b.members[0].set_state(b.members[0].state_mean(), cov)
        with pytest.raises(ValueError, match='finite'), np.errstate(over='ignore'):
            b.predict(0.1)


def test_other_members_keep_the_numpy_arithmetic():
    for cfg in (EstimatorConfig(model='bank', backend='filterpy'),
                EstimatorConfig(model='bank', filter_type='unscented'),
                EstimatorConfig(model='bank', filter_type='particle', pf_particles=50)):
        assert not MotionModelBank(FIELD, cfg, seed=1)._plain
    assert MotionModelBank(FIELD, EstimatorConfig(model='bank'))._plain


def _cell(motion: str, over: dict) -> dict:
    """unknown_field.yaml on the paper's source ``motion`` (the part 6 world), with ``over``."""
    paper = load_scenario_params(str(CONFIG / f'paper_{motion}.yaml'), {})
    params = {n: v for n, v in paper.items() if n.startswith('source.')}
    params.update({'agent.start': paper['agent.start'], **over})
    return params


@pytest.mark.parametrize('motion, over, seed', [
    ('stationary', {}, 0),
    ('stationary', {'truth.amplitude': 6.0}, 3),
    ('straight', {}, 1),
    ('circular', {'truth.background': 1.2}, 2),
    ('circular', {'estimator.bank_manoeuvre_noise': 1e-3}, 0),
    ('circular', {'estimator.bank_manoeuvre_noise': 1e-3,
                  'estimator.bank_manoeuvre_switch_rate': 0.2}, 0),
    ('stationary', {'estimator.bank_manoeuvre_noise': 1e-3,
                    'estimator.bank_manoeuvre_cap': 0.5}, 1),
    ('circular', {'estimator.bank_turn_rate': 0.01}, 0),
    ('straight', {'estimator.bank_turn_rate': 0.01, 'truth.sigma': 28.0}, 1),
])
def test_closed_loops_of_unknown_field_agree(monkeypatch, motion, over, seed):
    sc = scenario_from(load_scenario_params(str(CONFIG / 'unknown_field.yaml'),
                                            {**_cell(motion, over), 'sim.duration': 200.0}))
    assert sc.estimator.model == 'bank' and sc.estimator.backend == 'fast'
    fast = closed_loop.run(sc, seed=seed)
    monkeypatch.setattr(MotionModelBank, '_float_arithmetic', False)
    slow = closed_loop.run(sc, seed=seed)
    assert (fast['stopped_early'], fast['stop_reason']) == (slow['stopped_early'],
                                                            slow['stop_reason'])
    assert [s['loop'] for s in fast['switches']] == [s['loop'] for s in slow['switches']]
    _close([s['time_s'] for s in fast['switches']], [s['time_s'] for s in slow['switches']],
           'switch times')
    # A closed loop carries the two arithmetics' rounding along: to 1e-9 of the problem's
    # scale (1 m, 1 m^2, 1 s) where a figure is small (a final distance of 0.35 m differed
    # by 4e-10 m on an AMD EPYC host, 1.2e-9 of itself)
    for key in ('final_distance_m', 'terminal_error_m', 'final_trace_p', 'sim_time_s'):
        assert math.isfinite(slow[key])
        _close(fast[key], slow[key], key, floor=1.0)
    _close(fast['final_estimate'], slow['final_estimate'], 'final estimate')
    _close(fast['final_agent'], slow['final_agent'], 'final agent')
    assert replace(sc.estimator, backend='filterpy').backend == 'filterpy'
