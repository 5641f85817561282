"""
Peer seekers over DDS: ``sim --method esc`` and ``sim --method mts`` on the stationary case.

The guidance node runs the method through the same factory as the batch simulator; each
run must reach the source (come within 2 m of it; MTS then stops by its own rule, ESC never
stops and circles the source) with every command within the bounds.  Where MTS stops is
not asserted: DDS delays beyond ``mts.reading_lag`` (0.5 s) may still move a switching
point (MTS takes each reading at the turn it was made at, by its stamp, and within the lag
makes the batch's switches: ``test_core_methods.py::test_late_readings_...``); one graph run
on this shared host, before readings were taken by stamp, stopped 3.7 m away.
"""

from pathlib import Path
import sys

import pytest
from ros_harness import run_bringup
import yaml

from srcseek_ros.ros_env import claim_domain, graph_env

ROOT = Path(__file__).resolve().parent.parent
PRESET = ROOT / 'config' / 'paper_stationary.yaml'
RTF = 10.0
DURATIONS = {'mts': 900.0, 'esc': 200.0}


def _bag_commands(bag: Path):
    from rosbags.highlevel import AnyReader
    out = []
    with AnyReader([bag]) as reader:
        for con, _, raw in reader.messages():
            if con.topic == '/cmd_vel':
                out.append(reader.deserialize(raw, con.msgtype))
    return out


@pytest.mark.ros
@pytest.mark.parametrize('method', ['mts', 'esc'])
def test_sim_with_a_peer_method_reaches_the_stationary_source(method, tmp_path):
    out = tmp_path / 'run'
    duration = DURATIONS[method]
    with claim_domain() as claim:
        proc = run_bringup(
            [sys.executable, '-m', 'srcseek_ros', 'sim', '--params', str(PRESET),
             '--method', method, '--rtf', str(RTF), '--duration', str(duration),
             '--out', str(out), '--domain-id', str(claim.domain_id)],
            graph_env(claim.domain_id), 60 + 6 * duration / RTF)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = yaml.safe_load((out / 'summary.json').read_text())
    assert summary['method'] == method
    assert summary['time_to_2m_s'] is not None, summary
    assert summary['min_distance_m'] <= 2.0
    if method == 'mts':
        assert summary['ended'] == 'converged', summary
        assert summary['loops'] >= 3
    else:
        assert summary['ended'] == 'duration'
    p = yaml.safe_load(PRESET.read_text())['/**']['ros__parameters']['agent']
    cmds = _bag_commands(out / 'bag')
    assert cmds
    assert all(abs(c.angular.z) <= p['turn_rate'] + 1e-9 for c in cmds)
    assert all(c.linear.x in (0.0, pytest.approx(p['speed'])) for c in cmds)
