"""Scale-free guidance, arrival options, stop rule auto and the no-signal actions (issue 10)."""

from dataclasses import dataclass, replace
import math

import numpy as np
import pytest

from srcseek_ros.core import closed_loop
from srcseek_ros.core.directions import choose_direction, joint_lambda
from srcseek_ros.core.ekf import EstimatorConfig
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.guidance import (believed_field, CONVERGED, estimator_inputs,
                                       GuidanceConfig, judged_stationary,
                                       LoopSwitchingGuidance, measurement_range, SEEKING)
from srcseek_ros.core.params import load
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.core.unicycle import Pose2D, propagate

FIELD = GaussianField(12.0, 14.0, 0.01)
DT = 0.1


@dataclass(frozen=True)
class StubFieldEstimate:
    """What the estimator's ``field_estimate()`` returns."""

    amplitude: float
    sigma: float
    background: float = 0.0
    amplitude_sd: float = 0.0
    sigma_sd: float = 0.0
    background_sd: float = 0.0


def drive(g, seconds, pose=Pose2D(0.0, 0.0, 0.0), estimate_of=None, z_of=None):
    """Close the loop on exact kinematics; ``estimate_of(t)`` gives set_estimate kwargs."""
    events, commands = [], []
    for k in range(int(round(seconds / DT))):
        t = k * DT
        if estimate_of is not None:
            g.set_estimate(**estimate_of(t))
        command = g.step(t, pose, DT)
        events.extend(command.events)
        commands.append(command)
        g.observe(z_of(pose) if z_of is not None else 0.0)
        pose = propagate(pose, command.v, command.omega, DT)
    return events, pose, commands


def zigzag(**kw):
    base = {'strategy': 'est', 'switching': 'zigzag', 'stop_rule': 'never'}
    base.update(kw)
    return GuidanceConfig(**base)


# -- scale-free lambda --------------------------------------------------------------------
def test_scaled_lambda_is_the_text_reading_with_c_s_squared():
    assert joint_lambda(60.0, 1.0, 'scaled', 14.0) == pytest.approx(196.0 / 256.0)
    assert joint_lambda(60.0, 196.0, 'text') == joint_lambda(60.0, 1.0, 'scaled', 14.0)


@pytest.mark.parametrize('k', [0.1, 3.0, 20.0])
def test_scaled_lambda_and_direction_do_not_change_with_the_problem_scale(k):
    """Every length times k (tr P times k^2): the same lambda and the same direction."""
    lam = joint_lambda(60.0, 0.5, 'scaled', 14.0)
    assert joint_lambda(60.0 * k * k, 0.5, 'scaled', 14.0 * k) == pytest.approx(lam)
    field = GaussianField(12.0, 14.0 * k, 0.01)
    x, s_hat = (3.0 * k, 1.0 * k), (20.0 * k, 9.0 * k)
    for info in ('paper', 'd_optimal'):
        a = choose_direction('joint', FIELD, (3.0, 1.0), (20.0, 9.0), 60.0, 0.5, 'scaled',
                             info_direction=info, covariance=np.diag([40.0, 20.0]),
                             scale=14.0)
        b = choose_direction('joint', field, x, s_hat, 60.0 * k * k, 0.5, 'scaled',
                             info_direction=info, covariance=np.diag([40.0, 20.0]) * k * k,
                             scale=14.0 * k)
        assert b.lam == pytest.approx(a.lam)
        assert b.vector == pytest.approx(a.vector, abs=1e-9)


def test_guidance_scale_is_the_estimated_spread_or_the_loop_radius():
    g = LoopSwitchingGuidance(FIELD, GuidanceConfig())
    assert g.scale == 14.0
    g.set_estimate((1.0, 2.0), 3.0, field=StubFieldEstimate(30.0, 5.0, 1.0))
    assert g.scale == 5.0
    assert believed_field(FIELD, g.field_estimate) == GaussianField(30.0, 5.0, 0.01, 1.0)
    r = LoopSwitchingGuidance(FIELD, GuidanceConfig(speed=0.5, turn_rate=0.25,
                                                    scale='loop_radius'))
    assert r.scale == 2.0


def test_a_field_estimate_moves_the_sigma_circle_of_d_info():
    """10 m out: inside the configured sigma (14 m, go out), outside an estimated 5 m (in)."""
    cfg = GuidanceConfig(strategy='info', switching='zigzag', stop_rule='never',
                         initial_loop='arc')
    for field, sign in ((None, -1.0), (StubFieldEstimate(12.0, 5.0), 1.0)):
        g = LoopSwitchingGuidance(FIELD, cfg)
        g.set_estimate((10.0, 0.0), 1.0, field=field)
        event = g.step(0.0, Pose2D(0.0, 0.0, 0.0), DT).events[0]
        assert event.direction == pytest.approx((sign, 0.0))


def test_set_estimate_rejects_a_nonsense_field_or_signal():
    g = LoopSwitchingGuidance(FIELD)
    with pytest.raises(ValueError, match='sigma'):
        g.set_estimate((0.0, 0.0), 1.0, field=StubFieldEstimate(12.0, 0.0))
    with pytest.raises(ValueError, match='signal'):
        g.set_estimate((0.0, 0.0), 1.0, signal='loud')
    assert g.estimate is None


# -- arrival: initial arc, adaptive zigzag -------------------------------------------------
@pytest.mark.parametrize('arc_deg', [0.0, 90.0])
def test_initial_arc_switches_after_the_configured_turn(arc_deg):
    g = LoopSwitchingGuidance(FIELD, zigzag(initial_loop='arc', initial_arc_deg=arc_deg))
    events, _, _ = drive(g, 5.0, estimate_of=lambda t: {'position': (0.0, 50.0), 'trace_p': 1.0})
    assert events[0].time == pytest.approx(math.radians(arc_deg) / 0.6, abs=1e-9)
    assert g.state == SEEKING


def test_initial_arc_waits_for_the_first_estimate():
    g = LoopSwitchingGuidance(FIELD, zigzag(initial_loop='arc'))
    _, pose, _ = drive(g, 1.0)
    assert g.loop == 0
    events, _, _ = drive(g, 0.2, pose=pose,
                         estimate_of=lambda t: {'position': (0.0, 50.0), 'trace_p': 1.0})
    assert len(events) == 1 and events[0].direction == pytest.approx((0.0, 1.0), abs=0.05)


def test_full_initial_loop_is_unchanged_by_the_new_options():
    g = LoopSwitchingGuidance(FIELD, zigzag())
    events, _, _ = drive(g, 12.0, estimate_of=lambda t: {'position': (0.0, 50.0), 'trace_p': 1.0},
                         z_of=lambda p: -p.y)   # the highest reading at the start
    assert events[0].time == pytest.approx(2.0 * math.pi / 0.6, abs=DT)


def test_adaptive_zigzag_narrows_with_confidence_between_its_bounds():
    cfg = zigzag(zigzag_width='adaptive', zigzag_min_deg=15.0, zigzag_angle_deg=60.0,
                 zigzag_c=1.0)
    g = LoopSwitchingGuidance(FIELD, cfg)
    angles = [math.degrees(g.zigzag_angle(tr)) for tr in (0.0, 14.0 ** 2, 1e15)]
    assert angles == pytest.approx([15.0, 37.5, 60.0], abs=1e-6)
    assert math.degrees(LoopSwitchingGuidance(FIELD, zigzag()).zigzag_angle(0.0)) == pytest.approx(
        60.0)
    # the planned turn of a switching point is |alpha| + that angle
    g2 = LoopSwitchingGuidance(FIELD, replace(cfg, initial_loop='arc'))
    g2.set_estimate((0.0, 50.0), 14.0 ** 2)
    event = g2.step(0.0, Pose2D(0.0, 0.0, 0.0), DT).events[0]
    assert event.planned_turn == pytest.approx(math.pi / 2 + math.radians(37.5))


# -- stop rule auto -------------------------------------------------------------------------
def test_judged_stationary_from_a_bank_probability_or_an_insignificant_velocity():
    small = np.eye(2) * 1e-4
    assert judged_stationary(0.95)
    assert not judged_stationary(0.5, velocity=(0.0, 0.0), velocity_cov=small)
    assert judged_stationary(None, (0.005, 0.0), small)          # 0.5 sd, 5 mm/s
    assert not judged_stationary(None, (0.05, 0.0), small)       # 5 sd
    assert not judged_stationary(None, (0.03, 0.0), np.eye(2))   # insignificant but fast
    assert not judged_stationary(None, None, None)               # nothing to judge by
    assert not judged_stationary(None, (math.nan, 0.0), small)
    assert not judged_stationary(None, (0.0, 0.0), np.zeros((2, 2)))


def _auto_run(velocity, velocity_cov, probability=None, peak=(3.0, 0.0)):
    g = LoopSwitchingGuidance(FIELD, zigzag(stop_rule='auto', stop_patience=2))
    peak = np.array(peak)

    def est(t):
        return {'position': tuple(peak), 'trace_p': 0.5, 'velocity': velocity,
                'velocity_cov': velocity_cov, 'stationary_probability': probability}
    events, _, _ = drive(g, 200.0, estimate_of=est,
                         z_of=lambda p: 12.0 - 0.0 * p.x)   # flat: no new best loop mean
    return g, events


def test_stop_rule_auto_stops_on_a_source_judged_stationary():
    g, _ = _auto_run((0.0, 0.0), np.eye(2) * 1e-4)
    assert g.state == CONVERGED
    assert 'no new best' in g.stop_reason
    g, _ = _auto_run(None, None, probability=0.99)
    assert g.state == CONVERGED


def test_stop_rule_auto_stops_only_where_the_estimate_is():
    """
    Loop means that stop improving far from the estimate are not a found source.

    (A field weaker than the prior: the estimate runs away, the agent mills about 10-20 m
    from the source, and the loop means stop improving there; amplitude x0.5 stopped 3 of
    5 seeds 12-17 m out before this test.)
    """
    g, events = _auto_run(None, None, probability=0.99, peak=(300.0, 0.0))
    assert g.state == SEEKING and g.stop_reason == ''
    assert len(events) > 10
    assert all(math.dist(ev.position, ev.estimate) > g.config.stop_radius * g.scale
               for ev in events)
    g, events = _auto_run(None, None, probability=0.99)
    assert g.state == CONVERGED
    ev = g.converging_event
    assert math.dist(ev.position, ev.estimate) <= 0.25 * 14.0
    with pytest.raises(ValueError, match='stop_radius'):
        GuidanceConfig(stop_radius=0.0)


@pytest.mark.parametrize('velocity, cov, prob', [((0.1, 0.0), np.eye(2) * 1e-4, None),
                                                 (None, None, None),
                                                 (None, None, 0.2)])
def test_stop_rule_auto_keeps_tracking_a_moving_or_unjudged_source(velocity, cov, prob):
    g, events = _auto_run(velocity, cov, prob)
    assert g.state == SEEKING
    assert g.stop_reason == ''
    assert len(events) > 10


# -- nothing observable ---------------------------------------------------------------------
def _runaway(signal):
    """Return an estimate stream running away (to -x) at 100 m/s from the prior (30, 0)."""
    return lambda t: {'position': (30.0 - 100.0 * t if t > 0 else 30.0, 0.0), 'trace_p': 50.0,
                      'signal': signal}


def test_no_signal_explore_heads_for_the_prior_mean_not_the_runaway_estimate():
    g = LoopSwitchingGuidance(FIELD, zigzag(on_no_signal='explore', initial_loop='arc'))
    events, pose, _ = drive(g, 30.0, estimate_of=_runaway('none'))
    assert len(events) > 3
    assert all(math.hypot(e.position[0] - 30.0, e.position[1]) > 14.0 for e in events)
    assert all(e.direction[0] > 0.99 for e in events)
    assert pose.x > 10.0
    # widest zigzag while exploring
    assert events[1].planned_turn == pytest.approx(abs(events[1].alpha) + math.radians(60.0))


def test_no_signal_explore_is_a_widening_search_about_the_prior_mean():
    """Legs out of the prior mean, each on a new bearing and further out; never the estimate."""
    g = LoopSwitchingGuidance(FIELD, zigzag(on_no_signal='explore', initial_loop='arc'))
    _, _, _ = drive(g, 600.0, estimate_of=_runaway('none'))
    assert g._explore_leg >= 3
    g2 = LoopSwitchingGuidance(FIELD, zigzag(on_no_signal='explore', initial_loop='arc'))
    pose, far, bearings = Pose2D(0.0, 0.0, 0.0), [], set()
    for k in range(6000):
        g2.set_estimate(**_runaway('none')(k * DT))
        command = g2.step(k * DT, pose, DT)
        pose = propagate(pose, command.v, command.omega, DT)
        r = math.hypot(pose.x - 30.0, pose.y)
        far.append(r)
        if r > 14.0:
            bearings.add(round(math.degrees(math.atan2(pose.y, pose.x - 30.0)) / 30.0))
    assert max(far) > 3 * 14.0                      # it widens
    assert max(far) < (g2._explore_leg + 1) * 14.0 + 10.0   # bounded by the current leg
    assert len(bearings) >= 4                        # in several directions
    assert pose.x > -20.0                            # not after the estimate (at -60 km)


def test_no_signal_chase_follows_the_estimate_as_before():
    g = LoopSwitchingGuidance(FIELD, zigzag(initial_loop='arc'))
    events, pose, _ = drive(g, 60.0, estimate_of=_runaway('none'))
    assert events[-1].direction[0] < -0.99
    assert pose.x < 0.0


def test_no_signal_hold_commands_zero_until_a_signal_returns():
    g = LoopSwitchingGuidance(FIELD, zigzag(on_no_signal='hold', initial_loop='arc'))

    def est(t):
        return {'position': (30.0, 0.0), 'trace_p': 50.0,
                'signal': 'none' if t < 5.0 else 'weak'}
    _, pose, commands = drive(g, 10.0, estimate_of=est)
    assert all(c.v == 0.0 and c.omega == 0.0 for c in commands[:50])
    assert all(c.v == 0.6 for c in commands[51:])
    assert pose.x > 2.0


# -- closed loop ----------------------------------------------------------------------------
def test_estimator_inputs_of_a_position_only_estimator_leave_the_rest_absent():
    class PositionOnly:
        """An estimator with nothing but a position estimate."""

        position_covariance = np.eye(2) * 30.0

        def position_xy(self):
            return (15.0, 15.0)

        def trace_position_covariance(self):
            return 60.0

    got = estimator_inputs(PositionOnly())
    assert got['position'] == (15.0, 15.0) and got['trace_p'] == 60.0
    assert got['covariance'] == pytest.approx(np.eye(2) * 30.0)
    for key in ('field', 'velocity', 'velocity_cov', 'stationary_probability', 'signal'):
        assert got[key] is None
    # the package's EKF with a known field: its field estimate is the configured model
    ekf = make_estimator(FIELD, EstimatorConfig(), 0)
    field = estimator_inputs(ekf)['field']
    assert (field.amplitude, field.sigma, field.background) == (12.0, 14.0, 0.0)
    assert field.amplitude_sd == field.sigma_sd == field.background_sd == 0.0


@pytest.mark.parametrize('case', ['stationary', 'straight'])
def test_scale_free_file_reaches_the_source_with_either_prior(case):
    """
    One set of scale-free options, P0 = 30 and 400 m^2, joint + d_optimal: arrives.

    (The EKF's covariance collapses within seconds, so the adaptive zigzag would narrow at
    once and starve it of lateral excitation: measured, README; not used with the EKF.)
    """
    p = load(f'config/paper_{case}.yaml')
    p.update({'guidance.lambda_mode': 'scaled', 'guidance.lambda_c': 1.0,
              'guidance.info_direction': 'd_optimal', 'guidance.initial_loop': 'arc'})
    for p0 in (30.0, 400.0):
        p['estimator.initial_variance'] = p0
        out = closed_loop.run(scenario_from(p), seed=3, duration=300.0)
        assert out['time_to_2m_s'] is not None, p0
        assert out['time_to_2m_s'] < 2.0 * 32.53 / 0.6


class StubBankEstimator:
    """The estimator interface of issue 10: field, velocity, stationary probability, signal."""

    position_covariance = np.diag([1.0, 2.0])

    def position_xy(self):
        return (4.0, 5.0)

    def trace_position_covariance(self):
        return 3.0

    def field_estimate(self):
        return StubFieldEstimate(20.0, 7.0, 0.5, 1.0, 0.5, 0.1)

    def velocity(self):
        return np.array([0.001, 0.0])

    def velocity_covariance(self):
        return np.eye(2) * 1e-4

    def stationary_probability(self):
        return 0.97

    def signal_state(self):
        return 'ok'


def test_estimator_inputs_pass_the_whole_estimate_to_guidance():
    g = LoopSwitchingGuidance(FIELD, GuidanceConfig(stop_rule='auto'))
    g.set_estimate(**estimator_inputs(StubBankEstimator()))
    assert g.estimate == (4.0, 5.0) and g.trace_p == 3.0
    assert g.covariance == pytest.approx(np.diag([1.0, 2.0]))
    assert g.scale == 7.0 and g.signal == 'ok'
    assert g.stationary_probability == 0.97 and g.judged_stationary()


def test_measurement_range_follows_the_field_estimate():
    """A field twice the prior is not refused for being strong; without one: the model's."""
    assert measurement_range(FIELD, None, 20.0) == pytest.approx((-2.0, 14.0))
    lo, hi = measurement_range(FIELD, StubFieldEstimate(24.0, 14.0, 1.0, 2.0, 0.0, 0.5), 20.0)
    assert (lo, hi) == pytest.approx((-2.5, 1.0 + 1.5 + 24.0 + 6.0 + 2.0))
    assert measurement_range(FIELD, StubFieldEstimate(24.0, 14.0), 0.0) == (-math.inf,
                                                                            math.inf)
