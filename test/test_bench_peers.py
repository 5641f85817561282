"""Part 7's mismatch matrix, its report table and figure, and the terminal-orbit measurement."""

from srcseek_ros.bench import mismatch, peers
from srcseek_ros.bench.common import default_config_dir, preset_params
from srcseek_ros.bench.report import _part7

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
