"""Smoke test of ``bench``: a tiny run, its report's structure, finite numbers, JSON agreement."""

import contextlib
import io
import json
import math
from pathlib import Path
import re
import shutil

import pytest

from srcseek_ros.bench import cli, cost, report
from srcseek_ros.bench.report import (f, merge_subsections, RECOMMENDATION, section_key,
                                      splice_sections)
from srcseek_ros.bench.table import cell_key, CELLS
from srcseek_ros.core.metrics import SUCCESS_DISTANCE_M

SEEDS = 2


@pytest.fixture(scope='module')
def bench_out(tmp_path_factory) -> Path:
    """Run ``bench --quick`` with two seeds and 20 s runs, no ROS graph."""
    out = tmp_path_factory.mktemp('bench')
    rc = cli.main(['--quick', '--seeds', str(SEEDS), '--sens-seeds', '1', '--pose-seeds', '1',
                   '--duration', '20', '--no-ros', '--sweep-motions', 'stationary',
                   '--out', str(out)])
    assert rc == 0
    return out


def _numbers(obj, path=''):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _numbers(v, f'{path}.{k}')
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _numbers(v, f'{path}[{i}]')
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield path, obj


def test_outputs_exist(bench_out):
    for name in ('report.md', 'bench.json', 'runs.json'):
        assert (bench_out / name).is_file(), name


def test_report_structure_and_figures(bench_out):
    text = (bench_out / 'report.md').read_text(encoding='utf-8')
    for heading in ('# Benchmarks', "## 1. The paper's table", '## 2. Against the limit',
                    '## 3. Compute cost', '### 3b. ROS graph', '### 3c. Latency per hop',
                    '## 4. Sensitivity',
                    '## 5. The estimator: EKF, UKF and particle filter', '## Recommendation'):
        assert heading in text, heading
    assert 'python -m srcseek_ros bench' in text and 'Machine:' in text
    images = re.findall(r'!\[[^\]]*\]\(([^)]+)\)', text)
    assert len(images) >= 2 * len(CELLS)
    for image in images:
        assert (bench_out / image).is_file(), image
    assert 'Not measured: skipped (--no-ros)' in text


def test_json_numbers_finite(bench_out):
    res = json.loads((bench_out / 'bench.json').read_text(encoding='utf-8'))
    numbers = list(_numbers(res))
    assert numbers
    bad = [p for p, v in numbers if not math.isfinite(v)]
    assert not bad, bad[:5]


def test_report_agrees_with_json(bench_out):
    res = json.loads((bench_out / 'bench.json').read_text(encoding='utf-8'))
    runs = json.loads((bench_out / 'runs.json').read_text(encoding='utf-8'))
    text = (bench_out / 'report.md').read_text(encoding='utf-8')
    assert len(runs) == len(CELLS) * 3 * SEEDS
    for motion, preset in CELLS:
        cell = res['part1']['cells'][cell_key(motion, preset)]
        for strategy, s in cell['strategies'].items():
            group = [r for r in runs if (r['motion'], r['preset'], r['strategy']) ==
                     (motion, preset, strategy)]
            assert len(group) == SEEDS == s['runs']
            ok = sum(r['final_distance_m'] <= SUCCESS_DISTANCE_M for r in group) / SEEDS
            assert s['success_rate'] == pytest.approx(ok)
            med = s['terminal_error_m']['median']
            assert min(r['terminal_error_m'] for r in group) <= med <= max(
                r['terminal_error_m'] for r in group)
            row = (f'| {preset} | {strategy} | {f(s["success_rate"], pct=True)} | '
                   f'{f(med, 3)} / ')
            assert row in text, row
            lim = s['limits']
            assert lim['crb_static_rmse_m'] > 0 and lim['crb_rw_rmse_m'] > 0
            # the random-walk model forgets information, so its bound is the looser one
            assert lim['crb_rw_rmse_m'] >= lim['crb_static_rmse_m']
            assert f'| {motion}/{preset} | {strategy} | {f(lim["rmse_final_error_m"], 3)} |' \
                in text
    cost = res['part3']
    assert cost['ekf_update']['median_us'] > 0 and cost['guidance_step']['median_us'] > 0
    assert f'{f(cost["ekf_update"]["median_us"], 1)} us' in text
    bank = cost['bank_step']   # the motion bank of unknown_field.yaml
    assert bank['cpu_us'] > cost['ekf_update']['median_us'] / 10 and bank['steps'] == 500
    assert f'{f(bank["wall_us"], 1)} us wall, {f(bank["cpu_us"], 1)} us CPU' in text
    assert f'`config/unknown_field.yaml`: {bank["members"]} members' in text
    for row in res['part4']['rows']:
        assert 0.0 <= row['success_rate'] <= 1.0
    assert res['part4']['unique_runs'] <= len(res['part4']['rows'])


def test_estimator_part_pairs_both_filters_on_every_motion(bench_out):
    """Part 5: both filters, every motion, the same seeds, and a report row for each."""
    res = json.loads((bench_out / 'bench.json').read_text(encoding='utf-8'))
    text = (bench_out / 'report.md').read_text(encoding='utf-8')
    p5 = res['part5']
    assert {(r['motion'], r['filter']) for r in p5['rows']} == {
        (m, k) for m in ('stationary', 'straight', 'circular')
        for k in ('extended', 'unscented', 'particle')}
    for r in p5['rows']:
        assert r['runs'] == SEEDS and r['us_per_step'] > 0
        assert r['limits']['runs'] == SEEDS
        assert f'| {r["motion"]} | {r["filter"]} | {f(r["success_rate"], pct=True)} |' in text
    for motion, by_kind in p5['paired'].items():
        assert set(by_kind) == {'unscented', 'particle'}
        for kind, paired in by_kind.items():
            assert paired['pairs'] == SEEDS, motion
            assert f'- {motion}, {kind}: time to 2 m over the EKF time' in text


def test_part3_alternates_the_estimators_and_keeps_each_source_s_median(monkeypatch):
    """
    The closed loops run every estimator once a repeat, and report the median repeat.

    A drifting host: each call of the fake is slower than the one before, so a pass per
    estimator would rank them by the order they ran in; alternated, each repeat samples all.
    """
    calls = []

    def batch_speed(config_dir, duration, seeds, kind):
        calls.append(kind)
        speed = {'a': 100.0, 'b': 200.0}[kind] / len(calls)
        return {m: {'sim_s_per_wall_s': speed * k, 'us_per_step': 1e5 / (speed * k),
                    'sim_s': 1.0, 'wall_s': 1.0, 'runs': 1}
                for k, m in enumerate(('stationary', 'circular'), start=1)}

    monkeypatch.setattr(cost, 'batch_speed', batch_speed)
    out = cost.alternated_speeds(Path('config'), None, (0,), ('a', 'b'), repeats=3)
    assert calls == ['a', 'b'] * 3
    # a ran at calls 1, 3, 5 (100, 33.3, 20), b at 2, 4, 6 (100, 50, 33.3): medians 33.3 and 50
    assert out['a']['stationary']['sim_s_per_wall_s'] == pytest.approx(100.0 / 3)
    assert out['b']['stationary']['sim_s_per_wall_s'] == pytest.approx(50.0)
    assert out['b']['circular']['sim_s_per_wall_s'] == pytest.approx(100.0)
    assert out['a']['stationary']['sim_s_per_wall_s_range'] == pytest.approx([20.0, 100.0])
    assert out['a']['circular']['us_per_step'] == pytest.approx(1e5 / (200.0 / 3))
    assert out['a']['stationary']['repeats'] == 3
    with pytest.raises(ValueError, match='repeats must be >= 1'):
        cost.alternated_speeds(Path('config'), None, (0,), ('a',), repeats=0)
    # the report: the median, then the repeats' range (none for a single pass)
    assert report._speed_cell({'sim_s_per_wall_s': 1131.2, 'repeats': 5,
                               'sim_s_per_wall_s_range': [816.4, 1253.0]}) == '1131 (816-1253)'
    assert report._speed_cell({'sim_s_per_wall_s': 1131.2}) == '1131'


def test_report_rounds_the_json_numbers_once(tmp_path, monkeypatch):
    """
    A figure near a rounding boundary reads the same in the report and in bench.json.

    bench.json keeps 6 significant digits; a report written from the raw value showed
    747.4497 as 747.4 where the JSON's 747.45 reads 747.5.
    """
    def bank_step_us(sc, n=3000):
        return {'wall_us': 747.4497, 'cpu_us': 222.4996, 'steps': n}

    monkeypatch.setattr(cost, 'bank_step_us', bank_step_us)
    with contextlib.redirect_stderr(io.StringIO()):
        rc = cli.main(['--parts', '3', '--quick', '--no-ros', '--duration', '5',
                       '--out', str(tmp_path)])
    assert rc == 0
    bank = json.loads((tmp_path / 'bench.json').read_text(encoding='utf-8'))['part3'][
        'bank_step']
    assert (bank['wall_us'], bank['cpu_us']) == (747.45, 222.5)
    text = (tmp_path / 'report.md').read_text(encoding='utf-8')
    assert '747.5 us wall, 222.5 us CPU' in text


@pytest.fixture(scope='module')
def mismatch_out(tmp_path_factory) -> Path:
    """Run part 6 alone on one cell and one motion: 2 seeds (own filter), 1 for the others."""
    out = tmp_path_factory.mktemp('bench6')
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = cli.main(['--parts', '6', '--seeds', '2', '--duration', '30', '--mismatch-cells',
                       'amplitude_x0.5', '--mismatch-motions', 'stationary', '--out', str(out)])
    assert rc == 0
    (out / 'stderr.txt').write_text(err.getvalue(), encoding='utf-8')
    return out


def test_mismatch_part_alone_names_only_the_files_it_wrote(mismatch_out):
    """No part 1 or 2: no runs.json, and the closing line does not claim one."""
    last = (mismatch_out / 'stderr.txt').read_text(encoding='utf-8').strip().splitlines()[-1]
    assert last.startswith('wrote ') and 'bench.json' in last, last
    assert not (mismatch_out / 'runs.json').exists()
    assert ' runs.json' not in last and '/runs.json' not in last
    assert 'mismatch_runs.json' in last


def test_mismatch_runs_file_holds_every_run_behind_the_rows(mismatch_out):
    """``mismatch_runs.json``: one record per run, and each row is their summary."""
    res = json.loads((mismatch_out / 'bench.json').read_text(encoding='utf-8'))
    records = json.loads((mismatch_out / 'mismatch_runs.json').read_text(encoding='utf-8'))
    p6 = res['part6']
    assert 'run_records' not in p6 and len(records) == p6['runs']
    for row in p6['rows']:
        if row['same_runs_as']:
            continue
        mine = [r for r in records if (r['config'], r['motion'], r['cell'], r['filter'])
                == (row['config'], row['motion'], row['cell'], row['filter'])]
        assert sorted(r['seed'] for r in mine) == list(range(row['runs']))
        won = sum(r['final_distance_m'] <= SUCCESS_DISTANCE_M for r in mine)
        assert row['success_rate'] == pytest.approx(won / len(mine))
    # what the stop rule did in each run: stopped, stops left, stops refused
    for r in records:
        assert isinstance(r['stopped'], bool)
        assert all(isinstance(r[k], int) and r[k] >= 0
                   for k in ('resumes', 'found_refusals', 'level_refusals'))


def test_a_seed_range_runs_the_same_seeds_as_the_whole(mismatch_out, tmp_path):
    """``--mismatch-seed-start``: seed 1 alone is the run seed 1 was in the range from 0."""
    with contextlib.redirect_stderr(io.StringIO()):
        rc = cli.main(['--parts', '6', '--seeds', '1', '--mismatch-seed-start', '1',
                       '--duration', '30', '--mismatch-cells', 'amplitude_x0.5',
                       '--mismatch-motions', 'stationary', '--mismatch-configs', 'paper',
                       '--mismatch-filters', 'extended', '--out', str(tmp_path)])
    assert rc == 0
    (one,) = json.loads((tmp_path / 'mismatch_runs.json').read_text(encoding='utf-8'))
    whole = json.loads((mismatch_out / 'mismatch_runs.json').read_text(encoding='utf-8'))
    (same,) = [r for r in whole if (r['config'], r['filter'], r['seed'])
               == ('paper', 'extended', 1)]
    assert one['seed'] == 1
    assert {k: v for k, v in one.items() if k != 'wall_time_s'} == \
        {k: v for k, v in same.items() if k != 'wall_time_s'}
    res = json.loads((tmp_path / 'bench.json').read_text(encoding='utf-8'))
    assert res['part6']['seed_start'] == 1
    assert 'from seed 1;' in (tmp_path / 'report.md').read_text(encoding='utf-8')


@pytest.mark.parametrize('bad', ['-1', 'x', '1.5'])
def test_a_bad_seed_start_exits_2(bad, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(['--parts', '6', '--mismatch-seed-start', bad])
    assert e.value.code == 2
    assert 'seed' in capsys.readouterr().err


def test_mismatch_part_rows_report_and_figure(mismatch_out):
    res = json.loads((mismatch_out / 'bench.json').read_text(encoding='utf-8'))
    text = (mismatch_out / 'report.md').read_text(encoding='utf-8')
    p6 = res['part6']
    assert p6['configs'][0] == 'paper' and p6['default_filter']['paper'] == 'extended'
    assert {(r['motion'], r['cell'], r['filter']) for r in p6['rows'] if
            r['config'] == 'paper'} == {('stationary', 'amplitude_x0.5', k)
                                        for k in ('extended', 'unscented', 'particle')}
    runs = {r['filter']: r['runs'] for r in p6['rows'] if r['config'] == 'paper'}
    assert runs == {'extended': 2, 'unscented': 1, 'particle': 1}
    assert '## 6. The mismatch matrix: truth against model' in text
    for r in p6['rows']:
        assert 0.0 <= r['success_rate'] <= 1.0
        row = f'| {r["motion"]} | amplitude x 0.5 |'
        assert row in text
    fig = res['figures']['mismatch']['paper']
    assert Path(fig).is_file() and '![mismatch paper](mismatch_paper.png)' in text


def test_mismatch_cells_set_the_truth_not_the_model(tmp_path):
    from srcseek_ros.bench import mismatch
    from srcseek_ros.bench.common import default_config_dir
    cfg = default_config_dir()
    cells = {c.key: c for c in mismatch.CELLS}
    assert len(cells) == 15
    p = mismatch.cell_params(cfg, 'paper', 'circular', cells['sigma_x0.7'], 'particle')
    assert (p['field.sigma'], p['truth.sigma_x'], p['truth.sigma_y']) == pytest.approx(
        (14.0, 9.8, 9.8))
    assert p['estimator.filter'] == 'particle' and p['source.motion'] == 'circular'
    p = mismatch.cell_params(cfg, 'paper', 'stationary', cells['background_50pct'], 'extended')
    assert p['truth.background'] == pytest.approx(6.0) and p['truth.amplitude'] == 12.0
    p = mismatch.cell_params(cfg, 'paper', 'stationary', cells['anisotropic'], 'extended')
    assert p['truth.sigma_x'] == pytest.approx(2 * p['truth.sigma_y'])
    assert p['truth.sigma_x'] * p['truth.sigma_y'] == pytest.approx(14.0 ** 2)
    p = mismatch.cell_params(cfg, 'paper', 'straight', cells['far_start'], 'extended')
    x0, s0 = p['agent.start'], p['source.start']
    assert math.dist(x0[:2], s0) == pytest.approx(42.0)
    assert p['estimator.initial_variance'] == 400.0
    # another configuration: its own model and prior, the paper's world and motion
    other = tmp_path / 'other.yaml'
    other.write_text('/**:\n  ros__parameters:\n    field: {amplitude: 30.0, noise_bias: 0.5}\n'
                     '    estimator: {filter: unscented, initial_variance: 50.0}\n')
    p = mismatch.cell_params(cfg, str(other), 'circular', cells['amplitude_x2'], 'extended')
    assert p['field.amplitude'] == 30.0 and p['estimator.initial_variance'] == 50.0
    assert p['truth.amplitude'] == 24.0 and p['source.motion'] == 'circular'
    assert p['agent.start'] == (0.0, 0.0, 0.0)
    # the true sensor mean is the paper's (bias 0), whatever the model believes
    from srcseek_ros.core.scenario import truth_from
    assert truth_from(p).faults.bias == pytest.approx(0.0)
    with pytest.raises(ValueError):
        mismatch.select_cells(['amplitude_x3'])
    assert [c.key for c in mismatch.select_cells(['background'])] == [
        'background_0pct', 'background_10pct', 'background_50pct']


def test_peers_part_runs_every_method_on_every_cell(bench_out):
    """Part 7: every method on the paper's three cases, a report row each, the figure."""
    res = json.loads((bench_out / 'bench.json').read_text(encoding='utf-8'))
    text = (bench_out / 'report.md').read_text(encoding='utf-8')
    p7 = res['part7']
    methods = ('switched_turn', 'mts', 'gdts', 'esc', 'fim_gradient')
    assert {(r['cell'], r['method']) for r in p7['rows']} == {
        (c, m) for c in ('stationary', 'straight', 'circular') for m in methods}
    assert "## 7. The paper's method against its peers" in text
    for r in p7['rows']:
        assert r['runs'] == SEEDS
        assert r['max_abs_omega_rad_s'] <= 0.6 + 1e-9
        assert (r['terminal_error_m'] is None) == (r['method'] in ('mts', 'gdts', 'esc'))
        assert f'| {r["cell"]} | {r["method"]} | {f(r["success_rate"], pct=True)} |' in text
    assert set(p7['paths']) == set(methods)
    assert (bench_out / 'peers.png').is_file()


def test_peers_part_takes_cells_of_truth_overrides(tmp_path):
    """A cell is a motion plus truth overrides: the mismatch matrix plugs in as cells."""
    from srcseek_ros.bench import peers
    cells = [{'name': 'wide', 'motion': 'stationary', 'truth': {'source.start': [5.0, 5.0]}}]
    part = peers.run_part(cli.default_config_dir(), [0], 1, 30.0, cells, ('mts', 'esc'))
    assert [r['cell'] for r in part['rows']] == ['wide', 'wide']
    p = peers.cell_params(cli.default_config_dir(), cells[0], 'esc', 30.0)
    assert p['source.start'] == (5.0, 5.0) and p['guidance.method'] == 'esc'
    peers.plot(part, tmp_path / 'p.png')
    assert (tmp_path / 'p.png').is_file()


def test_splice_replaces_only_the_fresh_sections():
    """Sections run from one ``## `` heading to the next; a new part goes in number order."""
    old = ['# Benchmarks', 'header', '## 1. Table', 'one', '### 1a. sub', 'one-a',
           '## 3. Cost', 'hand-written three', '## 6. Mismatch', 'six', '## Recommendation',
           'rec']
    fresh = {3: ['## 3. Cost', 'new three'], 5: ['## 5. Estimators', 'five']}
    got = splice_sections(old, fresh)
    assert [k for k, _ in got] == [1, 3, 5, 6, RECOMMENDATION]
    assert got[0][1] == ['## 1. Table', 'one', '### 1a. sub', 'one-a']
    assert got[1][1] == ['## 3. Cost', 'new three']
    assert got[2][1] == ['## 5. Estimators', 'five']
    assert got[3][1] == ['## 6. Mismatch', 'six']
    assert section_key('## Recommendation') == RECOMMENDATION
    assert section_key('## Notes') is None


def test_splice_keeps_the_subsections_a_rerun_does_not_write():
    """Hand-written ``### `` notes and other runs' subsections survive a part's rerun."""
    old = ['## 3. Cost', 'old intro', '### Session 22: a note', 'hand', '### 3a. Core', 'old a',
           '### Session 21: more', 'hand 21', '### 3b. Graph', 'old b', '### 3c. Latency',
           'old c', '## 4. Sweeps', 'four']
    fresh = {3: ['## 3. Cost', 'new intro', '### 3c. Latency', 'new c']}
    got = dict(splice_sections(old, fresh))
    assert got[3] == ['## 3. Cost', 'new intro', '### Session 22: a note', 'hand', '### 3a. Core',
                      'old a', '### Session 21: more', 'hand 21', '### 3b. Graph', 'old b',
                      '### 3c. Latency', 'new c']
    assert got[4] == ['## 4. Sweeps', 'four']
    fresh = {3: ['## 3. Cost', 'new', '### 3a. Core', 'new a', '### 3z. New', 'z', '### 3b. Graph',
                 'new b']}
    got = dict(splice_sections(old, fresh))
    assert got[3] == ['## 3. Cost', 'new', '### Session 22: a note', 'hand', '### 3a. Core',
                      'new a', '### Session 21: more', 'hand 21', '### 3z. New', 'z',
                      '### 3b. Graph', 'new b', '### 3c. Latency', 'old c']
    assert merge_subsections(['## 5.', 'x'], ['## 5.', 'y', '### 5a.', 'a']) == \
        ['## 5.', 'y', '### 5a.', 'a']


def test_update_rewrites_only_the_sections_of_its_parts(bench_out, tmp_path):
    """``--update --parts 5``: part 5's section is regenerated, part 4's hand text stays."""
    out = tmp_path / 'bench'
    shutil.copytree(bench_out, out)
    report = out / 'report.md'
    text = report.read_text()
    for n in (4, 5):
        heading = next(line for line in text.splitlines() if line.startswith(f'## {n}.'))
        text = text.replace(heading, f'{heading}\n\nHAND-WRITTEN {n}', 1)
    report.write_text(text)
    rc = cli.main(['--update', '--parts', '5', '--quick', '--seeds', str(SEEDS),
                   '--duration', '20', '--no-ros', '--out', str(out)])
    assert rc == 0
    new = report.read_text()
    assert 'HAND-WRITTEN 4' in new and 'HAND-WRITTEN 5' not in new
    assert 'Part(s) 5 rerun and merged by' in new
    assert [line for line in new.splitlines() if line.startswith('## ')] == \
        [line for line in text.splitlines() if line.startswith('## ')]
