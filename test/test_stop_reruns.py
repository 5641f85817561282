"""docs/bench/stop_reruns.py: the runs a stop-only change can alter, rerun; the rest copied."""

import importlib.util
import json
from pathlib import Path

import pytest

from srcseek_ros.bench import mismatch

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / 'docs' / 'bench' / 'stop_reruns.py'
PAPER = str(ROOT / 'config' / 'paper_stationary.yaml')


def _module():
    spec = importlib.util.spec_from_file_location('stop_reruns', SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _records(mod, durations):
    """Seed 0 of the matched cell under paper_stationary.yaml, one run per duration."""
    out = []
    for seed, duration in enumerate(durations):
        task = mod.task_of({'cell': 'amplitude_x1', 'motion': 'stationary',
                            'filter': 'extended', 'seed': seed}, PAPER, 'paper_stationary',
                           {}, duration)
        out.append(mismatch.run_cell(task))
    return out


def test_reruns_the_stopped_run_and_copies_the_others(tmp_path):
    mod = _module()
    short, long_ = _records(mod, [60.0, 300.0])   # seed 0 runs on, seed 1 stops
    assert not short['stopped'] and long_['stopped']
    runs = tmp_path / 'runs.jsonl'
    runs.write_text(json.dumps(long_) + '\n', encoding='utf-8')
    out = tmp_path / 'new.jsonl'
    assert mod.main([str(runs), '--config', 'paper_stationary', '--file', PAPER,
                     '--name', 'watched', '--out', str(out), '--duration', '300',
                     '--set', 'guidance.resume_sigma=5.0']) == 0
    (rerun,) = [json.loads(line) for line in out.read_text().splitlines()]
    assert rerun['config'] == 'watched' and rerun['stopped'] and rerun['resumes'] == 0
    assert rerun['final_distance_m'] == pytest.approx(long_['final_distance_m'], rel=1e-12)
    # a run the rule never fired in is copied, and --check reruns it to the same end
    runs.write_text(json.dumps(short) + '\n', encoding='utf-8')
    assert mod.main([str(runs), '--config', 'paper_stationary', '--file', PAPER,
                     '--name', 'watched', '--out', str(out), '--duration', '60',
                     '--check', '1']) == 0
    (copied,) = [json.loads(line) for line in out.read_text().splitlines()]
    assert copied == {**short, 'config': 'watched'}
    # the check fails where the rerun ends otherwise (here: another duration)
    assert mod.main([str(runs), '--config', 'paper_stationary', '--file', PAPER,
                     '--name', 'watched', '--out', str(out), '--duration', '50',
                     '--check', '1']) == 1


def test_records_without_the_stop_counts_are_refused(tmp_path):
    mod = _module()
    with pytest.raises(ValueError, match='predate the stop counts'):
        mod.stop_fired({'config': 'x', 'final_distance_m': 1.0})
    runs = tmp_path / 'runs.jsonl'
    runs.write_text('', encoding='utf-8')
    assert mod.main([str(runs), '--config', 'x', '--file', PAPER, '--name', 'y',
                     '--out', str(tmp_path / 'o.jsonl')]) == 2
