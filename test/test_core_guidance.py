"""Loop-switching geometry, initial loop, stopping rules and robustness of the guidance."""

import math

import numpy as np
import pytest

from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.guidance import (CONVERGED, GuidanceConfig, INITIAL_LOOP,
                                       LoopSwitchingGuidance, SEEKING)
from srcseek_ros.core.unicycle import Pose2D, propagate, wrap_angle

FIELD = GaussianField(12.0, 14.0, 0.01)
DT = 0.1
U = 0.6
W = 0.6
RADIUS = U / W


def far_target(angle: float, distance: float = 1e7):
    """Return an estimate so far away that d_est is the same everywhere nearby."""
    return (distance * math.cos(angle), distance * math.sin(angle))


def drive(guidance, seconds, pose=Pose2D(0.0, 0.0, 0.0), z_of=None, estimate=None,
          dt=DT):
    """Close the loop on exact unicycle kinematics; return (events, final pose, poses)."""
    events, poses = [], [pose]
    if estimate is not None:
        guidance.set_estimate(estimate, 1.0)
    for k in range(int(round(seconds / dt))):
        command = guidance.step(k * dt, pose, dt)
        events.extend(command.events)
        assert abs(command.omega) <= guidance.config.turn_rate + 1e-12
        assert 0.0 <= command.v <= guidance.config.speed + 1e-12
        guidance.observe(z_of(pose) if z_of is not None else 0.0)
        pose = propagate(pose, command.v, command.omega, dt)
        poses.append(pose)
    return events, pose, poses


def literal(**kw):
    return GuidanceConfig(strategy='est', switching='literal', stop_rule='never', **kw)


def test_initial_loop_ends_at_the_measured_maximum():
    peak = np.array([0.0, 2.0 * RADIUS])   # the top of the first (left-turning) circle
    g = LoopSwitchingGuidance(FIELD, literal())
    events, _, _ = drive(g, 30.0, z_of=lambda p: -math.hypot(p.x - peak[0], p.y - peak[1]),
                         estimate=far_target(0.3))
    first = events[0]
    assert first.loop == 1
    assert np.linalg.norm(np.array(first.position) - peak) < U * DT
    # ... after one full turn plus the way round to the maximum (half a turn here).
    assert first.time == pytest.approx((2 * math.pi + math.pi) / W, abs=DT)


@pytest.mark.parametrize('delay_ticks', [0, 1, 3, 5])
def test_initial_loop_maximum_is_placed_at_the_readings_stamp_not_its_arrival(delay_ticks):
    """Stamped readings that arrive late (DDS) put the maximum where they were made."""
    peak = np.array([0.0, 2.0 * RADIUS])
    g = LoopSwitchingGuidance(FIELD, literal())
    g.set_estimate(far_target(0.3), 1.0)
    pose, events, queue = Pose2D(0.0, 0.0, 0.0), [], []
    for k in range(int(round(30.0 / DT))):
        command = g.step(k * DT, pose, DT)
        events.extend(command.events)
        # the reading made at this tick's pose, delivered delay_ticks ticks later
        queue.append((k * DT, -math.hypot(pose.x - peak[0], pose.y - peak[1])))
        while queue and queue[0][0] <= (k - delay_ticks) * DT + 1e-9:
            t, z = queue.pop(0)
            g.observe(z, t)
        pose = propagate(pose, command.v, command.omega, DT)
    first = events[0]
    # where the undelayed readings put it: at the maximum, after 2 pi + pi of turn
    assert np.linalg.norm(np.array(first.position) - peak) < U * DT
    assert first.time == pytest.approx(3 * math.pi / W, abs=DT)


def test_initial_loop_maximum_between_ticks_interpolates_the_turn():
    """A reading stamped between two ticks is placed at the turn the agent had then."""
    g = LoopSwitchingGuidance(FIELD, literal())
    g.set_estimate(far_target(0.3), 1.0)
    pose = Pose2D(0.0, 0.0, 0.0)
    for k in range(20):
        command = g.step(k * DT, pose, DT)
        pose = propagate(pose, command.v, command.omega, DT)
    g.observe(1.0, 0.55)          # made at 0.55 s, when the agent had turned 0.33 rad
    assert g.planned_turn == pytest.approx(2 * math.pi + W * 0.55)
    g.observe(0.5, 0.75)          # lower: the maximum stays
    assert g.planned_turn == pytest.approx(2 * math.pi + W * 0.55)
    g.observe(2.0, 1.96)          # after the latest tick (1.9 s): on at the tick's rate
    assert g.planned_turn == pytest.approx(2 * math.pi + W * 1.96)


def test_initial_loop_state_then_seeking():
    g = LoopSwitchingGuidance(FIELD, literal())
    assert g.state == INITIAL_LOOP
    drive(g, 12.0, estimate=far_target(0.0))
    assert g.state == SEEKING


@pytest.mark.parametrize('angle', [0.4, 1.3, -2.0, 2.9])
def test_switching_points_lie_on_the_ray_after_a_turn_of_twice_alpha(angle):
    d = np.array([math.cos(angle), math.sin(angle)])
    g = LoopSwitchingGuidance(FIELD, literal())
    events, _, _ = drive(g, 120.0, estimate=far_target(angle))
    assert len(events) > 5
    toward = 0
    for a, b in zip(events, events[1:]):
        step = np.array(b.position) - np.array(a.position)
        # Heading change over the loop, modulo 2 pi, against the planned signed turn.
        turn_error = abs(wrap_angle(b.heading - a.heading - a.turn_sign * a.planned_turn))
        if a.planned_turn < 2 * math.pi - 1e-9:
            toward += 1
            assert a.planned_turn == pytest.approx(2 * abs(a.alpha))
            # The chord of a turn of 2|alpha| on the loop circle, along d.
            assert np.linalg.norm(step) == pytest.approx(2 * RADIUS * math.sin(abs(a.alpha)),
                                                         abs=0.02)
            assert abs(d[0] * step[1] - d[1] * step[0]) < 0.02   # on the ray's line
            assert step @ d > 0.0                                 # ahead along d
            assert turn_error < 1e-9
        else:
            # The turn bends away from d: the circle meets the ray only at its origin.
            assert np.linalg.norm(step) < 0.02
    assert toward >= 3


def test_full_loop_when_the_reversed_turn_bends_away():
    g = LoopSwitchingGuidance(FIELD, literal())
    events, _, _ = drive(g, 200.0, estimate=far_target(0.7))
    away = [(a, b) for a, b in zip(events, events[1:]) if a.planned_turn == 2 * math.pi]
    for a, b in away:
        assert b.time - a.time == pytest.approx(2 * math.pi / W, abs=1e-6)
        assert np.linalg.norm(np.array(b.position) - np.array(a.position)) < 0.02


@pytest.mark.parametrize('switching', ['literal', 'zigzag'])
def test_alpha_does_not_drift_over_many_loops(switching):
    cfg = GuidanceConfig(strategy='est', switching=switching, stop_rule='never')
    g = LoopSwitchingGuidance(FIELD, cfg)
    events, _, _ = drive(g, 400.0, estimate=far_target(1.0))
    alphas = [abs(e.alpha) for e in events[2:]]
    assert len(alphas) > 30
    assert max(alphas) - min(alphas) < 1e-6


def test_crossing_inside_the_first_control_step_is_not_missed():
    # |alpha| = 1 degree: the planned turn (2 degrees) is shorter than one 0.1 s tick of
    # 0.06 rad.  The tick is split at the crossing: no wasted full loop follows.
    g = LoopSwitchingGuidance(FIELD, literal())
    drive(g, 1.0, estimate=far_target(0.0))
    g.reset()
    pose = Pose2D(0.0, 0.0, 0.0)
    g.set_estimate(far_target(math.radians(1.0)), 1.0)
    g.state = SEEKING
    g.turn_sign = -1                      # the next (reversed) turn is to the left: toward d
    g.planned_turn = 0.0                  # switch at once
    g.origin = pose.xy
    events = []
    for k in range(50):
        command = g.step(k * DT, pose, DT)
        events.extend(command.events)
        pose = propagate(pose, command.v, command.omega, DT)
    assert events[0].planned_turn == pytest.approx(math.radians(2.0))
    assert events[1].time - events[0].time == pytest.approx(math.radians(2.0) / W, abs=1e-9)
    assert events[1].time < DT            # the second switch falls inside the first tick
    # After both switches the heading is mirrored about d exactly (alpha -> -alpha).
    assert abs(wrap_angle(events[1].heading - math.radians(2.0))) < 1e-9


@pytest.mark.parametrize('cfg', [
    GuidanceConfig(strategy='est', switching='zigzag', stop_rule='never'),
    GuidanceConfig(strategy='est', switching='literal', min_turn_deg=60.0, stop_rule='never'),
])
def test_direction_along_the_heading_makes_no_chatter_and_no_loops_in_place(cfg):
    # The estimate lies dead ahead, jittering by a hundredth of a degree: the literal rule
    # without a minimum arc would switch at once again and again or loop in place.
    rng = np.random.default_rng(0)
    g = LoopSwitchingGuidance(FIELD, cfg)
    pose = Pose2D(0.0, 0.0, 0.0)
    g.state = SEEKING
    g.origin = pose.xy
    g.planned_turn = 0.0
    events = []
    for k in range(600):
        g.set_estimate(far_target(math.radians(0.01) * rng.standard_normal()), 1.0)
        command = g.step(k * DT, pose, DT)
        events.extend(command.events)
        pose = propagate(pose, command.v, command.omega, DT)
    assert len(events) < 60 / (math.radians(60.0) / W)   # at least a 60 degree arc per loop
    assert pose.x > 0.6 * U * 60.0                         # real progress along d


def test_literal_rule_without_minimum_arc_stalls_on_a_direction_along_the_heading():
    rng = np.random.default_rng(0)
    g = LoopSwitchingGuidance(FIELD, literal())
    pose = Pose2D(0.0, 0.0, 0.0)
    g.state = SEEKING
    g.origin = pose.xy
    g.planned_turn = 0.0
    switches = 0
    for k in range(600):
        g.set_estimate(far_target(math.radians(0.01) * rng.standard_normal()), 1.0)
        command = g.step(k * DT, pose, DT)
        switches += len(command.events)
        pose = propagate(pose, command.v, command.omega, DT)
    # The failure mode the robustness options exist for: many switches or loops in place.
    assert switches > 100 or pose.x < 0.5 * U * 60.0


def test_paper_stopping_rule_stops_when_the_switching_measurement_falls():
    cfg = GuidanceConfig(strategy='est', switching='literal', stop_rule='paper')
    g = LoopSwitchingGuidance(FIELD, cfg)
    level = {'z': 1.0}
    events = []
    pose = Pose2D(0.0, 0.0, 0.0)
    g.set_estimate(far_target(0.5), 1.0)
    for k in range(3000):
        command = g.step(k * DT, pose, DT)
        events.extend(command.events)
        if g.converged:
            break
        # Rising at the first switching points, then falling.
        level['z'] = 1.0 + len(events) if len(events) < 4 else 1.0
        g.observe(level['z'])
        pose = propagate(pose, command.v, command.omega, DT)
    assert g.state == CONVERGED
    assert events[-1].loop == 5
    assert g.step(0.0, pose, DT).v == 0.0


def test_robust_stopping_rule_waits_for_patience_loops_without_a_new_best():
    cfg = GuidanceConfig(strategy='est', switching='zigzag', stop_rule='robust',
                         stop_patience=3)
    g = LoopSwitchingGuidance(FIELD, cfg)
    pose = Pose2D(0.0, 0.0, 0.0)
    g.set_estimate(far_target(0.5), 1.0)
    loops_at_stop = None
    for k in range(5000):
        command = g.step(k * DT, pose, DT)
        if g.converged:
            loops_at_stop = g.loop
            break
        g.observe(float(min(g.loop, 6)))    # loop means rise until loop 6, then plateau
        pose = propagate(pose, command.v, command.omega, DT)
    assert loops_at_stop is not None
    assert 6 + 3 <= loops_at_stop <= 6 + 3 + 1


def test_never_stop_keeps_tracking():
    cfg = GuidanceConfig(strategy='est', switching='zigzag', stop_rule='never')
    g = LoopSwitchingGuidance(FIELD, cfg)
    events, _, _ = drive(g, 300.0, z_of=lambda p: -p.x, estimate=far_target(0.5))
    assert not g.converged and len(events) > 20


@pytest.mark.parametrize('kwargs', [{'strategy': 'x'}, {'switching': 'y'}, {'stop_rule': 'z'},
                                    {'speed': 0.0}, {'turn_rate': -1.0}, {'initial_turn': 0},
                                    {'lambda_c': 0.0}, {'zigzag_angle_deg': 180.0}])
def test_config_rejects_bad_values(kwargs):
    with pytest.raises(ValueError):
        GuidanceConfig(**kwargs)


def _base_z(t):
    return -abs(t - 60.0) + 0.01 * math.sin(7.0 * t)  # rises, then falls


def _drive_stamped(rule, delay_ticks, z_of=_base_z, seconds=200.0):
    """
    Zigzag towards a fixed estimate; each sample ``z_of(t)`` arrives ``delay_ticks`` late.

    The samples carry their stamps, as over DDS.  Return the guidance, its events and the
    number of ticks driven until it converged.
    """
    g = LoopSwitchingGuidance(FIELD, GuidanceConfig(strategy='est', switching='zigzag',
                                                    stop_rule=rule, stop_patience=2))
    g.set_estimate(far_target(0.5), 1.0)
    pose, events, queue = Pose2D(0.0, 0.0, 0.0), [], []
    for k in range(int(round(seconds / DT))):
        t = k * DT
        command = g.step(t, pose, DT)
        events.extend(command.events)
        if g.converged and not command.events:
            return g, events, k
        queue.append((z_of(t), t))
        while queue and (len(queue) > delay_ticks):
            z, stamp = queue.pop(0)
            g.observe(z, stamp)
        pose = propagate(pose, command.v, command.omega, DT)
    return g, events, None


def _spiky_z():
    """
    ``_base_z`` plus a spike in the last 0.45 s before the first switching point past 62 s.

    Counting a late sample into the loop it arrives in, not the one it was taken in, moves
    the spike into the next loop, which then sets the best loop mean instead.
    """
    _, events, _ = _drive_stamped('never', 0)
    times = [next(e.time for e in events if e.time > 62.0)]

    def z(t):
        return _base_z(t) + (20.0 if any(0.0 < s - t <= 0.45 for s in times) else 0.0)
    return z


@pytest.mark.parametrize('rule', ['robust', 'paper'])
def test_loops_are_decided_by_stamps_whatever_the_delivery_delay(rule):
    """
    A sample counts in the loop its stamp lies in, even if it arrives after the switch.

    With samples delivered at once or up to 5 ticks late, the stop fires at the same
    switching point (same stamp, same loop), only later in wall terms.
    """
    z_of = _spiky_z()
    ref, ref_events, ref_ticks = _drive_stamped(rule, 0, z_of)
    assert ref.converged and ref.converging_event is not None
    assert ref.converged_time == ref.converging_event.time
    assert ref.converging_event is ref_events[-1]
    for delay in (1, 3, 5):
        g, events, ticks = _drive_stamped(rule, delay, z_of)
        assert g.converged
        assert g.converged_time == ref.converged_time
        assert g.converging_event.loop == ref.converging_event.loop
        assert ticks >= ref_ticks
        assert [e.time for e in events if e.time <= g.converged_time] == \
            [e.time for e in ref_events]


def test_unstamped_samples_decide_at_the_switch():
    """Without stamps the stop rule is decided at the switching point itself."""
    g = LoopSwitchingGuidance(FIELD, GuidanceConfig(strategy='est', switching='zigzag',
                                                    stop_rule='robust', stop_patience=2))
    drive(g, 200.0, z_of=lambda p: -math.hypot(p.x - 5.0, p.y - 3.0),
          estimate=far_target(0.5))
    assert g.converged and g.converged_time == g.last_event.time
