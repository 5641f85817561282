"""Figures of the benchmark (matplotlib, Agg), and the curves they plot (kept in the JSON)."""

from pathlib import Path
from typing import Dict, List, Optional, Sequence

import matplotlib
matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402,I202
import numpy as np  # noqa: E402

COLORS = {'est': 'tab:blue', 'info': 'tab:orange', 'joint': 'tab:green'}


def _carry_forward(series: List[Optional[float]], length: int) -> np.ndarray:
    """``series`` padded to ``length`` with its last value (a stopped run stays put)."""
    vals = [np.nan if v is None else float(v) for v in series[:length]]
    last = vals[-1] if vals else np.nan
    vals += [last] * (length - len(vals))
    return np.array(vals, dtype=float)


def band(series_list: Sequence[List[Optional[float]]], length: Optional[int] = None) -> dict:
    """Median and interquartile range across runs, index by index (carry-forward padding)."""
    if not series_list:
        return {'median': [], 'q25': [], 'q75': []}
    n = length if length is not None else max(len(s) for s in series_list)
    if n == 0:
        return {'median': [], 'q25': [], 'q75': []}
    mat = np.vstack([_carry_forward(s, n) for s in series_list])
    with np.errstate(all='ignore'):
        q25, med, q75 = np.nanpercentile(mat, [25, 50, 75], axis=0)
    return {'median': med.tolist(), 'q25': q25.tolist(), 'q75': q75.tolist()}


def loop_curves(runs: List[dict], max_loops: Optional[int] = None) -> Dict[str, dict]:
    """Per strategy: distance and estimation error vs loop index (median, IQR)."""
    out = {}
    for strategy in COLORS:
        group = [r for r in runs if r['strategy'] == strategy]
        if not group:
            continue
        n = max((len(r['loop_error_m']) for r in group), default=0)
        if max_loops is not None:
            n = min(n, max_loops)
        out[strategy] = {'distance_m': band([r['loop_distance_m'] for r in group], n),
                         'estimation_error_m': band([r['loop_error_m'] for r in group], n)}
    return out


def limit_curves(runs: List[dict]) -> Dict[str, dict]:
    """Per strategy: error, sqrt(tr CRB) (static and random-walk) and NEES vs time."""
    out = {}
    for strategy in COLORS:
        group = [r['limits']['series'] for r in runs
                 if r['strategy'] == strategy and r.get('limits')]
        if not group:
            continue
        longest = max(group, key=lambda s: len(s['t']))
        n = len(longest['t'])
        out[strategy] = {
            't': longest['t'],
            'error_m': band([s['error_m'] for s in group], n),
            'crb_static_rmse_m': band([list(np.sqrt(s['crb_static_tr_m2'])) for s in group], n),
            'crb_rw_rmse_m': band([list(np.sqrt(s['crb_rw_tr_m2'])) for s in group], n),
            'nees_mean': np.nanmean(np.vstack([_carry_forward(s['nees'], n) for s in group]),
                                    axis=0).tolist(),
        }
    return out


def _shade(ax, x, b, color, label, style='-'):
    x = np.asarray(x)
    ax.plot(x, b['median'], style, color=color, label=label, lw=1.4)
    if style == '-':
        ax.fill_between(x, b['q25'], b['q75'], color=color, alpha=0.2, lw=0)


def plot_loops(curves: Dict[str, dict], title: str, path: Path) -> None:
    """Distance and estimation error vs loop index, one curve per strategy."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    for strategy, c in curves.items():
        for ax, key in zip(axes, ('distance_m', 'estimation_error_m')):
            b = c[key]
            _shade(ax, np.arange(1, len(b['median']) + 1), b, COLORS[strategy], strategy)
    for ax, label in zip(axes, ('distance |s - x| (m)', 'estimation error |s_hat - s| (m)')):
        ax.set_yscale('log')
        ax.set_xlabel('loop (switching point) index')
        ax.set_ylabel(label)
        ax.grid(True, which='both', alpha=0.3)
        ax.legend()
    fig.suptitle(title + ' - median, interquartile band across seeds')
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_limits(curves: Dict[str, dict], title: str, path: Path, band95: tuple) -> None:
    """Achieved error vs sqrt(tr CRB), and the ensemble NEES with its 95% band."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    for strategy, c in curves.items():
        color = COLORS[strategy]
        _shade(axes[0], c['t'], c['error_m'], color, f'{strategy} error')
        _shade(axes[0], c['t'], c['crb_static_rmse_m'], color, f'{strategy} CRB static', ':')
        _shade(axes[0], c['t'], c['crb_rw_rmse_m'], color, f'{strategy} CRB rw', '--')
        axes[1].plot(c['t'], c['nees_mean'], color=color, label=strategy, lw=1.2)
    axes[0].set_ylabel('error, sqrt(tr CRB) (m)')
    axes[1].set_ylabel('NEES, mean over seeds')
    if band95[0] is not None:
        axes[1].axhspan(band95[0], band95[1], color='grey', alpha=0.25,
                        label='95% band (2 dof, mean of N)')
    for ax in axes:
        ax.set_yscale('log')
        ax.set_xlabel('time (s)')
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_sweep(rows: List[dict], title: str, xlabel: str, path: Path, logx: bool) -> None:
    """Success rate vs a swept value, one line per scenario and strategy."""
    fig, ax = plt.subplots(figsize=(6, 3.6), constrained_layout=True)
    keys = sorted({(r['motion'], r['strategy'], r.get('variant', '')) for r in rows})
    for motion, strategy, variant in keys:
        pts = sorted((r['value'], r['success_rate']) for r in rows
                     if (r['motion'], r['strategy'], r.get('variant', '')) ==
                     (motion, strategy, variant))
        style = '-' if motion == 'stationary' else '--'
        label = f'{motion} {strategy}' + (f' {variant}' if variant else '')
        ax.plot([p[0] for p in pts], [100 * p[1] for p in pts], style, marker='o',
                color=COLORS.get(strategy, 'k') if not variant else None, label=label)
    if logx:
        ax.set_xscale('log')
    ax.set_xlabel(xlabel)
    ax.set_ylabel('success (final distance <= 3 m), %')
    ax.set_ylim(-5, 105)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)


MOTION_COLORS = {'stationary': 'tab:blue', 'straight': 'tab:orange', 'circular': 'tab:green'}
FILTER_STYLES = {'extended': '-', 'unscented': '--', 'particle': ':'}


def plot_mismatch(rows: List[dict], cells: List[dict], title: str, path: Path) -> None:
    """Success against each kind of mismatch, one line per source motion and filter."""
    panels = [('amplitude', 'truth amplitude / model amplitude', True),
              ('sigma', 'truth sigma / model sigma', True),
              ('background', 'background, % of the peak', False),
              ('other', '', False)]
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.6), constrained_layout=True, sharey=True)
    by_key = {c['key']: c for c in cells}
    other = [k for k in ('amplitude_x1', 'anisotropic', 'far_start') if k in by_key]
    keys = sorted({(r['motion'], r['filter']) for r in rows})
    for ax, (group, xlabel, logx) in zip(axes, panels):
        for motion, kind in keys:
            sel = {r['cell']: r['success_rate'] for r in rows
                   if (r['motion'], r['filter']) == (motion, kind)}
            if group == 'other':
                pts = [(i, sel[k]) for i, k in enumerate(other) if sel.get(k) is not None]
            else:
                scale = 100.0 if group == 'background' else 1.0
                pts = sorted((scale * by_key[k]['value'], v) for k, v in sel.items()
                             if by_key[k]['group'] == group and v is not None)
            if pts:
                ax.plot([p[0] for p in pts], [100 * p[1] for p in pts],
                        FILTER_STYLES.get(kind, '-'), marker='o', ms=3,
                        color=MOTION_COLORS.get(motion), label=f'{motion} {kind}')
        if group == 'other':
            ax.set_xticks(range(len(other)))
            ax.set_xticklabels(['matched' if k == 'amplitude_x1' else k.replace('_', ' ')
                                for k in other])
            ax.set_xlim(-0.5, max(len(other) - 0.5, 0.5))
        else:
            ax.set_xlabel(xlabel)
            if logx:
                ax.set_xscale('log', base=2)
        ax.set_ylim(-5, 105)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel('success (final distance <= 3 m), %')
    labelled = [ax for ax in axes if ax.get_legend_handles_labels()[0]]
    if labelled:
        labelled[-1].legend(fontsize=6, loc='lower right')
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
