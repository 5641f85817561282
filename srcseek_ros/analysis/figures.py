"""
Figures of a run and of a comparison, in the paper's style (matplotlib, no display).

Figures are built on :class:`matplotlib.figure.Figure` directly, never through pyplot,
so no GUI backend is touched and nothing global changes; PNGs are rendered by Agg.
Style: serif text, thin lines, light grid, the paper's plots (trajectory with the source
path and switching points, estimation error and distance per loop, tr(P) over time, the
field parameters over time, and the strategies side by side).
"""

from contextlib import contextmanager
from pathlib import Path
from typing import Dict, Iterator, List, Optional, Sequence

from cycler import cycler
from matplotlib import rc_context
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np

from srcseek_ros.analysis.bagread import FIELD_PARAMS, RunSeries, Series

STYLE = {
    'font.family': 'serif', 'font.serif': ['DejaVu Serif'], 'font.size': 9,
    'axes.labelsize': 9, 'axes.titlesize': 9, 'legend.fontsize': 8, 'lines.linewidth': 1.0,
    'axes.grid': True, 'grid.alpha': 0.3, 'grid.linewidth': 0.5, 'savefig.dpi': 150,
    'legend.framealpha': 0.9, 'axes.prop_cycle': cycler(
        color=['#1f4e9c', '#c0392b', '#2e8b57', '#e67e22', '#7d3c98', '#555555']),
}
SINGLE = (5.0, 3.6)
SQUARE = (5.0, 5.0)
WIDE = (9.0, 3.6)
TALL = (5.0, 6.0)
FIELD_LABELS = {'amplitude': 'amplitude A', 'sigma': r'spread $\sigma$ (m)',
                'background': 'background b'}


@contextmanager
def _figure(path: Path, size=SINGLE, ncols: int = 1, nrows: int = 1) -> Iterator[List]:
    with rc_context(STYLE):
        fig = Figure(figsize=size, layout='constrained')
        FigureCanvasAgg(fig)
        axes = [fig.add_subplot(nrows, ncols, i + 1) for i in range(nrows * ncols)]
        yield axes
        fig.savefig(path)


def trajectory(run: RunSeries, path: Path, estimate=None) -> Path:
    """Agent path, source path (if known), estimate track and switching points."""
    est = run.estimate if estimate is None else estimate
    with _figure(path, SQUARE) as (ax,):
        o = run.odom
        ax.plot(o['x'], o['y'], color='#1f4e9c', lw=0.8, label='agent')
        ax.plot(o['x'][:1], o['y'][:1], '^', color='#1f4e9c', ms=6, label='agent start')
        if run.truth is not None and len(run.truth):
            tr = run.truth
            ax.plot(tr['x'], tr['y'], '--', color='#c0392b', lw=1.2, label='source')
            ax.plot(tr['x'][-1:], tr['y'][-1:], '*', color='#c0392b', ms=11,
                    label='source (end)')
        if len(est):
            ax.plot(est['x'], est['y'], color='#e67e22', lw=0.8, alpha=0.9, label='estimate')
            ax.plot(est['x'][-1:], est['y'][-1:], 'x', color='#e67e22', ms=8, mew=1.5,
                    label='estimate (end)')
        if len(run.switch):
            ax.plot(run.switch['x'], run.switch['y'], '.', color='black', ms=4,
                    label='switching points')
        ax.set_aspect('equal', adjustable='datalim')
        ax.set_xlabel('x (m)')
        ax.set_ylabel('y (m)')
        ax.set_title('Trajectory')
        ax.legend(loc='best')
    return path


def per_loop(switches: Sequence[dict], key: str, ylabel: str, title: str, path: Path,
             log: bool = False) -> Path:
    """One quantity of the switch series against the loop index."""
    pts = [(s['loop'], s[key]) for s in switches if s.get(key) is not None]
    with _figure(path) as (ax,):
        if pts:
            loops, vals = zip(*pts)
            ax.plot(loops, vals, '-o', ms=2.5)
        ax.set_xlabel('loop index')
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        if log:
            ax.set_yscale('log')
        ax.set_ylim(bottom=None if log else 0.0)
    return path


def trace_p(run: RunSeries, path: Path, estimate=None) -> Path:
    """tr(P) of the estimate over time (log scale), switching times marked."""
    est = run.estimate if estimate is None else estimate
    t0 = run.start_time
    with _figure(path) as (ax,):
        ax.plot(est['t'] - t0, est['pxx'] + est['pyy'], color='#1f4e9c', label='tr(P)')
        if len(run.switch):
            ax.plot(run.switch['t'] - t0, np.interp(run.switch['t'], est['t'],
                                                    est['pxx'] + est['pyy']),
                    '.', color='black', ms=3, label='switching points')
        ax.set_yscale('log')
        ax.set_xlabel('time (s)')
        ax.set_ylabel(r'tr(P) (m$^2$)')
        ax.set_title('Estimate covariance')
        ax.legend(loc='best')
    return path


def field_parameters(field: Series, t0: float, path: Path) -> Path:
    """Plot the estimator's A, sigma and b over time, stacked, each with a +-2 sd band."""
    t = field['t'] - t0
    with _figure(path, TALL, nrows=len(FIELD_PARAMS)) as axes:
        for ax, name in zip(axes, FIELD_PARAMS):
            value, sd = field[name], field[name + '_sd']
            line, = ax.plot(t, value, label='estimate')
            ax.fill_between(t, value - 2 * sd, value + 2 * sd, color=line.get_color(),
                            alpha=0.18, lw=0, label=r'$\pm$2 sd')
            ax.set_ylabel(FIELD_LABELS[name])
            if ax is not axes[0]:
                ax.sharex(axes[0])
        axes[0].set_title('Field parameters over time')
        axes[0].legend(loc='best')
        axes[-1].set_xlabel('time (s)')
    return path


def comparison(curves: Dict[str, Dict[str, Dict[str, list]]], path: Path,
               title: Optional[str] = None) -> Path:
    """
    Estimation error and distance per loop, one curve per input, side by side.

    ``curves[label][key]`` is a :func:`summary.loop_curve` result for ``key`` =
    ``estimation_error_m`` and ``distance_m``; with several runs per input the line is the
    median and the band the interquartile range.
    """
    panels = (('estimation_error_m', 'estimation error (m)', 'Estimation error'),
              ('distance_m', 'distance to source (m)', 'Distance to source'))
    with _figure(path, WIDE, ncols=2) as axes:
        for ax, (key, ylabel, name) in zip(axes, panels):
            for label, by_key in curves.items():
                c = by_key.get(key) or {}
                if not c.get('loop'):
                    continue
                n = max(c['n'])
                line, = ax.plot(c['loop'], c['median'], label=label + (f' (median of {n})'
                                                                       if n > 1 else ''))
                if n > 1:
                    ax.fill_between(c['loop'], c['q25'], c['q75'], color=line.get_color(),
                                    alpha=0.18, lw=0)
            ax.set_xlabel('loop index')
            ax.set_ylabel(ylabel)
            ax.set_title(name)
            ax.set_ylim(bottom=0.0)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(loc='best')
        if title:
            axes[0].figure.suptitle(title)
    return path
