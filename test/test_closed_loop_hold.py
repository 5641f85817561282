"""A run that stops holds still to its end: its final figures are at the run's end."""

import math
from pathlib import Path

from srcseek_ros.batch import load_scenario_params
from srcseek_ros.core import closed_loop
from srcseek_ros.core.scenario import scenario_from

CONFIG = Path(__file__).resolve().parents[1] / 'config'


def _run(name, over, seed=0):
    sc = scenario_from(load_scenario_params(str(CONFIG / name), over))
    return sc, closed_loop.run(sc, seed=seed)


def test_a_stop_on_a_moving_source_is_measured_at_the_end_of_the_run():
    """The robust rule stops on the straight source; the source drives on, the agent holds."""
    sc, r = _run('paper_straight.yaml', {'guidance.stop_rule': 'robust',
                                         'sim.duration': 300.0})
    assert r['stopped_early'] and r['sim_time_s'] < 300.0
    # held from the switching point that closed the stop, found a tick or two after it
    assert 0.0 <= r['held_s'] - (300.0 - r['sim_time_s']) < 0.5
    end = sc.source.position_xy(300.0)
    assert r['final_truth'] == [float(end[0]), float(end[1])]
    agent, estimate = r['final_agent'], r['final_estimate']
    assert math.isclose(r['final_distance_m'], math.dist(agent, end), rel_tol=1e-12)
    assert math.isclose(r['terminal_error_m'], math.dist(estimate, end), rel_tol=1e-12)
    at_stop = math.dist(agent, sc.source.position_xy(r['sim_time_s']))
    # the source drove 0.1 m/s x held_s on, away from the parked agent: a loss (> 3 m),
    # where the figures taken at the stop (1.6 m) counted a success
    assert at_stop < 3.0 < r['final_distance_m']
    assert r['final_distance_m'] >= 0.1 * (300.0 - r['sim_time_s']) - at_stop - 1e-9


def test_a_stop_on_a_still_source_keeps_the_distance_it_stopped_at():
    sc, r = _run('paper_stationary.yaml', {'sim.duration': 600.0})
    assert r['stopped_early'] and r['held_s'] > 0.0
    source = sc.source.position_xy(0.0)
    assert math.isclose(r['final_distance_m'], math.dist(r['final_agent'], source),
                        rel_tol=1e-12)
    assert r['switches'][-1]['time_s'] <= r['sim_time_s']


def test_a_run_that_never_stops_holds_for_no_time():
    _, r = _run('paper_circular.yaml', {'sim.duration': 60.0})
    assert not r['stopped_early'] and r['held_s'] == 0.0 and r['sim_time_s'] == 60.0
