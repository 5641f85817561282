"""Stopping where the source is: the readings' level test (Session 18)."""

import math
from pathlib import Path

import pytest

from srcseek_ros.batch import load_scenario_params
from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import FieldEstimate
from srcseek_ros.core.guidance import (CONVERGED, GuidanceConfig, LoopSwitchingGuidance,
                                       SEEKING)
from srcseek_ros.core.params import ParamError
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.core.unicycle import Pose2D, propagate

CONFIG = Path(__file__).resolve().parents[1] / 'config'
UNKNOWN = str(CONFIG / 'unknown_field.yaml')
FIELD = GaussianField(12.0, 14.0, 0.01)
DT = 0.1


def _config(**kw):
    base = {'strategy': 'est', 'switching': 'zigzag', 'stop_rule': 'auto', 'stop_patience': 2,
            'found_slope_chi2': 13.8, 'found_radius': 2.0, 'found_level_sigma': 3.0}
    base.update(kw)
    return GuidanceConfig(**base)


def _drive(g, seconds, z_of_t, estimate=(1.0, 0.0)):
    """Circle at the estimate; readings flat in space (no slope), ``z_of_t`` in time."""
    pose = Pose2D(0.0, 0.0, 0.0)
    for k in range(int(round(seconds / DT))):
        t = k * DT
        g.set_estimate(estimate, 0.5, stationary_probability=0.99)
        command = g.step(t, pose, DT)
        if g.state == CONVERGED:
            return t
        g.observe(z_of_t(t), t)
        pose = propagate(pose, command.v, command.omega, DT)
    return None


def _allowed(field, config):
    """Return A (1 - exp(-(d^2 + rho^2) / (2 sigma^2))), d = found_radius loop radii."""
    rho = config.speed / config.turn_rate
    r2 = (config.found_radius ** 2 + 1.0) * rho ** 2
    return field.amplitude * (1.0 - math.exp(-r2 / (2.0 * field.sigma ** 2)))


@pytest.mark.parametrize('drop, refused', [(0.6, True), (0.05, False)])
def test_a_stop_is_refused_where_the_level_fell_from_the_best(drop, refused):
    """The readings rose to 3.0 over 30 s (a peak passed); it circles where they read less."""
    def z(t):
        return 2.0 + t / 30.0 if t < 30.0 else 3.0 - drop

    g = LoopSwitchingGuidance(FIELD, _config(found_slope_chi2=0.0))   # the level alone
    stopped = _drive(g, 200.0, z)
    if refused:
        assert stopped is None and g.state == SEEKING and g.level_refusals > 0
    else:
        assert stopped is not None and g.level_refusals == 0
    # the test off: both stop
    g = LoopSwitchingGuidance(FIELD, _config(found_slope_chi2=0.0, found_level_sigma=0.0))
    assert _drive(g, 200.0, z) is not None and g.level_refusals == 0


def test_the_threshold_is_the_peak_drop_within_found_radius_plus_k_standard_errors():
    """Against the closed form, with the believed field (the estimate), not the configured."""
    cfg = _config()
    g = LoopSwitchingGuidance(FIELD, cfg)
    believed = FieldEstimate(amplitude=3.0, sigma=20.0, background=-0.5)
    g.set_estimate((0.0, 0.0), 0.5, field=believed, stationary_probability=0.99)
    n_best, n_last = 40, 25
    se = math.sqrt(FIELD.noise_variance * (1.0 / n_best + 1.0 / n_last))
    threshold = _allowed(believed, cfg) + 3.0 * se
    g._best_loop_mean, g._best_loop_n, g._last_loop_n = 2.9, n_best, n_last
    g._last_loop_mean = 2.9 - threshold * 0.999
    assert not g.level_refutes()
    g._last_loop_mean = 2.9 - threshold * 1.001
    assert g.level_refutes()
    # the configured field (A 12, sigma 14) would allow a drop four times as large
    assert _allowed(FIELD, cfg) > 4.0 * _allowed(believed, cfg)
    # an anisotropic estimate: its steepest axis, sigma^2 exp(-rho), allows more
    g.set_estimate((0.0, 0.0), 0.5, stationary_probability=0.99,
                   field=FieldEstimate(amplitude=3.0, sigma=20.0, background=-0.5,
                                       anisotropy=(0.3, 0.4)))
    assert not g.level_refutes()


def test_nothing_is_refused_before_a_loop_closed():
    g = LoopSwitchingGuidance(FIELD, _config())
    assert not g.level_refutes()


@pytest.mark.parametrize('value', [-1.0, math.nan, math.inf, 101.0])
def test_bad_level_settings_refused(value):
    with pytest.raises(ValueError, match='found_level_sigma'):
        GuidanceConfig(found_level_sigma=value)


def test_bad_level_parameter_refused_in_one_line():
    with pytest.raises(ParamError) as err:
        load_scenario_params(UNKNOWN, {'guidance.found_level_sigma': -1.0})
    message = str(err.value)
    assert 'guidance.found_level_sigma=-1.0 is not allowed' in message and '\n' not in message


def test_amplitude_x025_seed_53_no_longer_stops_away_from_the_source():
    """
    The turning members with switch rate 0.003 stopped it 4.6 m out at 88.5 s.

    The agent read 3.0 passing the source at 70 s, then circled an estimate 6 m off where
    it read 2.75: no significant slope across two loops, a level clearly fallen.
    """
    cell = next(c for c in mismatch.CELLS if c.key == 'amplitude_x0.25')
    p = mismatch.cell_params(CONFIG, UNKNOWN, 'stationary', cell, 'extended')
    p.update({'estimator.bank_turn_rate': 0.01, 'estimator.bank_switch_rate': 0.003,
              'guidance.found_level_sigma': 0.0, 'guidance.resume_sigma': 0.0})
    before = closed_loop.run(scenario_from(p), seed=53)
    assert before['stopped_early'] and before['final_distance_m'] > 4.0
    p['guidance.found_level_sigma'] = 3.0
    after = closed_loop.run(scenario_from(p), seed=53)
    assert after['stopped_early'] and after['final_distance_m'] <= 2.0
