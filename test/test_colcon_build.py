"""``colcon build`` into a temporary directory gives what ``ros2 run`` needs."""

import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

from srcseek_ros.executables import EXECUTABLES

REPO = Path(__file__).resolve().parent.parent
COLCON = shutil.which('colcon') or str(Path(sys.executable).parent / 'colcon')


@pytest.fixture(scope='module')
def install(tmp_path_factory):
    if not os.path.exists(COLCON):
        pytest.fail('colcon is not installed (it is in requirements-test.txt)')
    base = tmp_path_factory.mktemp('colcon')
    done = subprocess.run(
        [COLCON, '--log-base', str(base / 'log'), 'build', '--base-paths', str(REPO),
         '--build-base', str(base / 'build'), '--install-base', str(base / 'install')],
        cwd=base, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    return base / 'install' / 'srcseek_ros'


def test_every_executable_is_installed_where_ros2_run_looks(install):
    lib = install / 'lib' / 'srcseek_ros'
    for name in EXECUTABLES:
        exe = lib / name
        assert exe.is_file() and os.access(exe, os.X_OK), name


def test_ament_index_and_share_files(install):
    assert (install / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / 'srcseek_ros').is_file()
    share = install / 'share' / 'srcseek_ros'
    assert (share / 'package.xml').is_file()
    for name in ('paper_stationary.yaml', 'paper_straight.yaml', 'paper_circular.yaml',
                 'robot_example.yaml'):
        assert (share / 'config' / name).is_file()
    # ros2 launch srcseek_ros sim.launch.py / robot.launch.py look in share/PKG/launch
    for name in ('sim.launch.py', 'robot.launch.py'):
        installed = share / 'launch' / name
        assert installed.is_file(), name
        assert installed.read_bytes() == (REPO / 'launch' / name).read_bytes()
    for name in ('srcseek.rviz', 'srcseek_foxglove.json'):
        assert (share / 'config' / 'viz' / name).is_file(), name


def test_installed_executable_runs_from_the_install(install, tmp_path):
    site = next((install / 'lib').glob('python3*/site-packages'))
    env = dict(os.environ)
    env['PYTHONPATH'] = str(site)
    env['AMENT_PREFIX_PATH'] = str(install)
    config = install / 'share' / 'srcseek_ros' / 'config' / 'paper_stationary.yaml'
    out = tmp_path / 'run.json'
    done = subprocess.run(
        [str(install / 'lib' / 'srcseek_ros' / 'batch'), '--params', str(config), '--seeds', '1',
         '--duration', '20', '--json', str(out), '--quiet'],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert out.is_file()
    probe = subprocess.run(
        [sys.executable, '-c', 'import srcseek_ros; print(srcseek_ros.__file__)'],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert probe.stdout.strip().startswith(str(site))
