"""IMM mixing of the motion bank, and guidance that leads a moving source (issue 10, item 3)."""

from dataclasses import replace
import math
from pathlib import Path

import numpy as np
import pytest
import traced_runs

from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.bank import MotionModelBank
from srcseek_ros.core.ekf import EstimatorConfig, SourceEstimator
from srcseek_ros.core.estimators import make_estimator, reset_counts
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import FieldModelConfig, ParameterPrior
from srcseek_ros.core.guidance import GuidanceConfig, lead_point, LoopSwitchingGuidance
from srcseek_ros.core.params import ParamError, resolve
from srcseek_ros.core.scenario import estimator_config_from, scenario_from
from srcseek_ros.core.unicycle import Pose2D, propagate

FIELD = GaussianField(12.0, 14.0, 0.01)
ESTIMATED = FieldModelConfig(ParameterPrior('estimated', 12.0, 1.0),
                             ParameterPrior('estimated', 14.0, 0.5),
                             ParameterPrior('estimated', 0.0, 1.0))
SOURCE0 = np.array([23.0, 23.0])
SOURCE_V = np.array([0.1, 0.0])
CONFIG = Path(__file__).resolve().parents[1] / 'config'


def bank(mixing='imm', **kw):
    # initial velocity sd 0.1 m/s, as unknown_field.yaml (with 0.2 m/s the early position
    # corrections pass for velocity and IMM mixing hands the error to every member)
    kw.setdefault('initial_velocity_variance', 0.01)
    cfg = EstimatorConfig(model='bank', field_model=ESTIMATED, initial_estimate=(20.0, 20.0),
                          initial_variance=10.0, bank_mixing=mixing, **kw)
    return MotionModelBank(FIELD, cfg)


def feed(b, seconds, velocity=SOURCE_V, seed=0, dt=0.1):
    """Measurements of a source moving at ``velocity`` from circles 3-8 m around it."""
    rng = np.random.default_rng(seed)
    for k in range(int(round(seconds / dt))):
        t = k * dt
        s = SOURCE0 + velocity * t
        r = 3.0 + 5.0 * (0.5 + 0.5 * math.sin(0.05 * t))
        xy = (s[0] + r * math.cos(0.6 * t), s[1] + r * math.sin(0.6 * t))
        if k:
            b.predict(dt)
        b.update(FIELD.sample(xy, tuple(s), rng), xy)
    return SOURCE0 + velocity * (seconds - dt)


def test_imm_mixing_keeps_the_mixture_mean_and_covariance():
    b = bank(bank_floor=0.0)
    feed(b, 60.0)
    mean0, cov0 = b.state_mean(), b.covariance
    members0 = [m.state_mean() for m in b.members]
    b._mix(0.1)
    b._refresh()
    # the members moved towards each other, the mixture (position, field parameters) did not
    assert b.state_mean() == pytest.approx(mean0, abs=1e-9)
    assert b.covariance == pytest.approx(cov0, abs=1e-9)
    assert any(np.abs(m.state_mean() - m0).max() > 1e-6 for m, m0 in zip(b.members, members0))
    assert b.probabilities.sum() == pytest.approx(1.0)


def test_imm_mixing_is_the_markov_switch_of_the_probabilities():
    b = bank(bank_floor=0.0, bank_switch_rate=0.5)
    b.probabilities = np.array([0.7, 0.2, 0.1])
    b._mix(0.2)   # leave = 0.1, spread over the other two models
    assert b.probabilities == pytest.approx([0.7 * 0.9 + 0.3 * 0.05, 0.2 * 0.9 + 0.8 * 0.05,
                                             0.1 * 0.9 + 0.9 * 0.05])


def test_without_mixing_nothing_is_exchanged():
    b = bank('none')
    feed(b, 5.0)
    before = [m.state_mean() for m in b.members]
    b.predict(0.0)
    assert all(np.array_equal(m.state_mean(), x) for m, x in zip(b.members, before))


@pytest.mark.parametrize('mixing', ['none', 'imm'])
def test_bank_picks_constant_velocity_on_a_moving_source(mixing):
    b = bank(mixing)
    truth = feed(b, 200.0)
    probs = b.model_probabilities()
    assert max(probs, key=probs.get) == 'constant_velocity', probs
    assert b.velocity() == pytest.approx(SOURCE_V, abs=0.03)
    assert math.dist(b.position_xy(), truth) < 0.6


def test_imm_keeps_the_losing_members_with_the_source():
    """Without mixing the stationary member stays behind and drags the mixture."""
    out = {}
    for mixing in ('none', 'imm'):
        b = bank(mixing)
        truth = feed(b, 200.0)
        out[mixing] = (math.dist(b.members[0].position_xy(), truth),
                       math.dist(b.position_xy(), truth), b.trace_position_covariance())
    assert out['none'][0] > 5.0 and out['imm'][0] < 2.0
    assert out['imm'][1] < out['none'][1]
    assert out['imm'][2] < out['none'][2]


def test_bank_on_a_stationary_source_judges_it_stationary_with_imm():
    b = bank('imm')
    truth = feed(b, 200.0, velocity=np.zeros(2))
    assert b.stationary_probability() > 0.5, b.model_probabilities()
    assert np.hypot(*b.velocity()) < 0.02
    assert math.dist(b.position_xy(), truth) < 0.5


def test_particle_members_are_not_mixed():
    cfg = EstimatorConfig(model='bank', filter_type='particle', pf_particles=50,
                          bank_mixing='imm')
    b = MotionModelBank(FIELD, cfg, seed=1)
    assert not b._mixing
    b.predict(0.1)
    b.update(1.0, (0.0, 0.0))


def test_set_state_and_bad_input():
    est = SourceEstimator(FIELD, EstimatorConfig(field_model=ESTIMATED))
    mean = np.array([1.0, 2.0, 2.5, 2.6, 0.1])
    est.set_state(mean, np.eye(5) * 2.0)
    assert est.state_mean() == pytest.approx(mean)
    assert est.covariance == pytest.approx(np.eye(5) * 2.0)
    with pytest.raises(ValueError, match='5 finite values'):
        est.set_state(mean[:4], np.eye(4))
    with pytest.raises(ValueError, match='finite'):
        est.set_state(mean, np.full((5, 5), math.nan))
    with pytest.raises(ValueError, match='bank_mixing'):
        EstimatorConfig(model='bank', bank_mixing='blend')
    with pytest.raises(ValueError, match='aim'):
        GuidanceConfig(aim='ahead')
    for bad in (-1.0, 91.0, math.nan):
        with pytest.raises(ValueError, match='lead_max_deg'):
            GuidanceConfig(lead_max_deg=bad)


@pytest.mark.parametrize('kind', ['extended', 'unscented'])
def test_set_state_for_each_kalman_filter(kind):
    est = SourceEstimator(FIELD, EstimatorConfig(filter_type=kind, backend='filterpy'))
    est.set_state([3.0, 4.0], [[1.0, 0.2], [0.2, 2.0]])
    assert est.position_xy() == pytest.approx((3.0, 4.0))
    assert est.position_covariance == pytest.approx(np.array([[1.0, 0.2], [0.2, 2.0]]))
    est.predict(0.1)
    assert est.update(5.0, (2.0, 4.0)).accepted


# -- guidance: lead the source ----------------------------------------------------------
def test_lead_point_is_the_constant_bearing_course():
    # agent at 0, estimate 10 m along +x; across the line of sight the source moves at 0.3
    # m/s, the agent at 0.6: the course leads by asin(0.5) = 30 deg, whatever the velocity
    # along the line of sight (not observable while the agent closes in)
    for along in (-0.2, 0.0, 0.3):
        x, y = lead_point((0.0, 0.0), (10.0, 0.0), (along, 0.3), 0.6, 60.0)
        assert (x, y) == pytest.approx((10.0 * math.cos(math.pi / 6), 5.0))
    # the constant-bearing course meets the source: |s0 + v t - u t d| = 0 for some t
    d = np.array(lead_point((0.0, 0.0), (10.0, 0.0), (0.1, 0.3), 0.6, 60.0)) / 10.0
    t = 10.0 / (0.6 * d[0] - 0.1)
    assert np.array([10.0, 0.0]) + np.array([0.1, 0.3]) * t == pytest.approx(0.6 * t * d)
    # capped, mirrored, no velocity, no distance, a nonsense velocity
    cap = math.radians(20.0)
    assert lead_point((0.0, 0.0), (10.0, 0.0), (0.0, 0.6), 0.6, 20.0) \
        == pytest.approx((10.0 * math.cos(cap), 10.0 * math.sin(cap)))
    assert lead_point((0.0, 0.0), (10.0, 0.0), (0.0, -0.3), 0.6, 60.0)[1] == pytest.approx(-5.0)
    assert lead_point((1.0, 1.0), (1.0, 11.0), (0.0, 0.0), 0.6, 30.0) == pytest.approx((1.0, 11.0))
    assert lead_point((1.0, 1.0), (1.0, 1.0), (0.3, 0.0), 0.6, 30.0) == (1.0, 1.0)
    assert lead_point((0.0, 0.0), (10.0, 0.0), (math.nan, 0.3), 0.6, 30.0) == (10.0, 0.0)


@pytest.mark.parametrize('aim, expected', [('estimate', (0.0, 1.0)), ('lead', (0.6, 0.8))])
def test_lead_aims_where_the_source_will_be(aim, expected):
    # source estimate 12 m ahead (+y), moving +x at 0.36 m/s, agent 0.6 m/s: the course leads
    # the line of sight by asin(0.6) towards +x, direction (0.6, 0.8)
    g = LoopSwitchingGuidance(FIELD, GuidanceConfig(
        strategy='est', switching='zigzag', stop_rule='never', initial_loop='arc', aim=aim,
        lead_max_deg=60.0))
    pose = Pose2D(0.0, 0.0, math.pi / 2)
    g.set_estimate((0.0, 12.0), 1.0, velocity=np.array([0.36, 0.0]),
                   velocity_cov=np.eye(2) * 1e-4)
    command = g.step(0.0, pose, 0.1)
    assert command.events and command.events[0].direction == pytest.approx(expected)
    assert command.events[0].estimate == (0.0, 12.0)   # the stop rule sees the estimate
    propagate(pose, command.v, command.omega, 0.1)


def test_lead_without_a_velocity_is_the_estimate():
    cfg = GuidanceConfig(strategy='est', switching='zigzag', stop_rule='never',
                         initial_loop='arc', aim='lead')
    g = LoopSwitchingGuidance(FIELD, cfg)
    g.set_estimate((0.0, 12.0), 1.0)
    command = g.step(0.0, Pose2D(0.0, 0.0, 0.0), 0.1)
    assert command.events[0].direction == pytest.approx((0.0, 1.0))
    assert replace(cfg, aim='estimate').aim == 'estimate'


def test_a_runaway_velocity_is_reset():
    b = bank(bank_max_speed=0.3)
    cv = b.members[2]
    mean, cov = cv.state_mean(), cv.covariance
    mean[2:4] = (0.5, 0.2)
    cv.set_state(mean, cov)
    b.predict(0.1)
    b.update(1.0, (10.0, 10.0))
    v = cv.state_mean()[2:4]
    assert v == pytest.approx([0.0, 0.0]) and b.speed_resets == 1
    assert reset_counts(b) == {'parameter_resets': 0, 'consistency_resets': 0,
                               'speed_resets': 1, 'position_resets': 0}   # /diagnostics
    assert cv.covariance[2, 2] == pytest.approx(0.01) and cv.covariance[0, 2] == 0.0
    assert abs(cv.state_mean()[0] - mean[0]) < 1.0   # the position is kept
    # below the limit, or with the limit off, nothing is reset
    for limit, speed in ((0.3, 0.2), (0.0, 5.0)):
        b = bank(bank_max_speed=limit)
        mean = b.members[2].state_mean()
        mean[2] = speed
        b.members[2].set_state(mean, b.members[2].covariance)
        b.predict(0.1)
        b.update(1.0, (10.0, 10.0))
        assert b.speed_resets == 0 and b.members[2].state_mean()[2] != 0.0
    with pytest.raises(ValueError, match='bank_max_speed'):
        EstimatorConfig(model='bank', bank_max_speed=-1.0)


def test_reset_counts_sum_the_members_and_name_the_same_keys_for_every_filter():
    b = bank()
    b.members[0].consistency_resets = 2
    b.members[2].consistency_resets = 1
    b.members[1].parameter_resets['sigma'] = 3
    b.position_resets = 4
    assert reset_counts(b) == {'parameter_resets': 3, 'consistency_resets': 3,
                               'speed_resets': 0, 'position_resets': 4}
    pf = make_estimator(FIELD, EstimatorConfig(filter_type='particle', pf_particles=50))
    assert reset_counts(pf) == {'parameter_resets': 0, 'consistency_resets': 0,
                                'speed_resets': 0, 'position_resets': 0}


def test_the_manoeuvre_member_is_off_by_default():
    b = bank()
    assert len(b.members) == 3
    assert list(b.model_probabilities()) == ['stationary', 'random_walk', 'constant_velocity']


def test_bank_manoeuvre_noise_adds_a_fourth_constant_velocity_member():
    b = bank(bank_manoeuvre_noise=1e-3, bank_cv_noise=1e-5)
    assert len(b.members) == 4 and b._plain
    quiet, manoeuvre = b.members[2], b.members[3]
    assert quiet._motion_n == manoeuvre._motion_n == 4
    assert (quiet.config.process_noise, manoeuvre.config.process_noise) == (1e-5, 1e-3)
    assert list(b.model_probabilities()) == ['stationary', 'random_walk',
                                             'constant_velocity', 'manoeuvre']
    assert b.probabilities.tolist() == [0.25] * 4
    truth = feed(b, 200.0)
    # the stop rule reads the stationary member, the velocity is the mixture's
    assert b.stationary_probability() == b.probabilities[0] < 0.1
    assert b.velocity() == pytest.approx(sum(
        p * (m.velocity() if m._motion_n == 4 else 0.0)
        for p, m in zip(b.probabilities, b.members)), abs=1e-12)
    assert b.velocity() == pytest.approx(SOURCE_V, abs=0.03)
    assert math.dist(b.position_xy(), truth) < 0.6


def test_a_manoeuvre_bank_still_judges_a_stationary_source_stationary():
    b = bank('imm', bank_manoeuvre_noise=1e-3)
    truth = feed(b, 200.0, velocity=np.zeros(2))
    assert b.stationary_probability() > 0.5, b.model_probabilities()
    assert np.hypot(*b.velocity()) < 0.02
    assert math.dist(b.position_xy(), truth) < 0.5


@pytest.mark.parametrize('kw, match', [
    ({'bank_manoeuvre_noise': -1.0}, 'bank_manoeuvre_noise must be finite and >= 0'),
    ({'bank_manoeuvre_noise': math.nan}, 'bank_manoeuvre_noise must be finite'),
    ({'bank_manoeuvre_noise': math.inf}, 'bank_manoeuvre_noise must be finite'),
    ({'bank_manoeuvre_noise': 1e-3, 'bank_floor': 0.3}, r'bank_floor must be in \[0, 1/4\)'),
])
def test_bad_manoeuvre_settings_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        EstimatorConfig(model='bank', **kw)
    assert EstimatorConfig(model='bank', bank_floor=0.3).bank_manoeuvre_noise == 0.0


def test_the_manoeuvre_parameter_is_declared_and_range_checked():
    assert resolve({})['estimator.bank_manoeuvre_noise'] == 0.0
    assert resolve({'estimator.bank_manoeuvre_noise': 1e-3})[
        'estimator.bank_manoeuvre_noise'] == 1e-3
    with pytest.raises(ParamError, match='estimator.bank_manoeuvre_noise'):
        resolve({'estimator.bank_manoeuvre_noise': -1.0})
    p = resolve({'estimator.model': 'bank', 'estimator.bank_manoeuvre_noise': 2e-4})
    assert estimator_config_from(p).bank_manoeuvre_noise == 2e-4


def _at_the_peak(b, seconds, seed=0, dt=0.1, radius=0.3):
    """Feed readings of a still source from ``radius`` m round it (alike for every model)."""
    rng = np.random.default_rng(seed)
    weights = []
    for k in range(int(round(seconds / dt))):
        t = k * dt
        xy = (SOURCE0[0] + radius * math.cos(0.6 * t), SOURCE0[1] + radius * math.sin(0.6 * t))
        if k:
            b.predict(dt)
        b.update(FIELD.sample(xy, tuple(SOURCE0), rng), xy)
        weights.append(float(b.probabilities[3]))
    return weights


def _won_the_approach(**kw):
    """Return a manoeuvre bank at a still source's peak, its approach won by the member."""
    b = bank(bank_manoeuvre_noise=1e-3, bank_cv_noise=1e-5, **kw)
    for m in b.members:
        m.set_state(np.r_[SOURCE0 + [0.5, -0.5], m.state_mean()[2:]], m.covariance)
    b.probabilities = np.array([0.01, 0.01, 0.01, 0.97])
    return b


@pytest.mark.parametrize('seed', range(3))
def test_a_manoeuvre_member_with_its_own_switch_rate_lets_go_at_the_peak(seed):
    """bank_manoeuvre_switch_rate: its weight does not stay where the approach left it."""
    held = _at_the_peak(_won_the_approach(), 20.0, seed)
    let_go = _at_the_peak(_won_the_approach(bank_manoeuvre_switch_rate=0.2), 20.0, seed)
    # 20 s of readings at the peak leave most of the weight with the member that won the
    # approach
    assert min(held) > 0.5
    # with 0.2 /s out it decays (about as e^-0.2t) to its equilibrium within 15 s
    assert max(let_go[150:]) < 0.1


@pytest.mark.parametrize('seed', range(3))
def test_a_manoeuvre_member_with_a_cap_never_holds_more(seed):
    capped = _at_the_peak(_won_the_approach(bank_manoeuvre_cap=0.5), 20.0, seed)
    assert max(capped) <= 0.5 + 1e-12
    b = _won_the_approach(bank_manoeuvre_cap=0.5, bank_floor=0.0)
    b._mix(0.1)   # the excess goes back to the others in proportion to their weights
    assert b.probabilities == pytest.approx([0.5 / 3] * 3 + [0.5])


def test_the_manoeuvre_switch_rate_is_its_row_of_the_markov_switch():
    b = bank(bank_manoeuvre_noise=1e-3, bank_switch_rate=0.5, bank_manoeuvre_switch_rate=2.0,
             bank_floor=0.0)
    t = b._transition(0.1)
    assert t.sum(axis=1) == pytest.approx(np.ones(4))
    assert t[0].tolist() == pytest.approx([0.95, 0.05 / 3, 0.05 / 3, 0.05 / 3])
    assert t[3].tolist() == pytest.approx([0.2 / 3, 0.2 / 3, 0.2 / 3, 0.8])
    b.probabilities = np.array([0.1, 0.2, 0.3, 0.4])
    b._mix(0.1)
    assert b.probabilities == pytest.approx(t.T @ [0.1, 0.2, 0.3, 0.4])
    b.probabilities = np.array([0.1, 0.2, 0.3, 0.4])
    b._pending_dt = 0.1
    b._switch()
    assert b.probabilities == pytest.approx(t.T @ [0.1, 0.2, 0.3, 0.4])
    # off (0): the manoeuvre member leaves at bank_switch_rate, as every member
    assert bank(bank_manoeuvre_noise=1e-3, bank_switch_rate=0.5)._transition(0.1)[3, 0] \
        == pytest.approx(0.05 / 3)


@pytest.mark.parametrize('kw, match', [
    ({'bank_manoeuvre_switch_rate': 0.2}, 'bank_manoeuvre_switch_rate needs a manoeuvre'),
    ({'bank_manoeuvre_cap': 0.5}, 'bank_manoeuvre_cap needs a manoeuvre'),
    ({'bank_manoeuvre_noise': 1e-3, 'bank_manoeuvre_switch_rate': -0.1},
     'bank_manoeuvre_switch_rate must be finite and >= 0'),
    ({'bank_manoeuvre_noise': 1e-3, 'bank_manoeuvre_switch_rate': math.nan},
     'bank_manoeuvre_switch_rate must be finite'),
    ({'bank_manoeuvre_noise': 1e-3, 'bank_manoeuvre_cap': 1.5},
     r'bank_manoeuvre_cap must be in \(bank_floor, 1\]'),
    ({'bank_manoeuvre_noise': 1e-3, 'bank_manoeuvre_cap': 0.01},
     r'bank_manoeuvre_cap must be in \(bank_floor, 1\]'),
    ({'bank_manoeuvre_noise': 1e-3, 'bank_manoeuvre_cap': math.nan},
     r'bank_manoeuvre_cap must be in \(bank_floor, 1\]'),
])
def test_bad_manoeuvre_release_settings_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        EstimatorConfig(model='bank', **kw)


@pytest.mark.parametrize('name, value, bad', [
    ('estimator.bank_manoeuvre_switch_rate', 0.2, -1.0),
    ('estimator.bank_manoeuvre_cap', 0.5, 1.5),
])
def test_the_manoeuvre_release_parameters_are_declared_and_range_checked(name, value, bad):
    off = resolve({})[name]
    assert off == {'estimator.bank_manoeuvre_switch_rate': 0.0,
                   'estimator.bank_manoeuvre_cap': 1.0}[name]
    with pytest.raises(ParamError, match=name):
        resolve({name: bad})
    p = resolve({'estimator.model': 'bank', 'estimator.bank_manoeuvre_noise': 1e-3,
                 name: value})
    cfg = estimator_config_from(p)
    assert getattr(cfg, name.split('.')[1]) == value
    # off by default: the three-member bank and the paper's arithmetic untouched
    cfg = estimator_config_from(resolve({'estimator.model': 'bank'}))
    assert (cfg.bank_manoeuvre_switch_rate, cfg.bank_manoeuvre_cap) == (0.0, 1.0)


# -- the manoeuvre member on unknown_field.yaml, in a seeded closed loop (docs/BENCHMARKS.md
# part 6, "Session 13: the manoeuvre member at 100 seeds") ---------------------------------
MANOEUVRE = {'estimator.bank_manoeuvre_noise': 1e-3, 'estimator.bank_manoeuvre_switch_rate': 0.2}


def _wide_circle_run(seed, **over):
    """unknown_field.yaml on part 6's circular source with twice the spread, traced."""
    cell = next(c for c in mismatch.CELLS if c.key == 'sigma_x2')
    p = traced_runs.cell_params(CONFIG, str(CONFIG / 'unknown_field.yaml'), 'circular', cell,
                                'extended')
    p.update(over)
    return closed_loop.run(scenario_from(p), seed=seed, keep_trace=True)


def _share_within_3m(trace, after_s=300.0):
    near = [math.hypot(r[1] - r[4], r[2] - r[5]) <= 3.0 for r in trace if r[0] >= after_s]
    return sum(near) / len(near)


def test_the_manoeuvre_member_keeps_the_agent_near_a_wide_circling_source():
    """
    Seed 16: the file trails, within 3 m 44 % of 300-600 s, and ends 3.8 m out.

    With the member (the robot-file option of BENCHMARKS part 6) 67 % and 0.25 m out at
    600 s: the member follows the turn the constant-velocity member lags on, where the
    wide field's flat top says little.
    """
    before = _wide_circle_run(16)
    after = _wide_circle_run(16, **MANOEUVRE)
    assert before['final_distance_m'] > 3.0 and _share_within_3m(before['trace']) < 0.5
    assert after['final_distance_m'] <= 3.0 and _share_within_3m(after['trace']) > 0.6
