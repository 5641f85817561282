"""The estimated anisotropic spread (``estimator.anisotropy``): model, filters, guidance."""

from dataclasses import replace
import math
import subprocess
import sys

import numpy as np
import pytest

from srcseek_ros.core import closed_loop, params as core_params
from srcseek_ros.core.bank import MotionModelBank
from srcseek_ros.core.ekf import EstimatorConfig, SourceEstimator
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import anisotropy_of, AnisotropyPrior, ellipse, \
    FieldModelConfig, ParameterPrior, shaped_gaussian
from srcseek_ros.core.information import FieldModel, information_gain, \
    information_gain_gradient_x, state_covariance
from srcseek_ros.core.loop_gradient import implied_distance, PlaneFit
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.core.world import TrueField

FIELD = GaussianField(12.0, 14.0, 0.01)
SHAPED = FieldModelConfig(ParameterPrior('estimated', 12.0, 0.8, 1e-5),
                          ParameterPrior('estimated', 14.0, 0.4, 1e-5),
                          ParameterPrior('estimated', 0.0, 1.0, 1e-5),
                          AnisotropyPrior('estimated', 0.5, 1e-5))
UNKNOWN = 'config/unknown_field.yaml'


def _value(agent, state):
    """Return the model's field of ``state`` = [sx, sy, log A, log s, b, e1, e2]."""
    sx, sy, la, ls, b, e1, e2 = state
    return b + float(shaped_gaussian(agent[0] - sx, agent[1] - sy, math.exp(la),
                                     math.exp(2.0 * ls), e1, e2).g)


@pytest.mark.parametrize('shape', [(0.0, 0.0), (3e-5, -2e-5), (0.4, -0.3), (-1.2, 0.9)])
def test_jacobian_equals_finite_differences(shape):
    est = SourceEstimator(FIELD, EstimatorConfig(field_model=SHAPED))
    assert est._n == 7
    agent = (7.0, 5.0)
    x = [3.0, -2.0, math.log(10.0), math.log(12.0), 0.3, *shape]
    g, b, h = est._augmented_jacobian(*agent, x)
    assert g + b == pytest.approx(_value(agent, x), rel=1e-12)
    for i in range(7):
        up, down = list(x), list(x)
        up[i] += 1e-6
        down[i] -= 1e-6
        numeric = (_value(agent, up) - _value(agent, down)) / 2e-6
        assert h[i] == pytest.approx(numeric, rel=1e-6, abs=1e-8), i
    # the rows of the UKF / particle filter evaluate the same model
    rows = np.array([x, [1.0, 1.0, 2.0, 2.5, 0.0, 0.8, 0.1]])
    gs, bs = est._field_rows(*agent, rows)
    assert gs[0] + bs[0] == pytest.approx(g + b, rel=1e-12)
    assert gs[1] + bs[1] == pytest.approx(_value(agent, rows[1]), rel=1e-12)


def test_the_model_is_the_world_with_the_same_ellipse():
    """``shaped_gaussian`` with ``anisotropy_of`` the truth's spreads is the true field."""
    truth = TrueField(amplitude=12.0, sigma_x=14.0 * math.sqrt(2.0),
                      sigma_y=14.0 / math.sqrt(2.0), orientation=0.6)
    e = anisotropy_of(truth.sigma_x, truth.sigma_y, truth.orientation)
    sigma = math.sqrt(truth.sigma_x * truth.sigma_y)
    for xy in [(3.0, 4.0), (-10.0, 2.0), (20.0, -15.0)]:
        model = float(shaped_gaussian(xy[0], xy[1], 12.0, sigma ** 2, *e).g)
        assert model == pytest.approx(truth.value(xy, (0.0, 0.0)), rel=1e-12)
    major, minor, theta = ellipse(sigma, e)
    assert (major, minor, theta) == pytest.approx((truth.sigma_x, truth.sigma_y, 0.6))
    assert ellipse(14.0, (0.0, 0.0)) == (14.0, 14.0, 0.0)


def test_known_mode_is_the_isotropic_state():
    """Known (the default): no state element, no reset counter, the same field estimate."""
    assert not FieldModelConfig().anisotropy.estimated
    for kind in ('extended', 'unscented', 'particle'):
        cfg = EstimatorConfig(filter_type=kind, pf_particles=100,
                              field_model=replace(SHAPED, anisotropy=AnisotropyPrior()))
        est = make_estimator(FIELD, cfg)
        assert len(est.state_mean()) == 5
        assert 'anisotropy' not in est.parameter_resets
        assert est.field_estimate().anisotropy == (0.0, 0.0)
        shaped = make_estimator(FIELD, replace(cfg, field_model=SHAPED))
        assert len(shaped.state_mean()) == 7
        fe = shaped.field_estimate()
        assert fe.anisotropy == (0.0, 0.0) or kind == 'particle'
        assert fe.anisotropy_sd == pytest.approx((0.5, 0.5), rel=0.1 if kind == 'particle'
                                                 else 1e-12)
    assert core_params.PARAMS['estimator.anisotropy.mode'].default == 'known'


@pytest.mark.parametrize('prior, match', [
    (AnisotropyPrior('guessed'), 'estimator.anisotropy.mode'),
    (AnisotropyPrior('estimated', 0.0), 'estimator.anisotropy.prior_sd'),
    (AnisotropyPrior('estimated', math.nan), 'estimator.anisotropy.prior_sd'),
    (AnisotropyPrior('estimated', 0.5, -1.0), 'estimator.anisotropy.process_noise'),
    (AnisotropyPrior('estimated', 0.5, math.inf), 'estimator.anisotropy.process_noise'),
])
def test_nonsense_prior_is_refused_naming_the_parameter(prior, match):
    with pytest.raises(ValueError, match=match):
        FieldModelConfig(anisotropy=prior)


@pytest.mark.parametrize('setting', ['estimator.anisotropy.prior_sd=0',
                                     'estimator.anisotropy.mode=elliptic',
                                     'estimator.anisotropy.process_noise=-1'])
def test_batch_refuses_a_nonsense_anisotropy_setting_with_one_line(setting):
    done = subprocess.run([sys.executable, '-m', 'srcseek_ros', 'batch', '--params', UNKNOWN,
                           '--set', setting], capture_output=True, text=True, timeout=600)
    lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert done.returncode == 2
    name = setting.split('=')[0]
    assert len(lines) == 1 and lines[0].startswith('error:') and name in lines[0], lines


@pytest.mark.parametrize('model', ['random_walk', 'constant_velocity'])
@pytest.mark.parametrize('iterations', [1, 3])
def test_fast_backend_equals_filterpy_with_the_shape(model, iterations):
    cfg = EstimatorConfig(model=model, field_model=SHAPED, iterations=iterations,
                          weak_signal_sigma=2.0)
    fast = SourceEstimator(FIELD, cfg)
    slow = SourceEstimator(FIELD, replace(cfg, backend='filterpy'))
    truth = TrueField(amplitude=15.0, sigma_x=20.0, sigma_y=9.0, orientation=0.4)
    rng = np.random.default_rng(11)
    for k in range(400):
        xy = tuple(rng.uniform(-10.0, 50.0, 2))
        z = truth.value(xy, (23.0, 23.0)) + 0.1 * float(rng.standard_normal())
        fast.predict(0.1)
        slow.predict(0.1)
        a, b = fast.update(z, xy), slow.update(z, xy)
        assert (a.accepted, a.uninformative) == (b.accepted, b.uninformative)
        assert a.innovation == pytest.approx(b.innovation, rel=1e-9, abs=1e-12)
        scale = np.abs(slow.state_mean()).max()
        assert np.abs(fast.state_mean() - slow.state_mean()).max() <= 1e-9 * scale, k
        pscale = np.abs(slow.covariance).max()
        assert np.abs(fast.covariance - slow.covariance).max() <= 1e-9 * pscale, k
    assert fast.field_estimate().anisotropy == pytest.approx(
        slow.field_estimate().anisotropy, rel=1e-9)


def test_bank_fast_path_equals_its_numpy_reference_with_the_shape():
    cfg = EstimatorConfig(model='bank', bank_mixing='imm', field_model=SHAPED)
    fast = MotionModelBank(FIELD, cfg)
    assert fast._plain
    ref = MotionModelBank(FIELD, cfg)
    ref._plain = False
    truth = TrueField(amplitude=12.0, sigma_x=19.8, sigma_y=9.9, orientation=0.0)
    rng = np.random.default_rng(4)
    for _ in range(300):
        xy = tuple(rng.uniform(0.0, 40.0, 2))
        z = truth.value(xy, (23.0, 23.0)) + 0.1 * float(rng.standard_normal())
        fast.predict(0.1)
        ref.predict(0.1)
        fast.update(z, xy)
        ref.update(z, xy)
    for got, want in ((fast.state_mean(), ref.state_mean()),
                      (fast.covariance, ref.covariance),
                      (fast.probabilities, ref.probabilities)):
        assert np.abs(got - want).max() <= 1e-9 * max(np.abs(want).max(), 1e-300)
    assert len(fast.state_mean()) == 7
    assert 'anisotropy' in fast.parameter_resets


def _grab_estimator(sc, seed, duration):
    """Run the closed loop and return ``(result, estimator)``."""
    made = []
    make = closed_loop.make_estimator

    def keep(*a, **kw):
        made.append(make(*a, **kw))
        return made[-1]

    closed_loop.make_estimator = keep
    try:
        out = closed_loop.run(sc, seed=seed, duration=duration)
    finally:
        closed_loop.make_estimator = make
    return out, made[0]


@pytest.mark.parametrize('orientation', [0.0, 0.8])
def test_ekf_recovers_an_anisotropic_truth_in_a_closed_loop(orientation):
    """Truth: sigma_x = 2 sigma_y (geometric mean 14 m) at ``orientation``; prior isotropic."""
    values = core_params.read_params_file(UNKNOWN)
    values.update({'truth.sigma_x': 14.0 * math.sqrt(2.0),
                   'truth.sigma_y': 14.0 / math.sqrt(2.0),
                   'truth.orientation': orientation, 'estimator.model': 'random_walk',
                   'estimator.anisotropy.mode': 'estimated', 'guidance.stop_rule': 'never'})
    sc = scenario_from(core_params.resolve(values, strict=False))
    out, est = _grab_estimator(sc, seed=1, duration=300.0)
    assert out['terminal_error_m'] < 1.0
    major, minor, theta = est.field_estimate().ellipse
    assert major / minor == pytest.approx(2.0, rel=0.25)
    assert math.sqrt(major * minor) == pytest.approx(14.0, rel=0.15)
    turn = (theta - orientation + 0.5 * math.pi) % math.pi - 0.5 * math.pi
    assert abs(turn) < math.radians(10.0)
    assert max(est.field_estimate().anisotropy_sd) < 0.5   # learnt, not the prior


def test_information_with_the_shape_equals_a_numeric_gradient():
    model = FieldModel(12.0, 14.0, 0.01, 0.2, 1.0, 2.0, 0.3, (0.4, -0.3), (0.2, 0.3))
    x, s = np.array([5.0, 3.0]), np.array([1.0, -2.0])
    assert len(model.jacobian(x, s)) == 7
    p = state_covariance(np.diag([4.0, 2.0]), model)
    grad = information_gain_gradient_x(model, x, s, p)
    for axis in (0, 1):
        d = np.zeros(2)
        d[axis] = 1e-6
        numeric = (information_gain(model, x + d, s, p)
                   - information_gain(model, x - d, s, p)) / 2e-6
        assert grad[axis] == pytest.approx(numeric, rel=1e-5)
    dh = model.jacobian_gradient_x(x, s)
    for axis in (0, 1):
        d = np.zeros(2)
        d[axis] = 1e-6
        numeric = (model.jacobian(x + d, s) - model.jacobian(x - d, s)) / 2e-6
        np.testing.assert_allclose(dh[:, axis], numeric, rtol=1e-5, atol=1e-9)
    # no shape: exactly the isotropic expressions
    iso = FieldModel(12.0, 14.0, 0.01, 0.2, 1.0, 2.0, 0.3)
    assert not iso.shaped
    zero = replace(iso, anisotropy=(0.0, 0.0))
    assert np.array_equal(zero.jacobian(x, s), iso.jacobian(x, s))


def test_implied_distance_reads_the_ellipse():
    """Readings of an elongated field: the implied distance is the true one, on any axis."""
    sigma, e = 14.0, anisotropy_of(14.0 * math.sqrt(2.0), 14.0 / math.sqrt(2.0), 0.3)
    for centre in [(6.0, 0.0), (0.0, 6.0), (4.0, -3.0)]:
        fit = PlaneFit(centre)
        for k in range(40):
            a = 2.0 * math.pi * k / 40
            xy = (centre[0] + math.cos(a), centre[1] + math.sin(a))
            fit.add(*xy, float(shaped_gaussian(xy[0], xy[1], 12.0, sigma ** 2, *e).g))
        d = implied_distance(fit, 0.0, sigma, e)
        assert d == pytest.approx(math.hypot(*centre), rel=0.05)
    assert implied_distance(fit, 0.0, sigma) != pytest.approx(5.0, rel=0.05)
