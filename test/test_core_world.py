"""The true world (field and sensor) against closed forms; its defaults are the model."""

import math

import numpy as np
import pytest
from scipy import stats

from srcseek_ros import batch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.params import ParamError, PARAMS, resolve
from srcseek_ros.core.scenario import field_from, scenario_from, truth_from
from srcseek_ros.core.world import matching, SensorFaults, TrueField, World

MODEL = GaussianField(12.0, 14.0, 0.01, 0.2)
S = (3.0, -2.0)


def world(**kw) -> World:
    """Build a world from ``truth.*`` overrides on the defaults (field bias 0.2)."""
    values = {'field.noise_bias': 0.2}
    values.update({f'truth.{k}': v for k, v in kw.items()})
    return truth_from(resolve(values))


def readings(w: World, n: int, seed: int = 1, x=(3.0, -2.0), dt: float = 0.1) -> np.ndarray:
    sensor = w.sensor(seed)
    return np.array([sensor.measure(x, S, k * dt) for k in range(n)])


def test_defaults_are_the_model_bit_for_bit():
    p = resolve({'field.noise_bias': 0.2, 'field.amplitude': 7.0, 'field.sigma': 9.0})
    model = field_from(p)
    w = truth_from(p)
    assert w == matching(model)
    assert w.differences(model) == []
    sensor = w.sensor(11)
    rng = np.random.default_rng(11)
    path = [(0.5 * k, 10.0 - 0.3 * k) for k in range(5000)]  # more than one draw block
    for k, x in enumerate(path):
        assert sensor.measure(x, S, 0.1 * k) == model.sample(x, S, rng)


def test_paper_batch_runs_are_unchanged_by_a_default_truth():
    """The closed loop with truth = model equals the model measuring itself (same seed)."""
    p = batch.load_scenario_params('config/paper_straight.yaml', {'sim.duration': 60.0})
    sc = scenario_from(p)
    assert sc.truth == matching(sc.field)
    explicit = scenario_from(dict(p, **{'truth.amplitude': p['field.amplitude'],
                                        'truth.sigma_x': p['field.sigma'],
                                        'truth.sigma_y': p['field.sigma']}))
    a = closed_loop.run(sc, seed=3)
    b = closed_loop.run(explicit, seed=3)
    for key in ('terminal_error_m', 'final_distance_m', 'final_estimate', 'loops'):
        assert a[key] == b[key], key


def test_anisotropy_along_each_axis_and_rotated():
    w = world(amplitude=10.0, sigma_x=8.0, sigma_y=4.0)
    f = w.field
    assert f.value(S, S) == pytest.approx(10.0)
    # one sigma out along each axis: A e^-1/2
    assert f.value((S[0] + 8.0, S[1]), S) == pytest.approx(10.0 * math.exp(-0.5))
    assert f.value((S[0], S[1] + 4.0), S) == pytest.approx(10.0 * math.exp(-0.5))
    assert f.value((S[0] + 4.0, S[1]), S) == pytest.approx(10.0 * math.exp(-0.125))
    r = world(amplitude=10.0, sigma_x=8.0, sigma_y=4.0, orientation=math.pi / 6).field
    c, s = math.cos(math.pi / 6), math.sin(math.pi / 6)
    for d, sig in ((8.0, 8.0), (-4.0, 4.0)):
        along = (S[0] + d * c, S[1] + d * s)
        across = (S[0] - d * s, S[1] + d * c)
        assert r.value(along, S) == pytest.approx(10.0 * math.exp(-0.5 * (d / 8.0) ** 2))
        assert r.value(across, S) == pytest.approx(10.0 * math.exp(-0.5 * (d / 4.0) ** 2))
    # a general point: the quadratic form with R diag(sx^2, sy^2) R^T
    rot = np.array([[c, -s], [s, c]])
    cov = rot @ np.diag([64.0, 16.0]) @ rot.T
    d = np.array([2.5, -6.0])
    expect = 10.0 * math.exp(-0.5 * d @ np.linalg.solve(cov, d))
    assert r.value(np.array(S) + d, S) == pytest.approx(expect)
    assert world(sigma_x=5.0).field.sigma_y == 5.0  # sigma_y defaults to sigma_x


def test_background_offsets_the_field_everywhere():
    plain = world().field
    w = world(background=1.5).field
    for x in ((0.0, 0.0), S, (40.0, 7.0), (500.0, 500.0)):
        assert w.value(x, S) == pytest.approx(plain.value(x, S) + 1.5)
    assert w.value((1e4, 1e4), S) == pytest.approx(1.5)


def test_second_source_superposes_at_its_offset_and_moves_with_the_main():
    w = world(amplitude=10.0, sigma_x=6.0, **{'second.amplitude': 4.0, 'second.sigma': 3.0,
                                              'second.offset': [10.0, -5.0]}).field
    for s in (S, (20.0, 30.0)):
        x2 = (s[0] + 10.0, s[1] - 5.0)
        main = 10.0 * math.exp(-125.0 / 72.0)
        assert w.value(x2, s) == pytest.approx(4.0 + main)
        x = (s[0] + 1.0, s[1] + 2.0)
        d2 = (1.0 - 10.0) ** 2 + (2.0 + 5.0) ** 2
        assert w.value(x, s) == pytest.approx(10.0 * math.exp(-5.0 / 72.0)
                                              + 4.0 * math.exp(-d2 / 18.0))
    assert world(**{'second.amplitude': 4.0}).field.second_sigma == 14.0


def test_unknown_bias_adds_to_the_known_one():
    w = world(**{'sensor.bias': 0.5})
    assert w.faults.bias == pytest.approx(0.7)
    z = readings(w, 4000)
    mean = w.field.value(S, S) + 0.7
    assert abs(z.mean() - mean) < 4 * 0.1 / math.sqrt(4000)


def test_linear_drift_after_t_seconds():
    w = world(**{'sensor.drift_rate': 0.01})
    sensor = w.sensor(0)
    assert sensor.drift(0.0) == 0.0
    assert sensor.drift(120.0) == pytest.approx(1.2)
    assert w.mean_reading(S, S, 300.0) == pytest.approx(12.0 + 0.2 + 3.0)
    z = readings(w, 6000)  # 600 s
    t = 0.1 * np.arange(6000)
    slope = np.polyfit(t, z, 1)[0]
    assert slope == pytest.approx(0.01, rel=0.01)


def test_drift_walk_variance_grows_linearly():
    """W(T) over many seeds: mean 0, variance q T; independent of the noise stream."""
    q, t_end = 0.004, 50.0
    w = world(**{'sensor.drift_walk': q})
    finals = []
    for seed in range(2000):
        sensor = w.sensor(seed)
        for k in range(1, 11):
            sensor.drift(k * t_end / 10)
        finals.append(sensor.drift(t_end))
    finals = np.array(finals)
    assert abs(finals.mean()) < 4 * math.sqrt(q * t_end / 2000)
    # chi-square 95 % band on the variance of 2000 draws is about +-6 %
    assert np.var(finals) == pytest.approx(q * t_end, rel=0.1)


def test_heavy_tailed_noise_keeps_the_variance_and_has_fat_tails():
    nu = 5.0
    w = world(**{'sensor.noise_dof': nu, 'sensor.noise_variance': 0.04})
    sensor = w.sensor(3)
    e = np.array([sensor.noise() for _ in range(200000)])
    assert np.var(e) == pytest.approx(0.04, rel=0.05)
    # Student-t excess kurtosis 6 / (nu - 4) = 6 for nu = 5; a Gaussian has 0
    assert stats.kurtosis(e) > 2.0
    gauss = world(**{'sensor.noise_variance': 0.04}).sensor(3)
    g = np.array([gauss.noise() for _ in range(200000)])
    assert abs(stats.kurtosis(g)) < 0.1
    # the scaled t quantiles: P(|e| > 3 sd) for t_5 scaled to unit variance
    scale = math.sqrt((nu - 2) / nu)
    p3 = 2 * stats.t.sf(3.0 / scale, nu)
    assert np.mean(np.abs(e) > 3 * 0.2) == pytest.approx(p3, rel=0.1)


def test_outlier_rate_and_size():
    p_out = 0.02
    w = world(**{'sensor.outlier_probability': p_out, 'sensor.outlier_scale': 1000.0})
    sensor = w.sensor(5)
    n = 100000
    e = np.array([sensor.noise() for _ in range(n)])
    assert sensor.outliers == pytest.approx(p_out * n, rel=4 / math.sqrt(p_out * n))
    # an outlier is N(0, (1000 sd)^2): beyond 20 sd unless |N| < 0.02 (1.6 %)
    big = np.abs(e) > 20 * 0.1
    assert big.sum() <= sensor.outliers
    assert big.sum() >= 0.95 * sensor.outliers
    assert np.median(np.abs(e[big])) == pytest.approx(0.6745 * 1000 * 0.1, rel=0.15)


def test_faults_leave_the_main_noise_stream_alone():
    """Outliers and heavy tails draw from a second stream: the Gaussian part is unchanged."""
    base = world().sensor(9)
    faulty = world(**{'sensor.outlier_probability': 0.5, 'sensor.drift_walk': 0.1}).sensor(9)
    a = [base.noise() for _ in range(50)]
    b = [faulty.noise() for _ in range(50)]
    same = [x == y for x, y in zip(a, b)]
    assert any(same) and not all(same)


def test_differences_name_what_is_not_the_model():
    model = field_from(resolve({'field.noise_bias': 0.2}))
    w = world(amplitude=24.0, background=1.0, sigma_y=7.0, **{'sensor.noise_dof': 4.0})
    assert w.differences(model) == ['amplitude', 'spread', 'background', 'heavy_tails']


@pytest.mark.parametrize('name,value', [
    ('truth.amplitude', -1.0), ('truth.sigma_x', math.inf), ('truth.sigma_y', -2.0),
    ('truth.orientation', math.nan), ('truth.background', -0.5),
    ('truth.second.offset', [1.0]), ('truth.second.offset', [1.0, math.nan]),
    ('truth.sensor.noise_variance', -1.0), ('truth.sensor.outlier_probability', 1.5),
    ('truth.sensor.drift_walk', -1.0), ('truth.sensor.noise_dof', 'five'),
    ('truth.sensor.bias', math.inf)])
def test_bad_truth_parameters_are_refused_with_one_line(name, value):
    with pytest.raises(ParamError) as e:
        resolve({name: value})
    assert name in str(e.value) and '\n' not in str(e.value)


@pytest.mark.parametrize('values,word', [
    ({'truth.sensor.noise_dof': 2.0}, 'truth.sensor.noise_dof'),
    ({'truth.sensor.noise_dof': 1.0}, 'truth.sensor.noise_dof'),
    ({'truth.second.amplitude': 12.0}, 'truth.second.amplitude'),
    ({'truth.amplitude': 3.0, 'truth.second.amplitude': 5.0}, 'truth.second.amplitude')])
def test_inconsistent_truth_is_refused_with_one_line(values, word):
    with pytest.raises(ValueError) as e:
        truth_from(resolve(values))
    assert word in str(e.value) and '\n' not in str(e.value)


def test_batch_refuses_a_bad_truth_with_one_line(capsys):
    rc = batch.main(['--params', 'config/paper_stationary.yaml', '--quiet',
                     '--set', 'truth.sensor.noise_dof=1.5'])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith('error:') and 'truth.sensor.noise_dof' in err
    assert len(err.splitlines()) == 1


def test_batch_measures_the_truth_and_scores_the_true_source():
    """With a weaker truth the run changes, and its metrics are against the true source."""
    base = batch.load_scenario_params('config/paper_stationary.yaml', {'sim.duration': 120.0})
    weak = batch.load_scenario_params('config/paper_stationary.yaml',
                                      {'sim.duration': 120.0, 'truth.amplitude': 6.0})
    a = batch.run_batch(base, [0])['runs'][0]
    b = batch.run_batch(weak, [0])['runs'][0]
    assert a['final_estimate'] != b['final_estimate']
    assert b['final_truth'] == [23.0, 23.0]
    assert b['terminal_error_m'] == pytest.approx(math.dist(b['final_estimate'], (23.0, 23.0)))


def test_every_truth_parameter_is_in_the_schema_with_a_neutral_default():
    names = [n for n in PARAMS if n.startswith('truth.')]
    assert len(names) == 15
    assert truth_from(resolve({})) == matching(field_from(resolve({})))


def test_world_objects_check_their_own_values():
    with pytest.raises(ValueError):
        TrueField(1.0, 0.0, 1.0)
    with pytest.raises(ValueError):
        SensorFaults(0.01, outlier_scale=-1.0)
