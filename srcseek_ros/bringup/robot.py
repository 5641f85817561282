"""
``robot``: the onboard nodes (estimator, guidance, recorder) against a robot's own topics.

``python -m srcseek_ros robot --params FILE [--out DIR] [--use-sim-time] [--duration S]
[--strategy S]``

The robot's base driver and sensor driver already publish odometry and readings and take
velocity commands, under their own names.  The mapping from the graph's names to them is
part of the params file, in the section of this bring-up (``config/robot_example.yaml``)::

    robot_bringup:
      ros__parameters:
        robot:
          remaps: ['odom:=/wheel/odometry', 'cmd_vel:=/base/cmd_vel',
                   'measurement:=/gas_sensor/reading']
          namespace: ''            # namespace of the three nodes ('' = none)
          exit_on_converged: true  # stop everything once guidance reports converged

Each rule is a ROS remap ``FROM:=TO``, given to every node started (and the recorder
records under the remapped names).  Runs on wall time unless ``--use-sim-time``.  The
environment (``ROS_DOMAIN_ID``, discovery range) is taken as it is: on a robot, DDS must
reach the drivers.  Stop with Ctrl-C (the normal way): guidance first (zero Twist), the
recorder last.  Exit code: 0 stopped cleanly (converged, --duration or Ctrl-C), 1 a node
died or did not stop cleanly, 2 bad arguments or configuration.
"""

import argparse
from datetime import datetime
import math
import os
from pathlib import Path
import re
import sys
import time
from typing import Dict, List, Optional


from srcseek_ros.bringup.common import finish, prepare_out, start_monitor, Stop, \
    stop_monitor
from srcseek_ros.bringup.processes import node_command, ProcessGroup
from srcseek_ros.core.params import load, ParamError, read_params_file
from srcseek_ros.nodes import topics
from srcseek_ros.nodes._common import events_available
from srcseek_ros.ros_env import graph_env

ROBOT_NODES = ('estimator', 'guidance', 'recorder')
SECTION = 'robot_bringup'
RECORDED = (topics.ODOM, topics.CMD_VEL, topics.MEASUREMENT, topics.ESTIMATE,
            topics.ESTIMATE_MARKERS, topics.ESTIMATE_FIELD, topics.ESTIMATE_FIELD_SD,
            topics.ESTIMATE_FIELD_SHAPE, topics.ESTIMATE_FIELD_SHAPE_SD,
            topics.SWITCH_POINT, topics.DIRECTION, topics.LAMBDA,
            topics.STATE, topics.CONVERGED, topics.GUIDANCE_MARKERS)
_NAME = re.compile(r'^[~/A-Za-z_][A-Za-z0-9_/~{}]*$')


class RobotConfig:
    """The ``robot.*`` settings of the params file, checked."""

    def __init__(self, values: Dict[str, object], path: str):
        """Read ``robot.remaps``, ``robot.namespace``, ``robot.exit_on_converged``."""
        unknown = sorted(k for k in values if k.startswith('robot.') and k not in (
            'robot.remaps', 'robot.namespace', 'robot.exit_on_converged'))
        if unknown:
            raise ParamError(f'{path}: unknown robot parameter(s): {", ".join(unknown)}')
        remaps = values.get('robot.remaps', [])
        if not isinstance(remaps, list) or not all(isinstance(r, str) for r in remaps):
            raise ParamError(f'{path}: robot.remaps must be a list of "FROM:=TO" strings')
        for rule in remaps:
            src, sep, dst = rule.partition(':=')
            if not sep or not _NAME.match(src) or not _NAME.match(dst):
                raise ParamError(f'{path}: robot.remaps entry {rule!r} is not FROM:=TO '
                                 f'with two topic names')
        self.remaps: List[str] = list(remaps)
        ns = values.get('robot.namespace', '')
        if not isinstance(ns, str) or (ns.strip('/') and not _NAME.match(ns)):
            raise ParamError(f'{path}: robot.namespace must be a namespace string')
        self.namespace = f'/{ns.strip("/")}' if ns.strip('/') else ''
        exit_on = values.get('robot.exit_on_converged', True)
        if not isinstance(exit_on, bool):
            raise ParamError(f'{path}: robot.exit_on_converged must be true or false')
        self.exit_on_converged = exit_on


def unwatched_stop_warning(cfg: RobotConfig, core: Dict[str, object]) -> Optional[str]:
    """Return why a watched stop would never act (exit at the first stop), or None."""
    if cfg.exit_on_converged and float(core.get('guidance.resume_sigma', 0.0)) > 0.0:
        return ('robot.exit_on_converged is true, so the run ends at the first stop and '
                'guidance.resume_sigma (the watch that seeks again if the source moves) '
                'never acts; set robot.exit_on_converged: false to keep it')
    return None


def robot_env() -> Dict[str, str]:
    """Return this environment as it is (domain, discovery), plus what children need."""
    env = graph_env(0)
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOCALHOST_ONLY'):
        if key in os.environ:
            env[key] = os.environ[key]
        else:
            env.pop(key, None)
    return env


def robot_node_params(remaps: List[str], bag: Path, use_sim_time: bool = False,
                      strategy: Optional[str] = None) -> Dict[str, Dict[str, object]]:
    """Return what ``robot`` sets for each node beyond the params file (``launch/`` too)."""
    # The recorder is given the remapped names themselves, so it finds the drivers' topics
    # whether or not it applies remap rules to the names it polls the graph for.
    rules = dict(r.split(':=', 1) for r in remaps)
    recorded = [rules.get(t, t) for t in RECORDED]
    base = {'use_sim_time': use_sim_time}
    guidance = dict(base, **({'guidance.strategy': strategy} if strategy else {}))
    return {'estimator': base, 'guidance': guidance,
            'recorder': dict(base, **{'recorder.output': str(bag),
                                      'recorder.topics': recorded
                                      + ([topics.CLOCK] if use_sim_time else [])})}


def parse_args(argv) -> argparse.Namespace:
    """Command line of ``robot``."""
    ap = argparse.ArgumentParser(
        prog='python -m srcseek_ros robot', description=__doc__.strip().split(
            '\n\n')[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--params', required=True, help='params YAML with a robot_bringup section')
    ap.add_argument('--out', type=Path, help='run directory (default runs/robot_<time>)')
    ap.add_argument('--use-sim-time', action='store_true',
                    help='run the nodes on /clock (a simulator or bag replay)')
    ap.add_argument('--duration', type=float, default=0.0,
                    help='stop after this many node-clock seconds from the first guidance '
                    'state, i.e. once the nodes are up (default 0: no limit)')
    ap.add_argument('--no-record', action='store_true', help='do not start the recorder')
    ap.add_argument('--executor', choices=('single', 'events'), default='single',
                    help="rclpy's SingleThreadedExecutor (default) or its EventsExecutor in "
                    'every node and the monitor (as sim --executor)')
    ap.add_argument('--strategy', choices=('est', 'info', 'joint'),
                    help='override guidance.strategy')
    args = ap.parse_args(argv)
    if args.executor == 'events' and not events_available():
        ap.error('--executor events: this rclpy has no rclpy.experimental.EventsExecutor')
    if not (math.isfinite(args.duration) and args.duration >= 0.0):
        ap.error('--duration must be >= 0')
    return args


def main(argv=None) -> int:
    """Run the onboard nodes until converged, --duration, Ctrl-C or a node dies."""
    args = parse_args(argv)
    wall0 = time.monotonic()
    try:
        params_file = str(Path(args.params).resolve())
        core = load(params_file)
        cfg = RobotConfig(read_params_file(params_file, SECTION), params_file)
        warning = unwatched_stop_warning(cfg, core)
        if warning:
            print(f'warning: {warning}', file=sys.stderr)
        domain_id = int(os.environ.get('ROS_DOMAIN_ID', '0') or 0)
        stamp = datetime.now().strftime('%Y%m%d_%H%M%S_%f')
        out = prepare_out(args.out if args.out is not None else Path('runs') / f'robot_{stamp}')
    except (ParamError, OSError, ValueError) as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    bag = out / 'bag'
    node_params = robot_node_params(cfg.remaps, bag, bool(args.use_sim_time), args.strategy)
    names = [n for n in ROBOT_NODES if not (args.no_record and n == 'recorder')]
    summary: Dict[str, object] = {
        'params_file': params_file, 'namespace': cfg.namespace, 'remaps': cfg.remaps,
        'use_sim_time': bool(args.use_sim_time), 'domain_id': domain_id,
        'bag': None if args.no_record else str(bag), 'summary': str(out / 'summary.json'),
        'logs': str(out / 'logs')}
    stop = Stop()
    group = ProcessGroup(robot_env(), out / 'logs')
    context = monitor = executor = None
    summary['executor'] = args.executor
    try:
        context, monitor, executor = start_monitor(domain_id, cfg.namespace,
                                                   bool(args.use_sim_time), cfg.remaps,
                                                   watch_truth=False, confine=False,
                                                   executor=args.executor)
        for name in names:
            group.start(name, node_command(name, params_file, node_params[name], cfg.remaps,
                                           cfg.namespace, executor=args.executor))
        t0 = None
        ended = ''
        while not ended:
            executor.spin_once(timeout_sec=0.05)
            t = monitor.sim_time()
            if t0 is None and t > 0.0 and monitor.state:
                t0 = t  # the nodes are up: guidance has reported its first state
            if stop.requested:
                ended = 'interrupted'
            elif group.dead():
                ended = 'node_died'
            elif cfg.exit_on_converged and monitor.state == 'converged':
                ended = 'converged'
            elif args.duration and t0 is not None and t - t0 >= args.duration:
                ended = 'duration'
        summary['ended'] = ended
        summary.update(monitor.summary())
        summary['node_time_s'] = monitor.sim_time() - (t0 or 0.0)
        summary['wall_time_s'] = time.monotonic() - wall0
        code = finish(group, 'duration' if ended == 'interrupted' else ended, summary, out)
        return code
    finally:
        group.stop_all()
        stop_monitor(context, monitor, executor)
