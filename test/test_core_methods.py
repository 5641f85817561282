"""The peer seekers on closed-form inputs: their laws, their bounds, their bad parameters."""

import math

import numpy as np
import pytest

from srcseek_ros.core import closed_loop
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.guidance import GuidanceConfig, LoopSwitchingGuidance
from srcseek_ros.core.methods import make_method, METHODS, PeerConfigs
from srcseek_ros.core.methods.esc import EscConfig, ExtremumSeeking
from srcseek_ros.core.methods.fim_gradient import (FimGradient, FimGradientConfig,
                                                   reference_direction)
from srcseek_ros.core.methods.gdts import (fit_gradient, GdtsConfig,
                                           GradientDirectionTurnSwitching)
from srcseek_ros.core.methods.mts import MaximaTurnSwitching, MtsConfig
from srcseek_ros.core.params import ParamError, PARAMS, resolve
from srcseek_ros.core.scenario import Scenario, scenario_from
from srcseek_ros.core.unicycle import Pose2D, propagate

FIELD = GaussianField(12.0, 14.0, 0.01)
DT = 0.1
U = W = 0.6
TWO_PI = 2.0 * math.pi


def drive(method, seconds, z_of, pose=Pose2D(0.0, 0.0, 0.0), estimate=None):
    """Close the loop on exact kinematics, checking the bounds each tick."""
    events, poses = [], [pose]
    for k in range(int(round(seconds / DT))):
        if estimate is not None:
            method.set_estimate(estimate, 0.5)
        command = method.step(k * DT, pose, DT)
        events.extend(command.events)
        assert abs(command.omega) <= W + 1e-12
        assert command.v == pytest.approx(U) or (command.v == 0.0 and method.converged)
        method.observe(z_of(pose))
        pose = propagate(pose, command.v, command.omega, DT)
        poses.append(pose)
    return events, pose, poses


def test_mts_switches_at_the_maximum_of_a_loop():
    peak = np.array([0.0, 2.0])  # the top of the first (left-turning, radius 1 m) circle
    mts = MaximaTurnSwitching(MtsConfig(smoothing_samples=1, stop_patience=0))
    events, _, _ = drive(mts, 40.0, lambda p: -math.hypot(p.x - peak[0], p.y - peak[1]))
    first = events[0]
    assert np.linalg.norm(np.array(first.position) - peak) < U * DT
    # after one full circle and the way round to the maximum again (half a turn)
    assert first.time == pytest.approx(3.0 * math.pi / W, abs=DT)
    assert first.turn_sign == -1
    # the second loop (turning right from the peak, centre (1, 2)) ends at its own maximum
    # for a field rising along +x: its rightmost point (2, 2)
    mts2 = MaximaTurnSwitching(MtsConfig(smoothing_samples=1, stop_patience=0))
    events, _, _ = drive(mts2, 80.0, lambda p: p.x if p.y > 0.5 else -math.hypot(
        p.x - peak[0], p.y - peak[1]))
    assert len(events) >= 2


def test_mts_smoothing_keeps_the_maximum_and_stops_without_progress():
    mts = MaximaTurnSwitching(MtsConfig(smoothing_samples=5, stop_patience=2))
    rng = np.random.default_rng(0)
    events, _, _ = drive(mts, 300.0, lambda p: 1.0 + 0.001 * rng.standard_normal())
    assert mts.converged and 'no new best' in mts.stop_reason
    assert len(events) >= 2


def drive_late(method, seconds, delay_ticks, source=(12.0, 9.0), seed=3):
    """
    Close the loop with each stamped reading delivered ``delay_ticks`` ticks late.

    The readings are those of a noisy Gaussian field, seeded, so every delay sees the same
    readings at the same stamps; returns the switching points.
    """
    rng = np.random.default_rng(seed)
    pose, events, queue = Pose2D(0.0, 0.0, 0.3), [], []
    for k in range(int(round(seconds / DT))):
        t = k * DT
        command = method.step(t, pose, DT)
        events.extend(command.events)
        if method.converged:
            break
        queue.append((FIELD.value(pose.xy, source) + 0.1 * rng.standard_normal(), t))
        while queue and k - round(queue[0][1] / DT) >= delay_ticks:
            method.observe(*queue.pop(0))
        pose = propagate(pose, command.v, command.omega, DT)
    return events


@pytest.mark.parametrize('make', [
    lambda: MaximaTurnSwitching(MtsConfig(smoothing_samples=5, stop_patience=0)),
    lambda: MaximaTurnSwitching(MtsConfig(smoothing_samples=11, stop_patience=3)),
    lambda: GradientDirectionTurnSwitching(GdtsConfig(stop_patience=0)),
    lambda: GradientDirectionTurnSwitching(GdtsConfig(stop_patience=2))])
def test_late_readings_give_the_same_switch_stamps(make):
    """Readings 0-5 ticks late (within ``reading_lag`` 0.5 s): the same switching points."""
    runs = [drive_late(make(), 240.0, d) for d in range(6)]
    first = [(ev.time, ev.position, ev.direction) for ev in runs[0]]
    assert len(first) >= 4
    for d, events in enumerate(runs[1:], start=1):
        assert [(ev.time, ev.position, ev.direction) for ev in events] == first, d


def test_late_readings_beyond_the_lag_change_the_switches():
    """The lag is the budget: readings 10 ticks late (1 s > 0.5 s) are not the batch's."""
    make = lambda: GradientDirectionTurnSwitching(GdtsConfig(stop_patience=0))  # noqa: E731
    on_time = [ev.time for ev in drive_late(make(), 240.0, 0)]
    assert [ev.time for ev in drive_late(make(), 240.0, 10)] != on_time


def test_mts_goes_round_again_when_the_maximum_is_known_too_late():
    """A maximum right at the loop's start: switch at that point, one circle later."""
    start = Pose2D(0.0, 0.0, 0.0)   # left circle centred (0, 1); field peaks just ahead
    mts = MaximaTurnSwitching(MtsConfig(smoothing_samples=1, stop_patience=0,
                                        reading_lag=0.5))
    events, _, _ = drive(mts, 40.0, lambda p: -math.hypot(p.x - 0.05, p.y), pose=start)
    first = events[0]
    assert mts.extra_rounds == 1
    assert math.hypot(first.position[0] - 0.05, first.position[1]) < U * DT
    assert first.time == pytest.approx((2.0 * TWO_PI + 0.05) / W, abs=DT)


def test_gdts_fit_recovers_a_known_gradient():
    rng = np.random.default_rng(1)
    xy = rng.uniform(-1.0, 1.0, (50, 2)) + (10.0, -4.0)
    g = np.array([0.3, -0.7])
    z = 5.0 + xy @ g
    assert fit_gradient(xy, z) == pytest.approx(g, abs=1e-9)
    assert fit_gradient([(0, 0), (1, 1), (2, 2)], [1, 2, 3]) is None   # collinear


def test_gdts_running_fit_equals_least_squares_on_a_loop():
    g = np.array([0.2, 0.1])
    gd = GradientDirectionTurnSwitching(GdtsConfig(stop_patience=0, min_samples=10))
    drive(gd, 5.0, lambda p: 3.0 + g[0] * p.x + g[1] * p.y)
    assert gd._fit() == pytest.approx(g, rel=1e-6)


def test_gdts_heads_up_a_linear_field():
    g = np.array([0.0, 1.0])
    gd = GradientDirectionTurnSwitching(GdtsConfig(stop_patience=0))
    events, pose, _ = drive(gd, 200.0, lambda p: g @ (p.x, p.y))
    assert len(events) >= 5
    assert all(abs(ev.direction[1] - 1.0) < 1e-6 for ev in events[1:])
    assert pose.y > 30.0 and abs(pose.x) < 10.0


def test_esc_averaged_heading_climbs_a_linear_field():
    esc = ExtremumSeeking(EscConfig(dither_amplitude=1.0, dither_frequency=0.5, gain=10.0,
                                    highpass_cutoff=0.1))
    for yaw in (0.0, 1.5, 3.0, -1.5):
        esc.reset()
        _, pose, _ = drive(esc, 300.0, lambda p: 0.1 * p.x, pose=Pose2D(0.0, 0.0, yaw))
        assert pose.x > 40.0                      # up the slope whatever the start heading
        assert pose.x > abs(pose.y)


def test_esc_law_and_saturation():
    esc = ExtremumSeeking(EscConfig(dither_amplitude=0.2, dither_frequency=2.0, gain=3.0))
    esc.xi = 0.02
    t = 0.3
    expected = 0.2 * 2.0 * math.cos(2.0 * t) + 3.0 * 0.02 * math.sin(2.0 * t)
    assert esc.turn_rate_at(t) == pytest.approx(expected)
    cfg = EscConfig(dither_amplitude=0.5, dither_frequency=2.0, gain=3.0)
    esc = ExtremumSeeking(cfg)
    assert esc.turn_rate_at(0.0) == pytest.approx(0.6)    # a w = 1.0 saturated at the bound
    esc.xi = -1e3
    assert abs(esc.turn_rate_at(0.7)) == pytest.approx(cfg.turn_rate)


def test_fim_gradient_direction_matches_a_numeric_gradient():
    x, s = (3.0, -2.0), (10.0, 5.0)
    eps = 1e-6
    num = np.array([(FIELD.fisher_trace((x[0] + eps, x[1]), s)
                     - FIELD.fisher_trace((x[0] - eps, x[1]), s)) / (2 * eps),
                    (FIELD.fisher_trace((x[0], x[1] + eps), s)
                     - FIELD.fisher_trace((x[0], x[1] - eps), s)) / (2 * eps)])
    d = reference_direction(FIELD, x, s, 0.0)
    assert d == pytest.approx(num / np.linalg.norm(num), abs=1e-6)
    # with the approach term, towards the estimate once beta dominates
    d = reference_direction(FIELD, (9.0, 5.0), s, 1e6)
    assert d == pytest.approx([1.0, 0.0], abs=1e-5)


def test_fim_gradient_reference_is_radial_for_every_weight():
    """Why the law starves its own EKF: both terms point along the line to the estimate."""
    rng = np.random.default_rng(4)
    s_hat = (23.0, 23.0)
    for beta in (0.0, 0.5, 1.5, 3.0):
        for x in rng.uniform(-20.0, 60.0, (20, 2)):
            d = reference_direction(FIELD, tuple(x), s_hat, beta)
            r = np.subtract(s_hat, x)
            assert abs(d[0] * r[1] - d[1] * r[0]) / np.linalg.norm(r) < 1e-9


def test_fim_gradient_tracks_its_reference_within_bounds():
    fim = FimGradient(FIELD, FimGradientConfig(approach_weight=2.0, heading_gain=1.0,
                                               stop_radius=1.0, stop_trace_p=1.0))
    _, pose, _ = drive(fim, 200.0, lambda p: 0.0, estimate=(20.0, 10.0))
    assert fim.converged
    assert math.hypot(pose.x - 20.0, pose.y - 10.0) <= 1.0 + U * DT


@pytest.mark.parametrize('make, message', [
    (lambda: MtsConfig(smoothing_samples=0), 'mts smoothing_samples'),
    (lambda: GdtsConfig(min_samples=2), 'gdts min_samples'),
    (lambda: MtsConfig(reading_lag=-0.1), 'mts reading_lag'),
    (lambda: GdtsConfig(reading_lag=math.inf), 'gdts reading_lag'),
    (lambda: EscConfig(dither_frequency=0.0), 'esc dither_frequency'),
    (lambda: EscConfig(reading='sqrt'), 'esc reading'),
    (lambda: FimGradientConfig(heading_gain=-1.0), 'fim_gradient heading_gain'),
])
def test_bad_core_parameters_raise_one_line(make, message):
    with pytest.raises(ValueError) as e:
        make()
    assert str(e.value).startswith(message) and '\n' not in str(e.value)


@pytest.mark.parametrize('name, value', [
    ('guidance.method', 'spiral'), ('esc.gain', -1.0), ('esc.highpass_cutoff', 0.0),
    ('mts.stop_patience', -1), ('gdts.min_turn_deg', 400.0),
    ('fim_gradient.approach_weight', -0.5)])
def test_bad_schema_values_rejected_with_one_line(name, value):
    with pytest.raises(ParamError) as e:
        resolve({name: value})
    assert name in str(e.value) and '\n' not in str(e.value)


def test_every_peer_parameter_is_described_and_bounded():
    for name, spec in PARAMS.items():
        if name.split('.')[0] in ('mts', 'gdts', 'esc', 'fim_gradient'):
            assert spec.description
            assert spec.choices is not None or (spec.minimum is not None
                                                and spec.maximum is not None)


def test_factory_builds_every_method_within_the_bounds():
    cfg = GuidanceConfig(speed=0.4, turn_rate=0.3)
    for name in METHODS:
        m = make_method(name, FIELD, cfg, PeerConfigs())
        assert (m.config.speed, m.config.turn_rate) == (0.4, 0.3)
    assert isinstance(make_method('switched_turn', FIELD, cfg), LoopSwitchingGuidance)
    with pytest.raises(ValueError, match='guidance method must be one of'):
        make_method('spiral', FIELD, cfg)


@pytest.mark.parametrize('method', ['mts', 'gdts', 'esc', 'fim_gradient'])
def test_closed_loop_runs_every_peer_with_its_metrics(method):
    p = resolve({'guidance.method': method, 'sim.duration': 60.0})
    sc = scenario_from(p)
    assert isinstance(sc, Scenario) and sc.method == method
    r = closed_loop.run(sc, seed=0)
    assert r['method'] == method
    assert r['max_abs_omega_rad_s'] <= p['agent.turn_rate'] + 1e-12
    assert r['max_omega_change_rad_s'] <= 2 * p['agent.turn_rate'] + 1e-12
    assert (r['terminal_error_m'] is None) == (method != 'fim_gradient')


def test_tuned_file_equals_the_schema_defaults():
    from pathlib import Path
    from srcseek_ros.core.params import read_params_file
    path = Path(__file__).resolve().parent.parent / 'config' / 'peers_tuned.yaml'
    tuned = read_params_file(str(path))
    peers = {n for n in PARAMS if n.split('.')[0] in ('mts', 'gdts', 'esc', 'fim_gradient')}
    assert set(tuned) == peers
    for name, value in tuned.items():
        assert PARAMS[name].check(value) == PARAMS[name].default, name
