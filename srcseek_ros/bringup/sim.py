"""
``sim``: the whole simulated graph as separate processes over DDS, recorded and summarised.

``python -m srcseek_ros sim --params FILE [--set NAME=VALUE ...] [--strategy S]
[--method M] [--tick-source odometry|timer] [--duration S] [--rtf X] [--out DIR]
[--namespace NS] [--domain-id N] [--isolated-clock] [--composed] [--executor E]``

Starts plant, field, estimator, guidance and recorder, each its own process (what a launch
file would do), on localhost discovery in a domain of their own (claimed unless
``--domain-id`` or ``ROS_DOMAIN_ID`` says otherwise).  The plant starts simulated time only
once every other node (and this bring-up's monitor) subscribes to ``odom``.  The monitor
(an in-process node on sim time) ends the run when guidance reports ``converged`` or the
simulated duration has elapsed - at the duration only where guidance watches its stops
(``guidance.resume_sigma`` > 0: held still, it seeks again if the readings fall, as the
batch simulator's runs do; :func:`ends_at_stop`); then the children are stopped in order
(guidance first, so it sends a zero Twist; recorder last, so the bag is complete) and a
summary is printed and written to ``OUT/summary.json`` beside the bag ``OUT/bag``.
``--set`` overrides a core parameter of the params file as ``batch --set`` does, and goes
only to the nodes that declare it (``truth.*`` to ``field`` alone).

Several agents in one domain: give each its own ``--namespace``.  ``/clock`` is absolute,
so two plants would both drive it; ``--isolated-clock`` remaps it to ``NS/clock`` for all
of that agent's nodes, giving each agent its own simulated timeline (no shared time, no
crosstalk).  ``--composed`` runs the same node classes in this process instead, on one
rclpy executor (:mod:`srcseek_ros.bringup.composed`), with the same outputs, readiness
and stop order.  Exit code: 0 converged or duration reached, 1 a node died or did not stop
cleanly, 2 bad arguments (with ``--composed`` also a node refusing its parameters at
start-up, its one line on stderr), 3 wall-clock timeout, 130 interrupted.
"""

import argparse
from datetime import datetime
import importlib
import math
import os
from pathlib import Path
import sys
import time
from typing import Dict, List, Optional, Tuple


from srcseek_ros.batch import load_scenario_params, parse_overrides
from srcseek_ros.bringup import composed, dds_profile
from srcseek_ros.bringup.common import finish, MONITOR, Monitor, prepare_out, settle_estimates, \
    start_monitor, Stop, stop_monitor
from srcseek_ros.bringup.processes import node_command, ProcessGroup
from srcseek_ros.core.methods import METHODS
from srcseek_ros.core.params import flatten, load_yaml, ParamError, PARAMS as CORE_PARAMS
from srcseek_ros.core.scenario import truth_from
from srcseek_ros.nodes import estimator as estimator_node, field as field_node
from srcseek_ros.nodes import guidance as guidance_node, topics
from srcseek_ros.nodes._common import events_available, sensor_reliable_overrides
from srcseek_ros.nodes.readiness import format_pairs, matched_counts, Pair
from srcseek_ros.ros_env import claim_domain, graph_env

SIM_NODES = ('plant', 'field', 'estimator', 'guidance', 'recorder')
# Depth of the sensor subscriptions sim asks for (reliable: the simulated publishers are):
# deep where every message counts - 20 s of odometry at sim's 10 Hz (odometry_period),
# 2 s of wall time at 10x -
# (the field samples every odometry period, the estimator pairs every measurement with
# odometry, guidance's loops hold every reading); guidance's odometry 100 (5 s of it at
# the plant's 20 Hz default, 10 s at sim's 10 Hz): with
# ticks on odometry guidance takes its whole odometry queue at each callback, so a backlog
# shorter than the queue costs no control period, and a longer one is older than the
# pose timeout sim sets at 20x (6 s) anyway.  Measured with ticks on odometry (sim
# --params config/paper_stationary.yaml --rtf 20 --duration 150): depth 20 (1 s) merged
# 28 of 1,498 periods, each queue overflow of a guidance more than 50 wall ms behind.
DEEP = 200
SIM_SENSOR_DEPTH = {('guidance', topics.ODOM): 100}
# guidance.tick_source sim gives guidance unless the params file sets it (README, "Guidance
# ticks"; the node's own default, for robots, stays the timer).
SIM_TICK_SOURCE = 'odometry'
# The separate processes' executor unless --executor says otherwise: rclpy's EventsExecutor
# (experimental in Jazzy; the recorder takes its messages without MessageInfo there).  Measured
# on the 2-core host it cut each node's CPU to a third or a quarter and the measurement ->
# estimate latency by half at RTF 1, and kept the estimator in step at RTF 10 and 20 where
# the SingleThreadedExecutor fell 0.2-0.3 s behind under load (docs/BENCHMARKS.md 3b, 3c).
SIM_EXECUTOR = 'events'
# plant.max_estimate_lag sim gives the plant (s, simulated): ten measurement periods, a
# tenth of the estimator's queue (DEEP).
SIM_MAX_ESTIMATE_LAG = 2.0
RECORDED = (topics.ODOM, topics.CMD_VEL, topics.MEASUREMENT, topics.TRUTH, topics.ESTIMATE,
            topics.ESTIMATE_MARKERS, topics.ESTIMATE_FIELD, topics.ESTIMATE_FIELD_SD,
            topics.ESTIMATE_FIELD_SHAPE, topics.ESTIMATE_FIELD_SHAPE_SD,
            topics.SWITCH_POINT, topics.DIRECTION, topics.LAMBDA,
            topics.STATE, topics.CONVERGED, topics.GUIDANCE_MARKERS, topics.CLOCK,
            topics.DIAGNOSTICS)
# Wall seconds for every node to start and every endpoint pair to match (--startup-timeout):
# 10 Python processes importing rclpy on a loaded 2-core host took over 60 s.
STARTUP_TIMEOUT_S = 120.0


def graph_pairs(monitor: bool = True) -> List[Pair]:
    """
    Return every endpoint pair ``(TOPIC, NODE)`` matched before simulated time starts.

    Each node's inputs, everything the recorder keeps and (``monitor``) what the
    bring-up's monitor watches.
    """
    pairs = [(topics.MEASUREMENT, 'estimator'), (topics.MEASUREMENT, 'guidance'),
             (topics.ESTIMATE, 'guidance'), (topics.CMD_VEL, 'plant')]
    pairs += [(topics.ODOM, n) for n in ('field', 'estimator', 'guidance', 'recorder')]
    pairs += [(t, 'recorder') for t in RECORDED
              if t not in (topics.ODOM, topics.CLOCK, topics.DIAGNOSTICS)]
    if monitor:
        pairs += [(t, MONITOR) for t in (topics.ODOM, topics.STATE, topics.ESTIMATE,
                                         topics.SWITCH_POINT, topics.TRUTH)]
    return pairs


def read_all_params(path: str) -> Dict[str, object]:
    """Every parameter a params file sets, in any node section (flattened names)."""
    with open(path, 'r', encoding='utf-8') as f:
        doc = load_yaml(f)
    names: Dict[str, object] = {}
    for body in (doc or {}).values():
        if isinstance(body, dict) and isinstance(body.get('ros__parameters'), dict):
            names.update(flatten(body['ros__parameters']))
    return names


def declared_core_params(node: str) -> Tuple[str, ...]:
    """Core parameters node ``node`` declares (its module's ``CORE_PARAMS``)."""
    return tuple(getattr(importlib.import_module(f'srcseek_ros.nodes.{node}'),
                         'CORE_PARAMS', ()))


def overrides_by_node(p: Dict[str, object], overrides: Dict[str, object]
                      ) -> Dict[str, Dict[str, object]]:
    """``--set`` values, as checked in ``p``, for each node declaring them (truth: field)."""
    return {name: {k: p[k] for k in overrides if k in declared_core_params(name)}
            for name in SIM_NODES}


def normalize_namespace(ns: Optional[str]) -> str:
    """``a1`` or ``/a1/`` -> ``/a1``; empty stays empty."""
    ns = (ns or '').strip().strip('/')
    return f'/{ns}' if ns else ''


def default_out(namespace: str = '') -> Path:
    """Name a new timestamped run directory under ``runs/``."""
    stamp = datetime.now().strftime('%Y%m%d_%H%M%S_%f')
    suffix = namespace.strip('/').replace('/', '_')
    return Path('runs') / (f'sim_{stamp}_{suffix}' if suffix else f'sim_{stamp}')


def resolve_domain(domain_id: Optional[int]):
    """Domain id from the argument, else ROS_DOMAIN_ID, else a fresh claim (returned too)."""
    if domain_id is not None:
        return domain_id, None
    env_id = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if env_id:
        try:
            return int(env_id), None
        except ValueError:
            raise ParamError(f'ROS_DOMAIN_ID={env_id!r} is not an integer') from None
    claim = claim_domain()
    return claim.domain_id, claim


def ends_at_stop(p: Dict[str, object], given: Dict[str, object]) -> bool:
    """
    Whether ``sim`` ends the run at guidance's first stop (``converged``).

    Yes unless guidance watches its stops (``guidance.resume_sigma`` > 0, holding still at
    them: ``guidance.stop_on_converged``, the default): such a stop is not the end, since
    readings that fall while the agent holds mean the source moves and guidance seeks again.
    That run goes on to its duration, as the batch simulator's does, and is measured there.
    ``p``: the resolved core parameters (with ``--set``); ``given``: the params file's.
    """
    holds = given.get('guidance.stop_on_converged', next(
        s.default for s in guidance_node.NODE_PARAMS if s.name == 'guidance.stop_on_converged'))
    return not (float(p.get('guidance.resume_sigma', 0.0)) > 0.0 and bool(holds))


def run_graph(group: ProcessGroup, monitor: Monitor, executor, stop: Stop, duration: float,
              wall_timeout: float, expected: List[str],
              startup_timeout: float = STARTUP_TIMEOUT_S, end_at_stop: bool = True) -> str:
    """
    Spin the monitor until the run ends; return why: converged, duration, node_died...

    ``end_at_stop`` False: a stop does not end the run (:func:`ends_at_stop`).
    """
    wall0 = time.monotonic()
    while True:
        executor.spin_once(timeout_sec=0.05)
        if stop.requested:
            return 'interrupted'
        if group.dead():
            return 'node_died'
        if end_at_stop and monitor.state == 'converged':
            return 'converged'
        t = monitor.sim_time()
        if t >= duration:
            return 'duration'
        elapsed = time.monotonic() - wall0
        if elapsed > wall_timeout:
            return 'timeout'
        if t == 0.0 and elapsed > startup_timeout:
            names = {n for n, _ in monitor.get_node_names_and_namespaces()}
            missing = [n for n in expected if n not in names]
            monitor.matches.update(MONITOR, matched_counts(monitor))
            unmatched = monitor.matches.unmatched(graph_pairs())
            monitor.get_logger().error(
                f'simulated time never started after {startup_timeout:.0f} s; nodes not in '
                f'the graph: {missing or "none"}; unmatched endpoint pairs: '
                f'{", ".join(unmatched) or "none (check the plant log)"}')
            return 'startup_timeout'


def clock_publish_period(given: Dict[str, object]) -> float:
    """
    Return the /clock period ``sim`` gives the plant: guidance's control period.

    Only where that period is a whole number of plant steps (so every guidance tick still
    falls on a /clock message); otherwise 0, a /clock message every step.
    """
    step = float(given.get('plant.clock_period', 0.05))
    period = float(given.get('guidance.control_period',
                             CORE_PARAMS['guidance.control_period'].default))
    k = round(period / step)
    return k * step if k >= 1 and abs(k * step - period) <= 1e-9 * period else 0.0


def odometry_period(given: Dict[str, object]) -> float:
    """
    Return the odometry period ``sim`` gives the plant: the longest one nothing misses.

    The longest whole number of plant steps that divides both guidance's control period
    (guidance ticks on the first odometry of each period) and the measurement period (the
    field samples at an odometry pose, so every measurement then has odometry of its own
    stamp): 0.1 s for the paper's 0.1 s periods and 0.05 s steps, half the odometry
    messages of every subscriber.  The integration keeps ``plant.clock_period``.  One step
    where no longer period divides both.
    """
    step = float(given.get('plant.clock_period', 0.05))
    periods = [float(given.get(name, CORE_PARAMS[name].default))
               for name in ('guidance.control_period', 'sim.measurement_period')]

    def divides(k: int) -> bool:
        return all(abs(q / (k * step) - round(q / (k * step))) <= 1e-9 * q / (k * step)
                   for q in periods)
    longest = max(1, int(min(periods) / step + 1e-9))
    return next(k * step for k in range(longest, 0, -1) if k == 1 or divides(k))


def one_step_per_callback(given: Dict[str, object], composed: bool, tick_source: str) -> bool:
    """
    Whether ``sim`` gives the plant ``plant.max_catch_up_steps: 1`` (unless the file sets it).

    Composed: one executor runs the plant's timer only between the other nodes' callbacks;
    one step per callback keeps simulated time from running ahead of its subscribers (a
    short CPU slows time down instead of dropping samples).  Catching up (the plant's
    default) measured at load 6-7: 152 of 300 measurements dropped at 10x asked.  Guidance
    on its sim-time timer (``--tick-source timer``): a timer fires once per /clock jump, so a
    clock that catches up several steps at once merges the periods it jumps (measured at
    load 7, 10x: 594 of 991 periods merged, against 25-36 % one step per callback).
    """
    if 'plant.max_catch_up_steps' in given:
        return False
    return composed or tick_source == 'timer'


def sim_node_params(params_file: str, rtf: float, strategy: Optional[str], bag: Path,
                    monitor: bool = True, namespace: str = '') -> Dict[str, Dict[str, object]]:
    """
    Return what ``sim`` sets for each node beyond the params file (``launch/`` uses it too).

    ``monitor``: the bring-up's own monitor subscribes to ``odom`` (the plant waits for it).
    The sensor streams (odom, measurement) are subscribed reliable here: their simulated
    publishers are reliable, and a best-effort reader (the default, for real drivers) loses
    messages whenever a loaded host delays its process.  ``namespace``: of every node, as
    the overrides name the resolved topics.
    """
    sim_time = {'use_sim_time': True}
    reliable = {name: sensor_reliable_overrides(namespace, {
        topic: SIM_SENSOR_DEPTH.get((name, topic), DEEP) for topic in module.SENSOR_INPUTS})
        for name, module in (('field', field_node), ('estimator', estimator_node),
                             ('guidance', guidance_node))}
    plant = {'plant.publish_clock': True, 'plant.real_time_factor': rtf,
             # field, estimator, guidance, recorder (and this bring-up's monitor)
             'plant.wait_for_subscribers': 4 + int(monitor),
             'plant.wait_for_matched': format_pairs(graph_pairs(monitor))}
    guidance = dict(sim_time, **reliable['guidance'],
                    **({'guidance.strategy': strategy} if strategy else {}))
    given = read_all_params(params_file)
    # Ticks on odometry: one command per control period odometry reaches, however late
    # guidance handles it (a sim-time timer merges the periods guidance lags /clock by).
    if 'guidance.tick_source' not in given:
        guidance['guidance.tick_source'] = SIM_TICK_SOURCE
    # Timeouts are in sim seconds; at a high real-time factor a few tens of wall ms of
    # scheduling delay on a busy host would trip the defaults.  Scale them unless the
    # params file sets them.
    # /clock only as often as guidance's sim-time timer needs it (odometry and the
    # integration keep plant.clock_period): half the /clock traffic of every node.
    if 'plant.clock_publish_period' not in given:
        plant['plant.clock_publish_period'] = clock_publish_period(given)
    # Odometry only as often as guidance and the field use it (the integration keeps
    # plant.clock_period): measured at 20x, odometry was 100 of the graph's ~280 message
    # deliveries per simulated second (five subscribers at 20 Hz).
    if 'plant.odom_period' not in given:
        plant['plant.odom_period'] = odometry_period(given)
    # A graph behind the clock slows the clock instead of losing measurements.
    if 'plant.max_estimate_lag' not in given:
        plant['plant.max_estimate_lag'] = SIM_MAX_ESTIMATE_LAG
    if 'plant.cmd_timeout' not in given:
        plant['plant.cmd_timeout'] = max(0.5, 0.15 * rtf)
    if 'guidance.pose_timeout' not in given:
        guidance['guidance.pose_timeout'] = max(1.0, 0.3 * rtf)
    for name in ('guidance.measurement_timeout', 'guidance.estimate_timeout'):
        if name not in given:
            guidance[name] = max(2.0, 0.5 * rtf)
    # Stamps lag the receiving node's clock by the processing delay times the factor.
    skew = max(10.0, 3.0 * rtf)
    if 'guidance.max_stamp_skew' not in given:
        guidance['guidance.max_stamp_skew'] = skew
    estimator = dict(sim_time, **reliable['estimator'])
    if 'estimator.max_stamp_skew' not in given:
        estimator['estimator.max_stamp_skew'] = skew
    return {
        'plant': plant, 'field': dict(sim_time, **reliable['field']), 'estimator': estimator,
        'guidance': guidance,
        'recorder': dict(sim_time, **{'recorder.output': str(bag),
                                      'recorder.topics': list(RECORDED)}),
    }


def run_composed(params_file: str, node_params: Dict[str, Dict[str, object]],
                 remaps: List[str], ns: str, domain_id: int, out: Path,
                 summary: Dict[str, object], stop: Stop, duration: float, wall_timeout: float,
                 wall0: float, executor: str = 'single',
                 startup_timeout: float = STARTUP_TIMEOUT_S, end_at_stop: bool = True) -> int:
    """``sim --composed``: the same run with every node in this process (:mod:`composed`)."""
    node_file = composed.write_node_params(out / 'node_params.yaml', ns, node_params)
    try:
        graph, monitor = composed.start(domain_id, params_file, node_file, ns, remaps,
                                        SIM_NODES, out / 'logs' / 'composed.log', executor)
    except composed.StartupFailure as e:
        print(f'error: {e}', file=sys.stderr)
        return 2 if e.known else 1
    try:
        ended = run_graph(graph, monitor, graph, stop, duration, wall_timeout,
                          list(SIM_NODES), startup_timeout, end_at_stop)
        summary['ended'] = ended
        summary.update(monitor.summary())
        summary['sim_time_s'] = monitor.sim_time()
        summary['wall_time_s'] = time.monotonic() - wall0
        return finish(graph, ended, summary, out)
    finally:
        graph.stop_all()
        composed.shutdown(graph)


def parse_args(argv) -> argparse.Namespace:
    """Command line of ``sim``."""
    ap = argparse.ArgumentParser(
        prog='python -m srcseek_ros sim', description=__doc__.strip().split(
            '\n\n')[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--params', required=True, help='ROS 2 params YAML (config/paper_*.yaml)')
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                    help='override a core parameter of the params file, e.g. '
                    '--set truth.amplitude=24 (as batch --set)')
    ap.add_argument('--strategy', choices=('est', 'info', 'joint'),
                    help='override guidance.strategy')
    ap.add_argument('--method', choices=METHODS,
                    help="override guidance.method (the paper's switched_turn or a peer)")
    ap.add_argument('--tick-source', choices=('odometry', 'timer'),
                    help='override guidance.tick_source (default: the params file, else '
                    f'{SIM_TICK_SOURCE}: a tick on the first odometry of each control period)')
    ap.add_argument('--duration', type=float, help='sim seconds (default: sim.duration)')
    ap.add_argument('--rtf', type=float, default=10.0, help='real-time factor (default 10)')
    ap.add_argument('--out', type=Path, help='run directory (default runs/sim_<time>)')
    ap.add_argument('--namespace', default='', help='namespace of every node, e.g. a1')
    ap.add_argument('--domain-id', type=int, help='ROS domain id (default: claim a free one)')
    ap.add_argument('--isolated-clock', action='store_true',
                    help='remap /clock to NS/clock (one timeline per agent)')
    ap.add_argument('--startup-timeout', type=float, default=STARTUP_TIMEOUT_S,
                    help='wall seconds for the graph to get ready before time starts '
                    f'(default {STARTUP_TIMEOUT_S:.0f})')
    ap.add_argument('--composed', action='store_true',
                    help='run every node in this process on one executor (the rclpy '
                    'counterpart of a component container) instead of one process each')
    ap.add_argument('--executor', choices=('single', 'multi', 'events'),
                    help="events (the default of the separate processes): rclpy's "
                    'EventsExecutor in every node process and in the '
                    'monitor (about a quarter of the CPU per message, docs/BENCHMARKS.md '
                    "3b/3c); single: its SingleThreadedExecutor (--composed's default); "
                    'multi: its MultiThreadedExecutor (with --composed)')
    ap.add_argument('--wall-timeout', type=float,
                    help='give up after this many wall seconds (default the start-up '
                    'timeout + 3 x sim/rtf)')
    args = ap.parse_args(argv)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        ap.error('--duration must be > 0')
    if not (math.isfinite(args.rtf) and 0.01 <= args.rtf <= 1000.0):
        ap.error('--rtf must be in [0.01, 1000]')
    if not (math.isfinite(args.startup_timeout) and args.startup_timeout > 0):
        ap.error('--startup-timeout must be > 0')
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        ap.error('--domain-id must be in [0, 232]')
    if args.isolated_clock and not normalize_namespace(args.namespace):
        ap.error('--isolated-clock needs --namespace')
    if args.executor is None:
        # an rclpy without the EventsExecutor runs the processes as before
        args.executor = 'single' if args.composed or not events_available() else SIM_EXECUTOR
    if args.executor == 'multi' and not args.composed:
        ap.error('--executor multi needs --composed')
    if args.executor == 'events' and not events_available():
        ap.error('--executor events: this rclpy has no rclpy.experimental.EventsExecutor')
    if args.executor == 'events' and args.composed:
        ap.error('--executor events does not go with --composed: the one process spins a '
                 'SingleThreadedExecutor (or with multi a MultiThreadedExecutor)')
    return args


def main(argv=None) -> int:
    """Run the simulated graph once; see the module docstring."""
    args = parse_args(argv)
    wall0 = time.monotonic()
    claim = None
    try:
        params_file = str(Path(args.params).resolve())
        overrides = parse_overrides(args.set)
        p = load_scenario_params(params_file, overrides)
        truth_from(p)  # a truth the field node would refuse stops here, with its line
        duration = args.duration if args.duration is not None else p['sim.duration']
        ns = normalize_namespace(args.namespace)
        out = prepare_out(args.out if args.out is not None else default_out(ns))
        domain_id, claim = resolve_domain(args.domain_id)
    except (ValueError, OSError, RuntimeError) as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    remaps = [f'{topics.CLOCK}:={ns}{topics.CLOCK}'] if args.isolated_clock else []
    strategy = args.strategy or p['guidance.strategy']
    bag = out / 'bag'
    node_params = sim_node_params(params_file, args.rtf, args.strategy, bag, namespace=ns)
    if args.method:
        node_params['guidance']['guidance.method'] = args.method
    if args.tick_source:
        node_params['guidance']['guidance.tick_source'] = args.tick_source
    # --set values to the nodes that declare them (--strategy wins, as in batch).
    for name, values in overrides_by_node(p, overrides).items():
        node_params[name] = dict(values, **node_params[name])
    stop = Stop()
    env = graph_env(domain_id)
    # Reliable repairs in 20 ms rather than Fast DDS's 3 s heartbeat (dds_profile), for the
    # node processes and this process's own participants (monitor, composed graph).
    profile = dds_profile.apply(env, out)
    dds_profile.apply_here(env)
    summary: Dict[str, object] = {
        'params_file': params_file, 'overrides': {k: p[k] for k in overrides},
        'strategy': strategy, 'filter': p['estimator.filter'],
        'method': args.method or p['guidance.method'],
        'namespace': ns,
        'domain_id': domain_id, 'real_time_factor': args.rtf, 'duration_s': duration,
        'clock_topic': f'{ns}{topics.CLOCK}' if args.isolated_clock else topics.CLOCK,
        'bag': str(bag), 'summary': str(out / 'summary.json'), 'logs': str(out / 'logs'),
        'bringup': 'composed' if args.composed else 'processes',
        'dds_profile': str(profile) if profile else None}
    wall_timeout = args.wall_timeout or args.startup_timeout + 3.0 * duration / args.rtf
    given = read_all_params(params_file)
    end_at_stop = ends_at_stop(p, given)
    summary['stop_ends_run'] = end_at_stop
    tick_source = node_params['guidance'].get('guidance.tick_source',
                                              given.get('guidance.tick_source'))
    if one_step_per_callback(given, args.composed, tick_source):
        node_params['plant']['plant.max_catch_up_steps'] = 1
    if args.composed:
        summary['executor'] = args.executor
        try:
            return run_composed(params_file, node_params, remaps, ns, domain_id, out, summary,
                                stop, duration, wall_timeout, wall0, args.executor,
                                args.startup_timeout, end_at_stop)
        finally:
            if claim is not None:
                claim.release()
    summary['executor'] = args.executor
    context = monitor = executor = None
    group = ProcessGroup(env, out / 'logs')
    try:
        context, monitor, executor = start_monitor(domain_id, ns, True, remaps,
                                                   executor=args.executor)
        for name in SIM_NODES:
            group.start(name, node_command(name, params_file, node_params[name], remaps, ns,
                                           executor=args.executor))
        ended = run_graph(group, monitor, executor, stop, duration, wall_timeout,
                          list(SIM_NODES), args.startup_timeout, end_at_stop)
        summary['ended'] = ended
        summary.update(monitor.summary())
        summary['sim_time_s'] = monitor.sim_time()
        summary['wall_time_s'] = time.monotonic() - wall0
        code = finish(group, ended, summary, out,
                      lambda: settle_estimates(monitor, executor, summary))
        summary['wall_time_s'] = time.monotonic() - wall0
        return code
    finally:
        group.stop_all()
        stop_monitor(context, monitor, executor)
        if claim is not None:
            claim.release()
