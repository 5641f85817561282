"""
``reestimate``: rerun the estimator offline on a recorded run with other settings.

    python -m srcseek_ros reestimate BAG --params FILE --json OUT [--set NAME=VALUE ...]
        [--out DIR] [--namespace NS] [--topic-odom NAME ...]

The bag's ``measurement`` messages are fused, in stamp order, by the core filter
(:func:`~srcseek_ros.core.estimators.make_estimator`: ``estimator.filter`` picks EKF, UKF or
particle filter) built from the params file (``field.*`` and ``ekf.*``, with the
``/**`` and ``estimator`` sections merged as the node reads them), each paired with the
odometry pose at its stamp exactly as the ``estimator`` node pairs it, by the same core
:class:`~srcseek_ros.core.pairing.Pairing` (interpolation between the neighbouring
odometry samples; a stamp past the last odometry waits, then is extrapolated at most
``estimator.max_extrapolation`` s; a stamp before the first is dropped); predict by the
stamp difference to the previous fused measurement, then update; the estimate after
each is kept, as the node publishes it (gated and weak readings too).  With the whole
odometry loaded first, a measurement waits only past the end of the recording.

The JSON holds the same metrics and per-switching-point series as ``analyze``'s
``summary.json`` for the re-estimated run (switching points, lambda and the agent's path
are the recorded ones: the guidance is not rerun), beside the recorded estimate's, so
estimator settings can be compared on one run without a ROS graph.  ``--out DIR`` also
writes the figures and report for the re-estimated run.  Exit status: 0 done, 1 the bag
cannot be read, 2 bad arguments or parameters.
"""

import argparse
import json
import math
from pathlib import Path
import sys
from typing import Dict, Optional, Sequence


from srcseek_ros.analysis.bagread import BagReadError, read_run, RunSeries, Series
from srcseek_ros.analysis.summary import summarize
from srcseek_ros.analyze import (add_topic_arguments, AnalysisError, topic_names_from,
                                 write_run_outputs)
from srcseek_ros.batch import parse_overrides
from srcseek_ros.core import pairing
from srcseek_ros.core import pose_buffer as pb
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.params import (load_yaml, ParamError, PARAMS as CORE_SCHEMA, ParamSpec,
                                     read_params_file, resolve)
from srcseek_ros.core.scenario import estimator_config_from, field_from
from srcseek_ros.core.unicycle import Pose2D

# The estimator node's pairing (core/pairing.py, shared with the node) and variance
# settings; srcseek_ros.nodes.estimator itself cannot be imported without rclpy.
NODE_PARAMS = {
    **{spec.name: spec for spec in pairing.PARAMS},
    'estimator.use_message_variance': ParamSpec(
        'estimator.use_message_variance', False, 'Use each message variance as R.'),
}
COMPARED = ('terminal_error_m', 'final_distance_m', 'min_distance_m', 'time_to_2m_s',
            'final_trace_p', 'estimates')


def load_params(path: str, overrides: Dict[str, object]) -> Dict[str, object]:
    """Load core and node parameters from a params file (estimator's view) plus overrides."""
    values = read_params_file(path, node_name='estimator')
    values.update(overrides)
    node = {name: spec.check(values.pop(name, spec.default))
            for name, spec in NODE_PARAMS.items()}
    # The estimator node's own settings that reestimate has no use for (markers, ...).
    values = {k: v for k, v in values.items()
              if not k.startswith('estimator.') or k in CORE_SCHEMA}
    return {**resolve(values, strict=False), **node}


def reestimate(run: RunSeries, p: Dict[str, object]) -> tuple:
    """Fuse the run's measurements with the EKF of ``p``; return estimates and counts."""
    ekf = make_estimator(field_from(p), estimator_config_from(p))
    odom = run.odom
    pairs = pairing.Pairing(max(2, len(odom)), p['estimator.pair_timeout'],
                            p['estimator.max_extrapolation'], p['estimator.pending_depth'])
    counts = {'measurements': len(run.measurement), 'fused': 0, 'exact': 0,
              'interpolated': 0, 'extrapolated': 0, 'unpaired': 0, 'gated': 0,
              'weak_signal': 0, 'bad_value': 0, 'not_newer': 0, 'bad_odometry': 0}
    for t, x, y, yaw in zip(odom['t'], odom['x'], odom['y'], odom['yaw']):
        ns = int(round(float(t) * pairing.NS_PER_S))
        if pairs.add_odometry(ns, Pose2D(float(x), float(y), float(yaw))) in (
                pb.NON_FINITE, pb.OUT_OF_ORDER):
            counts['bad_odometry'] += 1
    use_var = p['estimator.use_message_variance']
    m = run.measurement
    rows = []
    state = {'last_fused': None}

    def fuse(outcomes):
        for out in outcomes:
            if not out.paired:
                counts['unpaired'] += 1
                continue
            t, z, var = out.item
            counts[out.status] += 1
            if state['last_fused'] is not None:
                ekf.predict(t - state['last_fused'])
            state['last_fused'] = t
            result = ekf.update(z, out.pose.xy, variance=var if use_var else None)
            counts['fused'] += 1
            if not result.accepted:   # the node publishes the state after these too
                counts['weak_signal' if result.uninformative else 'gated'] += 1
            pos, cov = ekf.position, ekf.position_covariance
            rows.append((t, pos[0], pos[1], cov[0, 0], cov[0, 1], cov[1, 1]))

    last_t = None
    for t, z, var in zip(m['t'], m['z'], m['variance']):
        t, z, var = float(t), float(z), float(var)
        if not math.isfinite(z) or not math.isfinite(var) or var < 0.0 or \
                (use_var and var <= 0.0):
            counts['bad_value'] += 1
            continue
        if last_t is not None and t <= last_t:
            counts['not_newer'] += 1
            continue
        last_t = t
        pairs.add_measurement(int(round(t * pairing.NS_PER_S)), (t, z, var))
        fuse(pairs.drain())
    fuse(pairs.drain(flush=True))
    return Series.of(('t', 'x', 'y', 'pxx', 'pxy', 'pyy'), rows), counts


def build_parser() -> argparse.ArgumentParser:
    """Build the command line."""
    ap = argparse.ArgumentParser(prog='srcseek_ros reestimate',
                                 description=__doc__.strip().splitlines()[0])
    ap.add_argument('bag', help='bag directory or .mcap file')
    ap.add_argument('--params', required=True, help='ROS 2 params YAML with field.*, ekf.*')
    ap.add_argument('--json', required=True, help='write the results to this JSON file')
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                    help='override a parameter, e.g. --set estimator.process_noise=0.001')
    ap.add_argument('--out', help='also write figures and report.md of the re-estimated run')
    add_topic_arguments(ap)
    return ap


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``reestimate``."""
    args = build_parser().parse_args(argv)
    try:
        node_sets = [s for s in args.set if s.partition('=')[0] in NODE_PARAMS]
        overrides = parse_overrides([s for s in args.set if s not in node_sets])
        for item in node_sets:
            name, _, raw = item.partition('=')
            overrides[name] = load_yaml(raw)
        p = load_params(args.params, overrides)
        field_from(p)
        estimator_config_from(p)
    except (ParamError, ValueError) as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    try:
        run = read_run(args.bag, topic_names_from(args), allow_truncated=args.allow_truncated,
                       require=('odom', 'measurement'))
        estimate, counts = reestimate(run, p)
        if not len(estimate):
            raise AnalysisError(f'{args.bag}: no measurement could be fused '
                                f'({json.dumps(counts)})')
        result = summarize(run, estimate)
        recorded = summarize(run) if len(run.estimate) else None
        used = {k: v for k, v in p.items() if k.split('.')[0] in ('field', 'estimator')}
        doc = {'bag': run.path, 'params_file': str(Path(args.params).resolve()),
               'parameters': used, 'pairing': counts, 'reestimated': result,
               'recorded': recorded,
               'comparison': {k: {'recorded': None if recorded is None
                                  else recorded['metrics'].get(k),
                                  'reestimated': result['metrics'].get(k)} for k in COMPARED}}
        if args.out:
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            write_run_outputs(run, result, out, estimate, title='Re-estimated run')
        with open(args.json, 'w', encoding='utf-8') as f:
            json.dump(doc, f, indent=1)
    except (BagReadError, AnalysisError) as e:
        print(f'error: {e}', file=sys.stderr)
        return 1
    except (OSError, ValueError) as e:
        print(f'error: {e}', file=sys.stderr)
        return 1
    for k, v in doc['comparison'].items():
        print(f'{k}: recorded {v["recorded"]}, re-estimated {v["reestimated"]}')
    print(f'fused {counts["fused"]} of {counts["measurements"]} measurements '
          f'({counts["gated"]} gated, {counts["weak_signal"]} skipped as weak); '
          f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
