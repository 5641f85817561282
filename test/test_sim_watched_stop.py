"""
``sim`` and a watched stop (``guidance.resume_sigma`` > 0): the run goes on to its duration.

A final stop ends the graph's run there; a watched one does not, since guidance seeks again
if the readings fall while it holds (the source moves), as the batch simulator's runs do.
The unit tests drive :func:`sim.run_graph` with stand-ins; the last runs the graph over DDS
on the still source, where the stop holds to the end.
"""

from pathlib import Path

import numpy as np
import pytest
from test_sim_graph import _sim

from srcseek_ros.bringup import sim

ROOT = Path(__file__).resolve().parent.parent
PRESET = ROOT / 'config' / 'paper_stationary.yaml'
DURATION = 250.0   # the stop comes at 120-180 s on this file (batch seeds 0-2)


def test_a_stop_ends_the_run_unless_guidance_watches_it():
    """ends_at_stop: yes for a final stop, no for a watched one held at (stop_on_converged)."""
    assert sim.ends_at_stop({'guidance.resume_sigma': 0.0}, {})
    assert not sim.ends_at_stop({'guidance.resume_sigma': 5.0}, {})
    assert not sim.ends_at_stop({'guidance.resume_sigma': 5.0},
                                {'guidance.stop_on_converged': True})
    # not held at its stop, guidance starts over at once: the stop ends the run, as before
    assert sim.ends_at_stop({'guidance.resume_sigma': 5.0},
                            {'guidance.stop_on_converged': False})


class _Clock:
    """Stand-ins for the monitor, its executor and the process group: time runs 1 s a spin."""

    def __init__(self, state: str):
        self.state, self.t, self.requested = state, 0.0, False

    def spin_once(self, timeout_sec: float) -> None:
        self.t += 1.0

    def sim_time(self) -> float:
        return self.t

    def dead(self) -> list:
        return []


@pytest.mark.parametrize('end_at_stop, ended, t', [(True, 'converged', 1.0),
                                                   (False, 'duration', 30.0)])
def test_run_graph_ends_at_a_stop_only_when_told(end_at_stop, ended, t):
    """Converged from the start: the run ends at once, or (watched) at its duration."""
    c = _Clock('converged')
    assert sim.run_graph(c, c, c, c, 30.0, 1e6, [], end_at_stop=end_at_stop) == ended
    assert c.t == t


@pytest.mark.ros
def test_a_watched_stop_on_the_still_source_holds_to_the_duration(tmp_path):
    """The graph stops, holds still to --duration, and the bag's run ends at the stop."""
    proc, summary, bag, _ = _sim(tmp_path / 'run', PRESET, DURATION,
                                 extra=('--set', 'guidance.resume_sigma=5.0'))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert summary['ended'] == 'duration' and summary['stop_ends_run'] is False
    assert summary['sim_time_s'] >= DURATION
    assert summary['final_state'] == 'converged' and summary['states'].count('converged') == 1
    # one stop, never left: the bag's run ends at it (as a final stop's does)
    assert summary['metrics_source'] == 'bag'
    assert summary['stops'] == 1 and summary['ends_at_stop'] is True
    assert summary['final_distance_m'] < 3.0 and summary['terminal_error_m'] < 1.0
    (_, done), = bag['/guidance/converged']
    t_stop = done.header.stamp.sec + done.header.stamp.nanosec * 1e-9
    assert t_stop < DURATION - 30.0, 'the stop came late: the hold is not tested'
    # held still from the stop (the switching point that closed it) to the end
    odom = [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
             m.pose.pose.position.x, m.pose.pose.position.y) for _, m in bag['/odom']]
    after = np.array([(x, y) for t, x, y in odom if t >= t_stop + 1.0])
    assert max(t for t, _, _ in odom) >= DURATION - 1.0
    assert len(after) > 100 and np.ptp(after, axis=0).max() < 0.05
