"""Part 7's mismatch matrix, its report table and figure, and the terminal-orbit measurement."""

import pytest

from srcseek_ros.batch import load_scenario_params
from srcseek_ros.bench import mismatch, peers
from srcseek_ros.bench.common import default_config_dir, preset_params
from srcseek_ros.bench.report import _part7
from srcseek_ros.core import closed_loop
from srcseek_ros.core.scenario import source_from, truth_from

CONFIG = default_config_dir()


def test_matrix_cells_are_part_6s_without_the_matched_world():
    cells = peers.mismatch_cells(CONFIG)
    names = [c['name'] for c in cells]
    assert len(names) == len(mismatch.CELLS) - 3   # x1, x1 and 0 %: the paper cell
    assert 'amplitude_x1' not in names and 'background_0pct' not in names
    paper = preset_params(CONFIG, 'stationary', 'recommended')
    far = next(c for c in cells if c['name'] == 'far_start')
    assert far['truth'] == mismatch.world_overrides(paper, mismatch.Cell('far_start', 1.0))
    moving = peers.mismatch_cells(CONFIG, ('circular',), ['sigma'])
    assert [c['name'] for c in moving] == ['circular sigma_x0.5', 'circular sigma_x0.7',
                                           'circular sigma_x1.5', 'circular sigma_x2']
    p = peers.cell_params(CONFIG, far, 'mts')
    assert p['estimator.initial_variance'] == 400.0 and p['agent.start'] != (0.0, 0.0, 0.0)


def test_matrix_rows_reach_the_report_and_the_figure(tmp_path):
    part = peers.run_part(CONFIG, [0], 1, 20.0, peers.PAPER_CELLS[:1], ('mts', 'esc'))
    cells = peers.mismatch_cells(CONFIG, keys=['anisotropic', 'amplitude_x4'])
    m = peers.run_part(CONFIG, [0, 1], 1, 20.0, cells, ('mts', 'esc'))
    part['matrix'] = {'seeds': m['seeds'], 'cells': m['cells'], 'rows': m['rows']}
    text = '\n'.join(_part7({'part7': part}, tmp_path / 'r.md'))
    assert 'The mismatch matrix' in text and '2 seeds a cell' in text
    row = next(line for line in text.splitlines() if line.startswith('| anisotropic'))
    assert row.count('|') == 4   # the label and one column per method
    peers.plot(part, tmp_path / 'p.png')
    assert (tmp_path / 'p.png').stat().st_size > 0


def test_orbit_measures_distance_and_cross_track():
    res = peers.orbit(CONFIG, 'fim_gradient', [0], last_s=10.0, extra={'sim.duration': 30.0})
    run = res['runs'][0]
    assert run['min_m'] <= run['median_m'] <= run['max_m']
    assert 0.0 <= run['cross_track'] <= 1.0 and run['error_m'] >= 0.0
    esc = peers.orbit(CONFIG, 'esc', [0], last_s=10.0, extra={'sim.duration': 30.0})
    assert 'error_m' not in esc['runs'][0]   # no estimate: no error, no cross-track


def _world(p):
    """Return the world a run faces: truth, source motion, start, duration, periods, bounds."""
    return (truth_from(p), source_from(p), p['agent.start'], p['sim.duration'],
            p['sim.measurement_period'], p['guidance.control_period'], p['agent.speed'],
            p['agent.turn_rate'])


def test_unknown_field_row_tasks_share_the_peers_world_and_seeds():
    cells = list(peers.PAPER_CELLS) + peers.mismatch_cells(
        CONFIG, ('stationary', 'straight'), ['amplitude_x0.5', 'sigma_x0.7', 'far_start'])
    rows = peers.parse_rows('switched_turn,mts,unknown_field.yaml')
    assert rows == ['switched_turn', 'mts', peers.UNKNOWN_FIELD_ROW]
    assert peers.UNKNOWN_FIELD_ROW == 'switched_turn (unknown_field.yaml)'
    tasks = peers.build_tasks(CONFIG, [3, 4], cells, rows)
    assert len(tasks) == len(cells) * len(rows) * 2
    own = load_scenario_params(str(CONFIG / 'unknown_field.yaml'), {})
    for cell in cells:
        by_row = {m: [t for t in tasks if t.cell == cell['name'] and t.method == m]
                  for m in rows}
        assert all([t.seed for t in ts] == [3, 4] for ts in by_row.values())
        new = by_row[peers.UNKNOWN_FIELD_ROW][0].params
        # the peers' world of this cell ...
        assert _world(new) == _world(by_row['mts'][0].params)
        # ... is part 6's world for the file, with the file's own beliefs and rules
        kind = own['estimator.filter']
        ref = mismatch.cell_params(CONFIG, str(CONFIG / 'unknown_field.yaml'), cell['motion'],
                                   peers.cell_of(cell), kind, 600.0)
        assert new == ref
        assert new['guidance.method'] == 'switched_turn'
        for name in ('estimator.model', 'estimator.amplitude.mode', 'guidance.stop_rule',
                     'guidance.initial_loop', 'guidance.lambda_mode'):
            assert new[name] == own[name]
        if cell['motion'] != 'stationary':   # the peers track; the file keeps its own rule
            assert by_row['mts'][0].params['mts.stop_patience'] == 0
            assert new['guidance.stop_rule'] == 'auto'
    # the figure path: the first seed of the first cell, for every row
    assert {t.method for t in tasks if t.keep_trace} == set(rows)
    assert all(t.seed == 3 and t.cell == 'stationary' for t in tasks if t.keep_trace)


def test_rows_of_a_bad_name_or_cell_are_rejected():
    with pytest.raises(ValueError, match='unknown method'):
        peers.parse_rows('mts,nope')
    with pytest.raises(ValueError, match='no part 6 key'):
        peers.cell_of({'name': 'x', 'motion': 'stationary', 'truth': {'truth.amplitude': 2}})
    assert peers.cell_of(peers.PAPER_CELLS[1]) == peers.MATCHED
    assert peers.row_method(peers.UNKNOWN_FIELD_ROW) == 'switched_turn'
    assert peers.row_config('esc') is None


def test_merge_replaces_rows_of_the_same_cell_and_row_only():
    def row(cell, method, v):
        return {'cell': cell, 'method': method, 'success_rate': v}
    old = {'seeds': [0, 1], 'methods': ['switched_turn', 'mts'],
           'cells': [{'name': 'a'}, {'name': 'b'}],
           'rows': [row('a', 'switched_turn', 1.0), row('a', 'mts', 0.5),
                    row('b', 'switched_turn', 0.0), row('b', 'mts', 0.5)]}
    new = {'seeds': [0, 1], 'methods': ['mts', peers.UNKNOWN_FIELD_ROW],
           'cells': [{'name': 'b'}, {'name': 'c'}],
           'rows': [row('b', 'mts', 1.0), row('b', peers.UNKNOWN_FIELD_ROW, 0.9),
                    row('c', 'mts', 0.1), row('c', peers.UNKNOWN_FIELD_ROW, 0.2)]}
    out = peers.merge_rows(old, new, ['a', 'b', 'c'])
    assert out['methods'] == ['switched_turn', 'mts', peers.UNKNOWN_FIELD_ROW]
    assert [c['name'] for c in out['cells']] == ['a', 'b', 'c']
    got = {(r['cell'], r['method']): r['success_rate'] for r in out['rows']}
    assert got == {('a', 'switched_turn'): 1.0, ('a', 'mts'): 0.5, ('b', 'switched_turn'): 0.0,
                   ('b', 'mts'): 1.0, ('b', peers.UNKNOWN_FIELD_ROW): 0.9,
                   ('c', 'mts'): 0.1, ('c', peers.UNKNOWN_FIELD_ROW): 0.2}
    with pytest.raises(ValueError, match='cannot merge'):
        peers.merge_rows(old, {**new, 'seeds': [0]})


def test_runs_log_keeps_each_run_and_a_second_call_reuses_them(tmp_path, monkeypatch):
    log = tmp_path / 'runs.jsonl'
    cells, rows = peers.PAPER_CELLS[:1], ('mts', 'esc')
    first = peers.run_part(CONFIG, [0, 1], 1, 5.0, cells, rows, runs_log=log)
    lines = log.read_text().splitlines()
    assert len(lines) == 4
    log.write_text('\n'.join(lines) + '\n{"cell": "stationary", "meth')   # a cut last line

    def no_run(task):
        raise AssertionError(f'ran {task.method} seed {task.seed} again')
    monkeypatch.setattr(peers, 'run_peer', no_run)
    again = peers.run_part(CONFIG, [0, 1], 1, 5.0, cells, rows, runs_log=log)
    assert again['rows'] == first['rows']
    with pytest.raises(AssertionError, match='ran mts seed 2 again'):
        peers.run_part(CONFIG, [0, 1, 2], 1, 5.0, cells, rows, runs_log=log)
    # runs logged before the figures of a run changed meaning are not reused
    monkeypatch.setattr(closed_loop, 'FIGURES_VERSION', closed_loop.FIGURES_VERSION + 1)
    with pytest.raises(AssertionError, match='ran mts seed 0 again'):
        peers.run_part(CONFIG, [0, 1], 1, 5.0, cells, rows, runs_log=log)


def test_unknown_field_row_runs_and_reaches_the_report(tmp_path):
    part = peers.run_part(CONFIG, [0], 1, 10.0, peers.PAPER_CELLS[:1],
                          ('switched_turn', peers.UNKNOWN_FIELD_ROW))
    row = next(r for r in part['rows'] if r['method'] == peers.UNKNOWN_FIELD_ROW)
    assert row['runs'] == 1 and row['terminal_error_m'] is not None   # it has an estimate
    assert set(part['tuning']) == set()                   # no peer, no frozen parameters
    blob = part['config_rows'][peers.UNKNOWN_FIELD_ROW]['git_blob']
    assert len(blob) == 40
    text = '\n'.join(_part7({'part7': part}, tmp_path / 'r.md'))
    assert '| stationary | switched_turn (unknown_field.yaml) |' in text


def test_run_full_adds_a_row_to_an_earlier_part_and_keeps_the_rest():
    keys = ['amplitude_x2']
    earlier = peers.run_full(CONFIG, 1, 2, 1, keys, ('stationary',), methods=('mts',),
                             duration=5.0)
    earlier['paper_cells_note'] = 'kept'
    before = {(r['cell'], r['method']): r for r in earlier['rows']}
    part = peers.run_full(CONFIG, 1, 2, 1, keys, ('stationary',), dict(earlier),
                          peers.parse_rows('unknown_field.yaml'), True,
                          duration=5.0)
    assert part['methods'] == ['mts', peers.UNKNOWN_FIELD_ROW]
    assert part['paper_cells_note'] == 'kept'
    for cell in ('stationary', 'straight', 'circular'):
        assert part['rows'][[r['cell'] for r in part['rows']].index(cell)] == \
            before[(cell, 'mts')]   # the earlier rows stay, first in their cell
        assert any(r['cell'] == cell and r['method'] == peers.UNKNOWN_FIELD_ROW
                   for r in part['rows'])
    assert {r['method'] for r in part['matrix']['rows']} == {'mts', peers.UNKNOWN_FIELD_ROW}
    assert set(part['paths']) == {'mts', peers.UNKNOWN_FIELD_ROW}
    assert peers.UNKNOWN_FIELD_ROW in part['config_rows']
    # a matrix over other seeds joins more_matrices, not the report's matrix
    moving = peers.run_full(CONFIG, 1, 1, 1, keys, ('straight',), dict(part),
                            ('mts',), False, duration=5.0)
    assert moving['matrix'] == part['matrix']
    assert [c['name'] for c in moving['more_matrices'][0]['cells']] == ['straight amplitude_x2']


def _row(cell, method, success):
    stat = {'median': 1.5, 'mean': 1.5, 'p90': 2.0, 'n': 1}
    return {'cell': cell, 'method': method, 'success_rate': success,
            'time_to_2m_ratio': stat, 'final_distance_m': stat}


def test_report_shows_every_matrix_block_by_motion_with_missing_rows_as_a_dash(tmp_path):
    stationary = [{'name': 'amplitude_x2', 'motion': 'stationary', 'label': 'amplitude x 2'},
                  {'name': 'sigma_x2', 'motion': 'stationary', 'label': 'sigma x 2'}]
    moving = [{'name': 'straight amplitude_x2', 'motion': 'straight', 'label': 'amplitude x 2'}]
    part = {'seeds': [0], 'methods': ['mts', 'esc', 'gdts'], 'cells': [], 'rows': [],
            'tuning': {},
            'matrix': {'seeds': [0, 1], 'cells': stationary,
                       'rows': [_row('amplitude_x2', 'mts', 1.0),
                                _row('amplitude_x2', 'esc', 0.5),
                                _row('sigma_x2', 'mts', 0.0)]},   # no esc row for sigma x 2
            'more_matrices': [{'seeds': [0, 1, 2], 'cells': moving,
                               'rows': [_row('straight amplitude_x2', 'esc', 1.0)]}]}
    text = '\n'.join(_part7({'part7': part}, tmp_path / 'r.md'))
    lines = text.splitlines()
    assert 'The mismatch matrix, stationary source' in text and '2 seeds a cell' in text
    assert 'The mismatch matrix, straight source' in text and '3 seeds a cell' in text
    assert '| mismatch | mts | esc |' in lines   # gdts ran in no cell of the block: no column
    assert '| sigma x 2 | 0%, 1.50, 1.50 | - |' in lines
    assert '| mismatch | esc |' in lines
    assert '| amplitude x 2 | 100%, 1.50, 1.50 |' in lines
    part['paths'] = {'mts': {'path': [[0.0, 0.0], [1.0, 1.0]], 'truth_path': [[5.0, 5.0]],
                             'cell': 'stationary', 'seed': 0}}
    peers.plot(part, tmp_path / 'p.png')   # the figure takes every block too
    assert (tmp_path / 'p.png').stat().st_size > 0
    del part['matrix'], part['more_matrices']   # the paper cells alone: no matrix table
    assert 'The mismatch matrix' not in '\n'.join(_part7({'part7': part}, tmp_path / 'r.md'))
