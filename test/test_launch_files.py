"""
``launch/*.launch.py`` start what the ``sim`` and ``robot`` bring-ups start.

``launch`` and ``launch_ros`` are not installable here, so the files are not executed: they
are parsed (ast) and every name they use is checked against the package - the bring-up
tables and functions they import exist, every ``Node`` is of this package and iterates over
the bring-up's own node list, the launch arguments are declared, the default params file
exists - and what the imported functions give each node (parameters, remaps) is checked
against the nodes' declared parameters, the executables table and the bring-ups' commands.
"""

import ast
import importlib
from pathlib import Path

import pytest

from srcseek_ros.bringup import robot, sim
from srcseek_ros.bringup.processes import node_command
from srcseek_ros.core.params import PARAMS, read_params_file
from srcseek_ros.executables import EXECUTABLES
from srcseek_ros.nodes import topics
from srcseek_ros.nodes.readiness import format_pairs

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = {'sim': ROOT / 'launch' / 'sim.launch.py', 'robot': ROOT / 'launch' / 'robot.launch.py'}
TABLES = {'sim': ('srcseek_ros.bringup.sim', 'SIM_NODES', sim.SIM_NODES),
          'robot': ('srcseek_ros.bringup.robot', 'ROBOT_NODES', robot.ROBOT_NODES)}
ARGUMENTS = {'params_file', 'namespace', 'strategy', 'out'}


def parse(kind: str) -> ast.Module:
    return ast.parse(LAUNCH[kind].read_text(encoding='utf-8'), str(LAUNCH[kind]))


def calls(tree: ast.AST, func: str):
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and isinstance(n.func, ast.Name) and n.func.id == func]


def keyword(call: ast.Call, name: str):
    for k in call.keywords:
        if k.arg == name:
            return k.value
    return None


def declared_parameters(executable: str):
    """Every parameter name the node declares (core names and its own ParamSpecs)."""
    module = importlib.import_module(EXECUTABLES[executable])
    names = {'use_sim_time'}
    names.update(getattr(module, 'CORE_PARAMS', ()))
    # ROS 2's QoS override parameters, declared by rclpy for the sensor subscriptions
    names.update(f'qos_overrides./{topic}.subscription.{policy}'
                 for topic in getattr(module, 'SENSOR_INPUTS', ())
                 for policy in ('reliability', 'depth'))
    for attr in ('PARAMS', 'NODE_PARAMS'):
        for spec in getattr(module, attr, ()) or ():
            names.add(spec if isinstance(spec, str) else spec.name)
    return names


@pytest.mark.parametrize('kind', ['sim', 'robot'])
def test_launch_file_parses_and_imports_only_what_the_package_has(kind):
    tree = parse(kind)
    imported = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module.startswith('srcseek_ros'):
            module = importlib.import_module(node.module)
            for alias in node.names:
                assert hasattr(module, alias.name), f'{node.module} has no {alias.name}'
                imported[alias.name] = node.module
    module, table, _ = TABLES[kind]
    assert imported.get(table) == module
    # only the launch packages and the package itself (no stand-ins of launch)
    tops = {n.module.split('.')[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert tops <= {'srcseek_ros', 'launch', 'launch_ros', 'ament_index_python', 'datetime',
                    'pathlib'}, tops


@pytest.mark.parametrize('kind', ['sim', 'robot'])
def test_every_node_is_the_bring_ups_own_in_its_order(kind):
    tree = parse(kind)
    _, table, names = TABLES[kind]
    nodes = calls(tree, 'Node')
    assert len(nodes) == 1, 'one Node per entry of the bring-up table'
    node = nodes[0]
    package = keyword(node, 'package')
    assert isinstance(package, ast.Name) and package.id == 'PACKAGE'
    assigned = {t.id: ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
                for t in n.targets if isinstance(t, ast.Name) and t.id == 'PACKAGE'}
    assert assigned == {'PACKAGE': 'srcseek_ros'}
    executable = keyword(node, 'executable')
    assert isinstance(executable, ast.Name)
    comps = [c for c in ast.walk(tree) if isinstance(c, ast.ListComp) and c.elt is node]
    assert len(comps) == 1
    gen = comps[0].generators[0]
    assert isinstance(gen.iter, ast.Name) and gen.iter.id == table
    assert isinstance(gen.target, ast.Name) and gen.target.id == executable.id
    params = keyword(node, 'parameters')
    assert isinstance(params, ast.List) and len(params.elts) == 2
    for name in names:
        assert name in EXECUTABLES, name
    if kind == 'robot':
        assert keyword(node, 'remappings') is not None


@pytest.mark.parametrize('kind', ['sim', 'robot'])
def test_launch_arguments_and_default_params_file(kind):
    tree = parse(kind)
    args = {ast.literal_eval(c.args[0]) for c in calls(tree, 'DeclareLaunchArgument')}
    assert ARGUMENTS <= args, args
    used = {ast.literal_eval(c.args[0]) for c in calls(tree, 'LaunchConfiguration')}
    assert used == args, (used, args)
    joins = [c for c in ast.walk(tree) if isinstance(c, ast.Call)
             and isinstance(c.func, ast.Attribute) and c.func.attr == 'join'
             and any(isinstance(a, ast.Constant) and a.value == 'config' for a in c.args)]
    assert joins, 'the default params file comes from share/srcseek_ros/config'
    default = ast.literal_eval(joins[0].args[-1])
    assert (ROOT / 'config' / default).is_file(), default


def test_sim_launch_gives_the_nodes_what_sim_gives_them(tmp_path):
    """Same parameters as the bring-up, except the plant waits for no monitor's endpoints."""
    params_file = str(ROOT / 'config' / 'paper_stationary.yaml')
    bag = tmp_path / 'bag'
    by_sim = sim.sim_node_params(params_file, 10.0, 'info', bag)
    by_launch = sim.sim_node_params(params_file, 10.0, 'info', bag, monitor=False)
    assert list(by_launch) == list(sim.SIM_NODES) == list(by_sim)
    for name in sim.SIM_NODES:
        unknown = set(by_launch[name]) - declared_parameters(name)
        assert not unknown, f'{name} does not declare {unknown}'
    assert by_sim['plant'].pop('plant.wait_for_subscribers') == 5
    assert by_launch['plant'].pop('plant.wait_for_subscribers') == 4
    with_monitor = by_sim['plant'].pop('plant.wait_for_matched')
    without = by_launch['plant'].pop('plant.wait_for_matched')
    assert with_monitor == format_pairs(sim.graph_pairs(monitor=True))
    assert without == format_pairs(sim.graph_pairs(monitor=False))
    assert 'bringup_monitor' in with_monitor and 'bringup_monitor' not in without
    assert by_sim == by_launch
    assert by_launch['guidance']['guidance.strategy'] == 'info'


def test_robot_launch_gives_the_nodes_what_robot_gives_them(tmp_path):
    """Remaps of the params file, the recorder on the remapped names, declared parameters."""
    path = str(ROOT / 'config' / 'robot_example.yaml')
    cfg = robot.RobotConfig(read_params_file(path, robot.SECTION), path)
    params = robot.robot_node_params(cfg.remaps, tmp_path / 'bag', False, 'est')
    assert list(params) == list(robot.ROBOT_NODES)
    for name in robot.ROBOT_NODES:
        unknown = set(params[name]) - declared_parameters(name)
        assert not unknown, f'{name} does not declare {unknown}'
        assert node_command(name, path, params[name], cfg.remaps)[3] == name
    contract = {getattr(topics, a) for a in dir(topics) if a.isupper()}
    for rule in cfg.remaps:
        src, dst = rule.split(':=')
        assert src in contract, f'{src} is not a topic of the graph'
        assert dst in params['recorder']['recorder.topics']
    assert params['guidance']['guidance.strategy'] == 'est'
    assert set(PARAMS['guidance.strategy'].choices) == {'est', 'info', 'joint'}


def test_sim_and_robot_record_the_field_estimate(tmp_path):
    """Both bring-ups record estimate/field and its sd; sim waits for the recorder on them."""
    field = (topics.ESTIMATE_FIELD, topics.ESTIMATE_FIELD_SD)
    assert set(field) <= set(sim.RECORDED) and set(field) <= set(robot.RECORDED)
    assert {(t, 'recorder') for t in field} <= set(sim.graph_pairs(monitor=False))
    params = robot.robot_node_params([], tmp_path / 'bag', False, None)
    assert set(field) <= set(params['recorder']['recorder.topics'])


def test_sim_and_robot_are_siblings():
    """Robot imports what both share from bringup/common.py, nothing from bringup/sim.py."""
    tree = ast.parse((ROOT / 'srcseek_ros' / 'bringup' / 'robot.py').read_text())
    modules = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert 'srcseek_ros.bringup.sim' not in modules
    assert 'srcseek_ros.bringup.common' in modules
    for name in ('finish', 'prepare_out', 'start_monitor', 'Stop', 'Monitor'):
        assert not hasattr(sim, name) or getattr(sim, name) is getattr(
            importlib.import_module('srcseek_ros.bringup.common'), name)
