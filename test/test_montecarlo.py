"""
The Monte Carlo engine: Dask clusters give the in-process runs, seed for seed.

The cluster tests start a real ``distributed`` LocalCluster (two worker processes, one
thread each) on loopback; they cost a few seconds of start-up each.
"""

import subprocess
import sys

import pytest

from srcseek_ros.batch import load_scenario_params, run_batch
from srcseek_ros.montecarlo import ClusterError, Engine, map_ordered, parse_address, \
    run_differences

STATIONARY = 'config/paper_stationary.yaml'
SEEDS = [3, 0, 7, 7]  # out of order and repeated: results must follow the task list


def _square(x):
    return x * x


@pytest.fixture(scope='module')
def params():
    return load_scenario_params(STATIONARY, {'sim.duration': 40.0})


@pytest.fixture(scope='module')
def in_process(params):
    return run_batch(params, SEEDS)


def test_run_differences_ignores_wall_time_only():
    a = [{'seed': 1, 'wall_time_s': 0.1, 'realtime_factor': 900.0, 'x': [1.0, {'y': 2}]}]
    b = [{'seed': 1, 'wall_time_s': 0.7, 'realtime_factor': 120.0, 'x': [1.0, {'y': 2}]}]
    assert run_differences(a, b) == []
    assert run_differences(a, [dict(b[0], x=[1.0, {'y': 2.0000000001}])]) == [
        '[0].x[1].y: 2 != 2.0000000001']
    assert run_differences(a, [dict(b[0], seed=2)]) == ['[0].seed: 1 != 2']
    assert run_differences(a, a + a) == ['run count: 1 != 2']
    assert run_differences([{'a': float('nan')}], [{'a': float('nan')}]) == []
    assert run_differences([{'a': 1}], [{'b': 1}]) == ['[0].a: only in a', '[0].b: only in b']


def test_in_process_and_pool_keep_task_order():
    tasks = [5, 1, 4, 1]
    seen = []
    assert map_ordered(_square, tasks, progress=lambda d, n, r: seen.append((d, n))) == \
        [25, 1, 16, 1]
    assert seen == [(1, 4), (2, 4), (3, 4), (4, 4)]
    with Engine('pool', workers=2) as eng:
        assert eng.map_tasks(_square, tasks) == [25, 1, 16, 1]


def test_local_cluster_equals_in_process_seed_for_seed(params, in_process):
    done = []
    with Engine('local', workers=2) as eng:
        on_cluster = run_batch(params, SEEDS, lambda d, n, r: done.append(r['seed']), eng)
    assert [r['seed'] for r in on_cluster['runs']] == SEEDS
    assert sorted(done) == sorted(SEEDS)
    assert run_differences(in_process['runs'], on_cluster['runs']) == []
    assert on_cluster['summary']['engine'].startswith('local Dask cluster of 2')
    # the summary differs only in wall time and where it ran
    wall = {'wall_time_total_s', 'realtime_factor', 'engine'}
    assert run_differences([in_process['summary']], [on_cluster['summary']],
                           ignore=frozenset(wall)) == []


def test_cluster_by_address_equals_in_process(params, in_process):
    from distributed import LocalCluster
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host='127.0.0.1',
                      scheduler_port=0, dashboard_address=None) as cluster:
        with Engine('address', address=cluster.scheduler_address) as eng:
            remote = run_batch(params, SEEDS, engine=eng)
    assert run_differences(in_process['runs'], remote['runs']) == []


@pytest.mark.parametrize('bad', ['127.0.0.1:8786', 'tcp://nohost', 'http://127.0.0.1:8786',
                                 'tcp://127.0.0.1:99999', 'tcp://127.0.0.1:8786/x', ''])
def test_unparseable_addresses_are_refused(bad):
    with pytest.raises(ClusterError, match='tcp://HOST:PORT'):
        parse_address(bad)


def _free_port():
    import socket
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


@pytest.mark.parametrize('address', ['tcp://127.0.0.1:{port}', 'tcp//127.0.0.1:8786'])
def test_bad_cluster_address_one_line_exit_2(address, tmp_path):
    """Nothing listening on a loopback port, or no address at all: one line, exit code 2."""
    address = address.format(port=_free_port())
    for tool in (['batch', '--params', STATIONARY, '--seeds', '2'],
                 ['bench', '--parts', '1', '--out', str(tmp_path)]):
        done = subprocess.run([sys.executable, '-m', 'srcseek_ros'] + tool +
                              ['--cluster', address], capture_output=True, text=True,
                              timeout=60)
        assert done.returncode == 2, done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith('error:'), done.stderr
        assert 'Traceback' not in done.stderr


def test_bench_on_a_local_cluster_gives_the_numbers_of_the_pool(tmp_path):
    """``bench --dask`` gives every part but 3 (cost) run for run as in process."""
    import json

    from srcseek_ros.bench import cli, compare
    common = ['--parts', '1,2,4,5,6,7', '--seeds', '1', '--sens-seeds', '1', '--pose-seeds',
              '1', '--duration', '20', '--no-ros', '--mismatch-cells', 'amplitude_x0.5',
              '--mismatch-motions', 'stationary', '--mismatch-filters', 'extended,particle']
    pool, dask = tmp_path / 'pool', tmp_path / 'dask'
    assert cli.main(common + ['--workers', '1', '--out', str(pool)]) == 0
    assert cli.main(common + ['--dask', '--workers', '2', '--out', str(dask)]) == 0
    runs = [json.loads((d / 'runs.json').read_text()) for d in (pool, dask)]
    assert len(runs[0]) > 0 and run_differences(*runs) == []
    res = json.loads((dask / 'bench.json').read_text())
    assert res['engine'].startswith('local Dask cluster of 2')
    assert {'part1', 'part4', 'part5', 'part6', 'part7'} <= set(res)
    assert compare.differences(pool, dask) == []
    assert compare.main([str(pool), str(dask)]) == 0
    # the figure paths differ by the output directory; a wall time does not count, a
    # missing row does
    res['wall_time_s'] += 1.0
    (dask / 'bench.json').write_text(json.dumps(res))
    assert compare.differences(pool, dask) == []
    # part 6's runs are compared run for run too: one changed final distance shows
    records = json.loads((dask / 'mismatch_runs.json').read_text())
    assert records and run_differences(
        json.loads((pool / 'mismatch_runs.json').read_text()), records) == []
    kept = records[0]['final_distance_m']
    records[0]['final_distance_m'] = kept + 1e-3
    (dask / 'mismatch_runs.json').write_text(json.dumps(records))
    assert any(d.startswith('mismatch_runs.json') for d in compare.differences(pool, dask))
    records[0]['final_distance_m'] = kept
    (dask / 'mismatch_runs.json').write_text(json.dumps(records))
    assert compare.differences(pool, dask) == []
    res['part6']['rows'].pop(0)
    (dask / 'bench.json').write_text(json.dumps(res))
    assert compare.differences(pool, dask) != []
    assert compare.main([str(pool), str(dask)]) == 1
    assert compare.main([str(pool), str(tmp_path / 'missing')]) == 2


def test_compare_sets_aside_the_checkout_a_params_file_came_from(tmp_path):
    """Two clones of one commit: the same config/NAME.yaml counts as the same file."""
    import json

    from srcseek_ros.bench import compare

    def write(name, config, value):
        out = tmp_path / name
        out.mkdir()
        (out / 'bench.json').write_text(json.dumps({'part6': {
            'config_files': {'uf': config}, 'rows': [{'success': value}]}}))
        return out
    a = write('a', '/work/main/config/unknown_field.yaml', 1.0)
    b = write('b', '/tmp/clone/config/unknown_field.yaml', 1.0)
    assert compare.differences(a, b) == []
    c = write('c', '/tmp/clone/config/paper_stationary.yaml', 1.0)
    d = write('d', '/tmp/clone/config/unknown_field.yaml', 0.5)
    assert any('config_files' in x for x in compare.differences(a, c))
    assert any('rows' in x for x in compare.differences(a, d))


def test_a_scheduler_without_workers_is_one_clear_error(monkeypatch):
    from distributed import LocalCluster

    from srcseek_ros import montecarlo
    monkeypatch.setattr(montecarlo, 'WORKER_TIMEOUT_S', 1.0)
    with LocalCluster(n_workers=0, host='127.0.0.1', scheduler_port=0,
                      dashboard_address=None) as cluster:
        with pytest.raises(ClusterError, match='has no workers'):
            with Engine('address', address=cluster.scheduler_address) as eng:
                eng.map_tasks(_square, [1, 2])
