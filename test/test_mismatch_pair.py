"""docs/bench/mismatch_pair.py: part 6 runs of two configurations paired seed for seed."""

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / 'docs' / 'bench' / 'mismatch_pair.py'


def _module():
    spec = importlib.util.spec_from_file_location('mismatch_pair', SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run(config, seed, final, cell='sigma_x2', motion='circular'):
    return {'config': config, 'motion': motion, 'cell': cell, 'filter': 'extended',
            'seed': seed, 'terminal_error_m': final / 2, 'final_distance_m': final,
            'time_to_2m_ratio': None if final > 2.0 else 1.5}


def test_pairs_seed_for_seed_and_counts_won_and_lost(tmp_path):
    mod = _module()
    before = [_run('unknown_field', s, d) for s, d in enumerate((1.0, 4.0, 5.0, 2.0))]
    before.append(_run('paper', 0, 9.0))   # another configuration: ignored
    after = [_run('variant', s, d) for s, d in enumerate((4.0, 1.0, 2.5, 2.0))]
    (tmp_path / 'before.json').write_text(json.dumps(before), encoding='utf-8')
    (tmp_path / 'after.jsonl').write_text(''.join(json.dumps(r) + '\n' for r in after),
                                          encoding='utf-8')
    b = mod.load(tmp_path / 'before.json', 'unknown_field', 'extended')
    a = mod.load(tmp_path / 'after.jsonl', 'variant', 'extended')
    assert len(b) == len(a) == 4
    lines, rows = mod.table(b, a)
    # before: seeds 0 and 3 within 3 m; after: seeds 1, 2 and 3 -> won 2 (1, 2), lost 1 (0)
    assert lines[2] == ('| circular | sigma x 2 | 50% / 1.50 / 1.50 | **75% / 1.12 / 1.50** '
                        '| 2 | 1 |')
    assert lines[-1].startswith('before 2 / after 3 of 4 runs succeed (won 2, lost 1)')
    assert [r['success_rate'] for r in rows] == [0.75]
    # --runaway-m: terminal errors (final / 2 here) above 1.5 m: before 2.0, 2.5; after 2.0
    lines, _ = mod.table(b, a, runaway_m=1.5)
    assert lines[0].endswith('| lost | terminal error > 1.5 m |')
    assert lines[2].endswith('| 2 | 1 | 2 / 1 |')
    assert lines[-1].endswith('terminal error > 1.5 m: before 2, after 1')


def test_the_matched_world_is_drawn_in_every_panel_and_missing_seeds_refused(tmp_path):
    mod = _module()
    b = {('stationary', 'amplitude_x1', 0): _run('u', 0, 1.0, 'amplitude_x1', 'stationary')}
    _, rows = mod.table(b, dict(b))
    assert sorted(r['cell'] for r in rows) == ['amplitude_x1', 'background_0pct', 'sigma_x1']
    with pytest.raises(SystemExit, match='seeds \\[1\\] not in BEFORE'):
        mod.table(b, {('stationary', 'amplitude_x1', 1): _run('u', 1, 1.0)})


def test_the_command_writes_the_renamed_runs_and_the_figure(tmp_path, monkeypatch, capsys):
    mod = _module()
    runs = [_run('unknown_field', s, d) for s, d in enumerate((1.0, 4.0))]
    (tmp_path / 'b.json').write_text(json.dumps(runs), encoding='utf-8')
    (tmp_path / 'a.json').write_text(json.dumps([{**r, 'config': 'uf_A'} for r in runs]),
                                     encoding='utf-8')
    monkeypatch.setattr('sys.argv', [
        'mismatch_pair', str(tmp_path / 'b.json'), str(tmp_path / 'a.json'),
        '--after-config', 'uf_A', '--rename', 'member', '--figure', str(tmp_path / 'f.png'),
        '--write-after', str(tmp_path / 'a.jsonl')])
    mod.main()
    assert 'before 1 / after 1 of 2 runs succeed (won 0, lost 0)' in capsys.readouterr().out
    kept = mod.load(tmp_path / 'a.jsonl', 'member', 'extended')
    assert sorted(k[2] for k in kept) == [0, 1]
    assert (tmp_path / 'f.png').stat().st_size > 0


def test_another_filter_is_paired_with_the_first_on_the_same_seeds(
        tmp_path, monkeypatch, capsys):
    mod = _module()
    ekf = [_run('unknown_field', s, d) for s, d in enumerate((1.0, 4.0, 2.0))]
    pf = [{**_run('unknown_field', s, d), 'filter': 'particle'}
          for s, d in enumerate((4.0, 1.0))]   # fewer seeds: paired on its own
    (tmp_path / 'runs.json').write_text(json.dumps(ekf + pf), encoding='utf-8')
    argv = ['mismatch_pair', str(tmp_path / 'runs.json'), str(tmp_path / 'runs.json')]
    monkeypatch.setattr('sys.argv', argv + ['--after-filter', 'particle'])
    mod.main()
    out = capsys.readouterr().out
    assert '| circular | sigma x 2 | 50% / 1.25 / 1.50 | **50% / 1.25 / 1.50** | 1 | 1 |' in out
    assert 'before 1 / after 1 of 2 runs succeed (won 1, lost 1)' in out
    monkeypatch.setattr('sys.argv', argv + ['--after-filter', 'unscented'])
    with pytest.raises(SystemExit, match='no runs of unknown_field with filter unscented'):
        mod.main()
