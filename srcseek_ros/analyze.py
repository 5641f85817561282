"""
``analyze``: metrics, figures and a report of a recorded run, or a comparison of several.

    python -m srcseek_ros analyze BAG [--out DIR] [--namespace NS] [--topic-odom NAME ...]
    python -m srcseek_ros analyze A.json B.json C.json [--label est ...] --out DIR

One bag (a rosbag2 MCAP directory or a bare ``.mcap``) gives ``summary.json``, PNG figures
and ``report.md`` in ``--out`` (default: ``BAG_analysis`` beside the bag).  Without a
``source/truth`` topic everything that does not need the truth is still produced, and the
summary and report say what was skipped and why.  Several inputs, or any batch JSON
(``srcseek_ros batch --json``), give the comparison: estimation error and distance per
loop, one curve per input, side by side (``comparison.png``, ``comparison.json``,
``report.md``).  Exit status: 0 done, 1 an input cannot be read, 2 bad arguments.
"""

import argparse
import json
from pathlib import Path
import sys
from typing import Dict, Optional, Sequence

from srcseek_ros.analysis import figures, report
from srcseek_ros.analysis.bagread import (BagReadError, CONTRACT_TOPICS, read_run, RunSeries,
                                          TopicNames)
from srcseek_ros.analysis.summary import loop_curve, NO_ESTIMATE, NO_SWITCHES, NO_TRUTH, \
    summarize
from srcseek_ros.core.methods import METHODS
from srcseek_ros.core.metrics import summarize_runs


class AnalysisError(Exception):
    """An input that is neither a readable bag nor a batch JSON report."""


def add_topic_arguments(ap: argparse.ArgumentParser) -> None:
    """``--namespace``, ``--topic-KEY`` for every contract topic, ``--allow-truncated``."""
    ap.add_argument('--namespace', help='namespace of the recorded agent (default: detect)')
    for key, name in CONTRACT_TOPICS.items():
        ap.add_argument('--topic-' + key.replace('_', '-'), dest='topic_' + key,
                        metavar='NAME', help=f'topic for {name} (relative to the namespace, '
                        'or absolute)')
    ap.add_argument('--allow-truncated', action='store_true',
                    help='read the complete part of a truncated bag (with a warning)')


def topic_names_from(args: argparse.Namespace) -> TopicNames:
    """Build the :class:`TopicNames` the command line asks for."""
    overrides = tuple((key, getattr(args, 'topic_' + key)) for key in CONTRACT_TOPICS
                      if getattr(args, 'topic_' + key, None))
    return TopicNames(args.namespace, overrides)


def default_out(path: str) -> Path:
    """``BAG_analysis`` beside the bag (``run.mcap`` -> ``run_analysis``)."""
    p = Path(path.rstrip('/'))
    stem = p.stem if p.suffix == '.mcap' else p.name
    return p.parent / f'{stem}_analysis'


def _prepare_out(out: Path) -> Path:
    if out.exists() and not out.is_dir():
        raise AnalysisError(f'--out {out} exists and is not a directory')
    out.mkdir(parents=True, exist_ok=True)
    return out


def write_run_outputs(run: RunSeries, summary: dict, out: Path, estimate=None,
                      title: Optional[str] = None) -> Dict[str, str]:
    """Figures, ``summary.json`` and ``report.md`` of one run in ``out``; captions -> files."""
    made: Dict[str, str] = {}
    skipped = summary['skipped']
    sw = summary['switches']
    has_truth = run.truth is not None and len(run.truth) > 0
    est = run.estimate if estimate is None else estimate
    made['Trajectory: agent, source, estimate and switching points'] = figures.trajectory(
        run, out / 'trajectory.png', est).name
    if not has_truth:
        skipped['figure: source path in trajectory.png'] = NO_TRUTH
    loop_figs = (('estimation_error_m', 'estimation error (m)', 'Estimation error',
                  'error_vs_loop.png'),
                 ('distance_m', 'distance to source (m)', 'Distance to source',
                  'distance_vs_loop.png'))
    for key, ylabel, name, fname in loop_figs:
        if not sw:
            skipped[f'figure: {fname}'] = NO_SWITCHES
        elif not has_truth:
            skipped[f'figure: {fname}'] = NO_TRUTH
        elif key == 'estimation_error_m' and not len(est):
            skipped[f'figure: {fname}'] = NO_ESTIMATE
        else:
            made[f'{name} at the switching points vs loop index'] = figures.per_loop(
                sw, key, ylabel, name + ' per loop', out / fname).name
    if len(est):
        made['tr(P) of the estimate over time'] = figures.trace_p(run, out / 'trace_p.png',
                                                                  est).name
    else:
        skipped['figure: trace_p.png'] = NO_ESTIMATE
    if summary.get('field_estimate') is not None:
        made['Field parameters over time (+-2 sd)'] = figures.field_parameters(
            run.field, run.start_time, out / 'field_parameters.png').name
    summary['figures'] = sorted(made.values())
    with open(out / 'summary.json', 'w', encoding='utf-8') as f:
        json.dump(summary, f, indent=1)
    (out / 'report.md').write_text(report.run_report(summary, made, title), encoding='utf-8')
    return made


def analyze_bag(path: str, out: Path, names: TopicNames, allow_truncated: bool) -> dict:
    """Analyse one bag into ``out``; returns its summary."""
    run = read_run(path, names, allow_truncated=allow_truncated)
    summary = summarize(run)
    write_run_outputs(run, summary, _prepare_out(out))
    return summary


# -- comparison ------------------------------------------------------------------------------
def load_batch_json(path: str) -> dict:
    """Load a ``batch --json`` report, checked for the fields the comparison needs."""
    try:
        with open(path, 'r', encoding='utf-8') as f:
            doc = json.load(f)
    except OSError as e:
        raise AnalysisError(f'{path}: cannot be read: {e.strerror or e}') from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise AnalysisError(f'{path}: not valid JSON: {e}') from None
    runs = doc.get('runs') if isinstance(doc, dict) else None
    if not isinstance(runs, list) or not runs:
        raise AnalysisError(f'{path}: not a batch report (no "runs" list); make one with '
                            '"srcseek_ros batch --json"')
    for i, r in enumerate(runs):
        if not isinstance(r, dict) or not isinstance(r.get('switches'), list):
            raise AnalysisError(f'{path}: run {i} has no "switches" list')
    return doc


def _entry(path: str, names: TopicNames, allow_truncated: bool) -> dict:
    if path.endswith('.json'):
        doc = load_batch_json(path)
        p = doc.get('parameters') or {}
        runs = doc['runs']
        method = p.get('guidance.method') or runs[0].get('method') or 'switched_turn'
        # The paper's method is labelled by its strategy (as before peers existed); a
        # peer by its method name.
        label = (p.get('guidance.strategy') or Path(path).stem) if method == 'switched_turn' \
            else method
        return {'label': str(label), 'source': path, 'method': method,
                'strategy': p.get('guidance.strategy'),
                'switches': [r['switches'] for r in runs], 'summary': summarize_runs(runs)}
    s = summarize(read_run(path, names, allow_truncated=allow_truncated))
    if 'terminal_error_m' in s['skipped'] and s['skipped']['terminal_error_m'] == NO_TRUTH:
        raise AnalysisError(f'{path}: {NO_TRUTH}; the comparison needs it')
    return {'label': default_out(path).name[:-len('_analysis')], 'source': path,
            'method': None, 'strategy': None,
            'switches': [s['switches']], 'summary': summarize_runs([s['metrics']])}


def _method_order(entry: dict) -> int:
    """Position of an entry's method in :data:`METHODS` (bags: unknown, last)."""
    m = entry.get('method')
    return METHODS.index(m) if m in METHODS else len(METHODS)


def compare(inputs: Sequence[str], labels: Sequence[str], out: Path, names: TopicNames,
            allow_truncated: bool) -> dict:
    """Write the comparison of several inputs (bags or batch JSON) into ``out``."""
    entries = [_entry(p, names, allow_truncated) for p in inputs]
    if labels:
        if len(labels) != len(entries):
            raise AnalysisError(f'{len(labels)} --label for {len(entries)} inputs')
        for e, label in zip(entries, labels):
            e['label'] = label
    # Grouped by method (the paper's first, then the peers), inputs of one method in order.
    entries.sort(key=_method_order)
    seen: Dict[str, int] = {}
    for e in entries:
        n = seen[e['label']] = seen.get(e['label'], 0) + 1
        if n > 1:
            e['label'] = f'{e["label"]} ({n})'
    curves = {e['label']: {k: loop_curve(e['switches'], k)
                           for k in ('estimation_error_m', 'distance_m')} for e in entries}
    out = _prepare_out(out)
    fig = figures.comparison(curves, out / 'comparison.png').name
    doc = {'inputs': [{'label': e['label'], 'source': e['source'], 'method': e['method'],
                       'strategy': e['strategy'], 'summary': e['summary']}
                      for e in entries],
           'curves': curves, 'figure': fig}
    with open(out / 'comparison.json', 'w', encoding='utf-8') as f:
        json.dump(doc, f, indent=1)
    (out / 'report.md').write_text(report.comparison_report(entries, fig), encoding='utf-8')
    return doc


def build_parser() -> argparse.ArgumentParser:
    """Build the command line."""
    ap = argparse.ArgumentParser(prog='srcseek_ros analyze', description=__doc__.splitlines()[0])
    ap.add_argument('inputs', nargs='+', metavar='INPUT',
                    help='bag directory, .mcap file, or batch --json report')
    ap.add_argument('--out', help='output directory (default: BAG_analysis beside the bag; '
                    'comparison_analysis for several inputs)')
    ap.add_argument('--label', action='append', default=[],
                    help='curve label per input, in order (comparison)')
    add_topic_arguments(ap)
    return ap


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``analyze``."""
    args = build_parser().parse_args(argv)
    try:
        names = topic_names_from(args)
        comparing = len(args.inputs) > 1 or any(p.endswith('.json') for p in args.inputs)
        if comparing:
            out = Path(args.out or 'comparison_analysis')
            doc = compare(args.inputs, args.label, out, names, args.allow_truncated)
            for e in doc['inputs']:
                s = e['summary']
                print(f'{e["label"]}: {s["runs"]} run(s), median terminal error '
                      f'{report.fmt(s["terminal_error_m"]["median"])} m')
            print(f'wrote {out / "comparison.png"}, {out / "comparison.json"}, '
                  f'{out / "report.md"}')
            return 0
        out = Path(args.out) if args.out else default_out(args.inputs[0])
        summary = analyze_bag(args.inputs[0], out, names, args.allow_truncated)
    except (BagReadError, AnalysisError, ValueError) as e:
        print(f'error: {e}', file=sys.stderr)
        return 1
    except OSError as e:
        print(f'error: cannot write output: {e.strerror or e}: {e.filename or ""}',
              file=sys.stderr)
        return 1
    m = summary['metrics']
    print(f'{args.inputs[0]}: {m["loops"]} loops, path {m["path_length_m"]:.1f} m, terminal '
          f'error {report.fmt(m["terminal_error_m"])} m, final distance '
          f'{report.fmt(m["final_distance_m"])} m')
    for what, why in summary['skipped'].items():
        print(f'skipped {what}: {why}')
    for w in summary['warnings']:
        print(f'warning: {w}', file=sys.stderr)
    print(f'wrote {out}/summary.json, report.md and {len(summary["figures"])} figure(s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
