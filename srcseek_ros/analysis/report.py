"""Markdown reports: a run's metrics, field estimate, figures, skipped items, switch points."""

from typing import Dict, List, Optional, Sequence

METRIC_ROWS = (
    ('terminal_error_m', 'terminal estimation error', 'm'),
    ('final_distance_m', 'final distance to source', 'm'),
    ('min_distance_m', 'minimum distance to source', 'm'),
    ('time_to_2m_s', 'time to within 2 m', 's'),
    ('path_length_m', 'path length', 'm'),
    ('loops', 'loops (switching points)', ''),
    ('duration_s', 'duration', 's'),
    ('final_trace_p', 'final tr(P)', 'm^2'),
    ('final_state', 'final guidance state', ''),
    ('stops', 'stops (guidance/converged)', ''),
    ('ends_at_stop', 'ends at its last stop (not sought again)', ''),
    ('measurements', 'measurements', ''),
    ('estimates', 'estimates', ''),
)
FIELD_ROWS = (('amplitude', 'amplitude A', 'field units'), ('sigma', 'spread sigma', 'm'),
              ('background', 'background b', 'field units'))
MAX_SWITCH_ROWS = 60


def fmt(value, digits: int = 3) -> str:
    """Format a value for a table cell: numbers rounded, None as a dash."""
    if value is None:
        return '-'
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return f'{value:.{digits}f}'
    if isinstance(value, (list, tuple)):
        return '(' + ', '.join(fmt(v, 2) for v in value) + ')'
    return str(value)


def _table(header: Sequence[str], rows: List[Sequence[str]]) -> List[str]:
    out = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    out += ['| ' + ' | '.join(r) + ' |' for r in rows]
    return out


def _field_section(field: Optional[dict]) -> List[str]:
    """Return the "Field estimate" section: final value and sd per parameter, or []."""
    if field is None:
        return []
    lines = ['## Field estimate', '']
    lines += _table(('parameter', 'final value', 'final sd', 'unit'),
                    [(name, fmt(field[key]['value'], 4), fmt(field[key]['sd'], 4), unit)
                     for key, name, unit in FIELD_ROWS])
    lines += ['', "The estimator's `estimate/field` and `estimate/field_sd` at "
              f'{fmt(field["time_s"], 1)} s ({field["samples"]} estimates); an sd of 0 is a '
              'known (configured) parameter.', '']
    return lines


def run_report(summary: dict, figures: Dict[str, str], title: Optional[str] = None) -> str:
    """Markdown for one run; ``figures`` maps captions to file names beside the report."""
    m = summary['metrics']
    lines = [f'# {title or "Run analysis"}', '', f'Bag: `{summary["bag"]}`', '']
    lines += ['## Metrics', '']
    lines += _table(('metric', 'value', 'unit'),
                    [(name, fmt(m.get(key)), unit) for key, name, unit in METRIC_ROWS])
    lines += ['', 'Times are relative to the run start '
              f'({fmt(summary["start_time_s"])} s on the bag clock).  Metrics are the core\'s '
              '(`srcseek_ros.core.metrics`); estimation error and distance are taken at the '
              'switching points, as in the paper.', '']
    lines += _field_section(summary.get('field_estimate'))
    if figures:
        lines += ['## Figures', '']
        for caption, name in figures.items():
            lines += [f'### {caption}', '', f'![{caption}]({name})', '']
    if summary.get('skipped'):
        lines += ['## Skipped', '']
        lines += [f'- **{what}**: {why}' for what, why in summary['skipped'].items()]
        lines.append('')
    if summary.get('warnings'):
        lines += ['## Warnings', '']
        lines += [f'- {w}' for w in summary['warnings']]
        lines.append('')
    sw = summary.get('switches') or []
    if sw:
        lines += ['## Switching points', '']
        rows = [(str(s['loop']), fmt(s['time_s'], 1), fmt(s['agent']), fmt(s['estimate']),
                 fmt(s['truth']), fmt(s['estimation_error_m']), fmt(s['distance_m']),
                 fmt(s['trace_p'], 4), fmt(s['lam'])) for s in sw[:MAX_SWITCH_ROWS]]
        lines += _table(('loop', 't (s)', 'agent', 'estimate', 'truth', 'error (m)',
                         'distance (m)', 'tr(P)', 'lambda'), rows)
        if len(sw) > MAX_SWITCH_ROWS:
            lines += ['', f'({len(sw) - MAX_SWITCH_ROWS} more in summary.json)']
        lines.append('')
    lines += ['## Topics', '']
    lines += _table(('topic', 'type', 'messages'),
                    [(f'`{n}`', t['type'], str(t['count']))
                     for n, t in summary['topics'].items()])
    return '\n'.join(lines) + '\n'


def comparison_report(entries: List[dict], figure: Optional[str]) -> str:
    """Markdown for a comparison; each entry has ``label``, ``source``, ``runs``, ``summary``."""
    lines = ['# Comparison', '']
    if figure:
        lines += [f'![error and distance per loop]({figure})', '',
                  'Lines: median over the runs of each input; bands: interquartile range.', '']
    rows = []
    for e in entries:
        s = e['summary']
        method = e.get('method') or '-'
        if method == 'switched_turn' and e.get('strategy'):
            method = f'switched_turn ({e["strategy"]})'
        rows.append((e['label'], method, f'`{e["source"]}`', str(s['runs']),
                     fmt(s['terminal_error_m']['median']), fmt(s['final_distance_m']['median']),
                     fmt(s['time_to_2m_s']['median'], 1),
                     fmt(s['success_rate'], 2), fmt(s['loops']['median'], 1)))
    lines += _table(('input', 'method', 'source', 'runs', 'median terminal error (m)',
                     'median final distance (m)', 'median time to 2 m (s)',
                     'success rate (<= 3 m)', 'median loops'), rows)
    return '\n'.join(lines) + '\n'
