"""A stop watched: held still, guidance seeks again where the readings fall (Session 18)."""

import math
from pathlib import Path

import pytest
import traced_runs

from srcseek_ros.batch import load_scenario_params
from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.guidance import (CONVERGED, GuidanceConfig, INITIAL_LOOP,
                                       LoopSwitchingGuidance)
from srcseek_ros.core.params import ParamError
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.core.unicycle import Pose2D, propagate

CONFIG = Path(__file__).resolve().parents[1] / 'config'
UNKNOWN = str(CONFIG / 'unknown_field.yaml')
FIELD = GaussianField(12.0, 14.0, 0.01)
DT = 0.1


def _stopped(**kw):
    """Return a guidance that stopped (robust rule, readings rising then flat), its pose."""
    cfg = {'strategy': 'est', 'switching': 'zigzag', 'stop_rule': 'robust',
           'stop_patience': 2, 'resume_sigma': 5.0, 'resume_window': 10}
    cfg.update(kw)
    g = LoopSwitchingGuidance(FIELD, GuidanceConfig(**cfg))
    pose = Pose2D(0.0, 0.0, 0.0)
    for k in range(3000):
        t = k * DT
        g.set_estimate((1.0, 0.0), 0.5)
        command = g.step(t, pose, DT)
        if g.converged:
            return g, pose, t
        g.observe(min(2.0 + t / 30.0, 3.0), t)
        pose = propagate(pose, command.v, command.omega, DT)
    raise AssertionError('never stopped')


def _hold(g, pose, t0, readings):
    """Feed ``readings`` held still at ``pose``; return the commands."""
    commands = []
    for i, z in enumerate(readings):
        t = t0 + i * DT
        commands.append(g.step(t, pose, DT))
        g.observe(z, t)
    return commands


def test_held_still_at_one_level_the_stop_holds():
    g, pose, t = _stopped()
    commands = _hold(g, pose, t, [3.0] * 500)
    assert g.state == CONVERGED and not g.resume_due and g.resumes == 0
    assert all((c.v, c.omega) == (0.0, 0.0) for c in commands)


def test_readings_that_fall_while_held_make_it_seek_again():
    """Blocks of 10: SE of a difference sqrt(2 R / 10) = 0.045; 5 of them = 0.22."""
    g, pose, t = _stopped()
    estimate = g.estimate
    _hold(g, pose, t, [3.0] * 30 + [2.85] * 30)       # 0.15 below: within the noise
    assert g.state == CONVERGED and not g.resume_due
    _hold(g, pose, t + 6.0, [2.7] * 10)                # 0.30 below: the source left
    assert g.resume_due and g.state == CONVERGED
    command = g.step(t + 7.0, pose, DT)
    assert g.state == INITIAL_LOOP and g.resumes == 1 and not g.resume_due
    assert command.v > 0.0 and g.estimate == estimate   # moving again, the estimate kept


def test_off_a_stop_is_final():
    g, pose, t = _stopped(resume_sigma=0.0)
    assert not g.watches_hold
    _hold(g, pose, t, [3.0] * 30 + [0.0] * 100)
    assert g.state == CONVERGED and not g.resume_due and g.resumes == 0


@pytest.mark.parametrize('kw, message', [
    ({'resume_sigma': -1.0}, 'resume_sigma'), ({'resume_sigma': math.nan}, 'resume_sigma'),
    ({'resume_window': 1}, 'resume_window'), ({'resume_window': 2.5}, 'resume_window'),
])
def test_bad_resume_settings_refused(kw, message):
    with pytest.raises(ValueError, match=message):
        GuidanceConfig(**kw)


@pytest.mark.parametrize('name, value', [('guidance.resume_sigma', -1.0),
                                         ('guidance.resume_window', 1)])
def test_bad_resume_parameters_refused_in_one_line(name, value):
    with pytest.raises(ParamError) as err:
        load_scenario_params(UNKNOWN, {name: value})
    message = str(err.value)
    assert f'{name}={value!r} is not allowed' in message and '\n' not in message


def _cell_run(motion, cell_key, seed, **over):
    cell = next(c for c in mismatch.CELLS if c.key == cell_key)
    p = traced_runs.cell_params(CONFIG, UNKNOWN, motion, cell, 'extended')
    p.update(over)
    return closed_loop.run(scenario_from(p), seed=seed)


def test_circular_amplitude_x05_seed_5_seeks_again_after_a_wrong_stop():
    """The bank judged the circling source stationary: stopped at 137.6 s, 13 m out at 600."""
    off = {'guidance.resume_sigma': 0.0, 'guidance.found_level_sigma': 0.0}
    before = _cell_run('circular', 'amplitude_x0.5', 5, **off)
    assert before['stopped_early'] and before['final_distance_m'] > 10.0
    after = _cell_run('circular', 'amplitude_x0.5', 5)   # the file: watched (and the level)
    assert after['resumes'] >= 1 and after['final_distance_m'] <= 3.0
    assert after['sim_time_s'] == pytest.approx(600.0)


def test_a_still_source_stays_stopped_where_it_stopped():
    """paper_stationary.yaml (robust rule): watched, the stop holds, at the same place."""
    path = str(CONFIG / 'paper_stationary.yaml')
    before = closed_loop.run(scenario_from(load_scenario_params(path, {})), seed=0)
    after = closed_loop.run(scenario_from(load_scenario_params(
        path, {'guidance.resume_sigma': 5.0})), seed=0)
    assert before['stopped_early'] and after['stopped_early'] and after['resumes'] == 0
    assert after['final_agent'] == before['final_agent']
    assert after['final_distance_m'] == pytest.approx(before['final_distance_m'], rel=1e-12)
    assert after['held_s'] == pytest.approx(before['held_s'])
