"""report_plots: the figures of the comparison report (Figs. 9-17 of the paper), from a Results.

``write_plots`` draws, into ``results.settings.out_dir``: tracking_joint{1,2,3}.png and
control_joint{1,2,3}.png (Figs. 12-17, the nominal plant), membership.png (Figs. 9-11: the IT2
sets of t2fsmc before tuning and ot2fsmc after), convergence.png (the WOA curve, if a history is
given) and robustness.png (the Monte Carlo, the corners and the nominal plant). The simulation
that fills the Results lives in ``report_sim``; these functions only draw what they are given.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from cylarm_controller_node import fuzzy

from .jsonio import numbers
from .labels import LAW_LABELS

if TYPE_CHECKING:
    from .report_sim import Results, Settings

JOINTS = (  # label, symbol, position unit, effort unit
    ('joint 1', 'theta1', 'rad', 'N m'),
    ('joint 2', 'l_c2', 'm', 'N'),
    ('joint 3', 'l_c3', 'm', 'N'),
)

DPI = 110
STYLE = {
    'smc': dict(color='tab:red', ls='-', lw=1.4),
    't1fsmc': dict(color='tab:orange', ls='--', lw=1.4),
    't2fsmc': dict(color='tab:blue', ls='-.', lw=1.4),
    'ot2fsmc': dict(color='tab:green', ls=':', lw=2.0),
}
SET_COLOURS = ('tab:purple', 'tab:blue', 'tab:gray', 'tab:orange', 'tab:red')
CORNER_MARKERS = ('v', '^', '<', '>')
ZOOM_WINDOW = 0.5  # s, the steady-state window of the control plots


def new_figure(nrows=1, ncols=1, size=(9.0, 6.5), **kw):
    """A figure of the reports' size and resolution, and its (nrows, ncols) axes."""
    fig = Figure(figsize=size, dpi=DPI, layout='constrained')
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def save_figure(fig: Figure, out_dir: Path, name: str) -> str:
    """Grid every axis, write `out_dir`/`name`; returns `name`."""
    for ax in fig.axes:
        ax.grid(True, alpha=0.3)
    fig.savefig(out_dir / name, dpi=DPI)
    return name


def _lines(ax, t, series: dict, zorder: dict | None = None, **kw):
    """One line per variant, in the variant's style (optionally its own zorder)."""
    for v, y in series.items():
        z = {} if zorder is None else {'zorder': zorder[v]}
        ax.plot(t, y, label=LAW_LABELS[v], **{**STYLE[v], **z, **kw})


def _zoom_window(settings: Settings) -> tuple[float, float]:
    """A ZOOM_WINDOW s window in the middle of the steady state."""
    s0 = settings.settle_time
    t0 = round(s0 + 0.5 * (settings.duration - s0 - ZOOM_WINDOW), 1)
    return t0, min(settings.duration, t0 + ZOOM_WINDOW)


def plot_tracking(results: Results, j: int, out_dir: Path) -> str:
    """Figs. 12-14: reference and q_j(t) of every variant, and |e_j(t)| on a log scale."""
    name, sym, unit, _ = JOINTS[j]
    eps = results.episodes
    t = next(iter(eps.values())).t
    fig, ((top,), (bottom,)) = new_figure(2, 1, sharex=True, height_ratios=(3, 2))
    top.plot(t, next(iter(eps.values())).r[0, :, j], color='black', lw=2.5, alpha=0.35,
             label='reference')
    _lines(top, t, {v: ep.q[0, :, j] for v, ep in eps.items()})
    top.set(ylabel=f'{sym} ({unit})',
            title=f'{name}: trajectory tracking, nominal plant (paper Fig. {12 + j})')
    fig.legend(*top.get_legend_handles_labels(), loc='outside upper center', ncol=5)
    _lines(bottom, t, {v: np.maximum(np.abs(ep.e[0, :, j]), 1e-12) for v, ep in eps.items()},
           lw=1.0)
    bottom.set(yscale='log', xlabel='t (s)', ylabel=f'|e| = |{sym}_d - {sym}| ({unit})')
    settle = results.settings.settle_time
    bottom.axvline(settle, color='gray', lw=0.8)
    bottom.text(settle, 0.97, ' steady state ->', transform=bottom.get_xaxis_transform(),
                va='top', fontsize=8, color='gray')
    return save_figure(fig, out_dir, f'tracking_joint{j + 1}.png')


def plot_control(results: Results, j: int, out_dir: Path) -> str:
    """Figs. 15-17: u_j(t) of every variant, whole episode and a steady-state zoom."""
    name, sym, _, eunit = JOINTS[j]
    eps = results.episodes
    t = next(iter(eps.values())).t
    fig, ((top,), (bottom,)) = new_figure(2, 1)
    u = {v: ep.u[0, :, j] for v, ep in eps.items()}
    # the widest chattering band behind, so that every variant stays visible
    tv = {v: float(ep.metrics.chattering[0, j]) for v, ep in eps.items()}
    z = {v: 2.0 + rank for rank, v in enumerate(sorted(tv, key=tv.get, reverse=True))}
    _lines(top, t, u, zorder=z, lw=0.8, drawstyle='steps-post')
    top.set(xlabel='t (s)', ylabel=f'u{j + 1} ({eunit})',
            title=f'{name}: control effort, nominal plant (paper Fig. {15 + j})')
    fig.legend(*top.get_legend_handles_labels(), loc='outside upper center', ncol=4)
    t0, t1 = _zoom_window(results.settings)
    k = (t >= t0) & (t <= t1)
    _lines(bottom, t[k], {v: y[k] for v, y in u.items()}, zorder=z, lw=1.1,
           drawstyle='steps-post')
    bottom.set(xlabel='t (s)', ylabel=f'u{j + 1} ({eunit})',
               title=f'zoom: {t0:g}-{t1:g} s (steady state; the effort is held per 10 ms period)')
    top.axvspan(t0, t1, color='gray', alpha=0.2)
    return save_figure(fig, out_dir, f'control_joint{j + 1}.png')


def _set_labels(ax, positions, names, close: float = 0.05):
    """Set names above the plot area; sets closer than `close` share one label ('S/M'), and
    neighbouring labels are staggered in height so that they stay legible."""
    positions = np.asarray(positions, dtype=float)
    groups: list[list[int]] = []
    for i in np.argsort(positions, kind='stable'):
        if groups and positions[i] - positions[groups[-1][-1]] < close:
            groups[-1].append(i)
        else:
            groups.append([i])
    for rank, g in enumerate(groups):
        ax.text(positions[g].mean(), 1.02 + 0.065 * (rank % 2), '/'.join(names[i] for i in g),
                ha='center', va='bottom', fontsize=9)
    ax.set_ylim(0, 1.2)


def _scales(values, units) -> str:
    return ' | '.join(f'{float(s):.3g} {u}' for s, u in zip(values, units))


def _input_sets(ax, values: dict, prefix: str, scale_name: str, units: tuple, title: str):
    """The five IT2 Gaussian sets of one input: upper MF solid, lower dashed, FOU shaded."""
    x = np.linspace(-1.0, 1.0, 401)
    c = values[f'{prefix}.c']
    lower, upper = fuzzy.it2_gaussian_grades(x, c, values[f'{prefix}.sigma_lower'],
                                             values[f'{prefix}.sigma_upper'])
    for i, (set_name, col) in enumerate(zip(fuzzy.INPUT_SET_NAMES, SET_COLOURS)):
        ax.fill_between(x, lower[:, i], upper[:, i], color=col, alpha=0.2, lw=0)
        ax.plot(x, upper[:, i], color=col, lw=1.5)
        ax.plot(x, lower[:, i], color=col, lw=1.2, ls='--')
    _set_labels(ax, fuzzy.set_centres(c), fuzzy.INPUT_SET_NAMES)
    ax.set(xlim=(-1.05, 1.05), ylabel='membership grade',
           xlabel=f'{title}, normalised\n({scale_name.split(".")[1]} = '
           f'{_scales(values[scale_name], units)})')


def _output_sets(ax, values: dict):
    """The interval centroids [lower, upper] of the output sets VS..VB."""
    lo, hi = values['fuzzy.kr_sets.lower'], values['fuzzy.kr_sets.upper']
    for i, (set_name, col) in enumerate(zip(fuzzy.OUTPUT_SET_NAMES, SET_COLOURS)):
        ax.fill_between([lo[i], hi[i]], 0, 1, color=col, alpha=0.35, lw=0)
        ax.vlines([lo[i], hi[i]], 0, 1, color=col, lw=1.2)
    _set_labels(ax, 0.5 * (np.asarray(lo) + np.asarray(hi)), fuzzy.OUTPUT_SET_NAMES)
    ax.set(xlim=(-0.05, 1.05), yticks=[],
           xlabel='K_r / kr_scale, normalised\n(kr_scale = '
           f"{_scales(values['fuzzy.kr_scale'], ('N m', 'N', 'N'))})")


def plot_membership(results: Results, out_dir: Path) -> str:
    """Figs. 9-11: input sets of e and e_dot and output centroids, before and after tuning."""
    rows = [(v, text) for v, text in (('t2fsmc', 'BEFORE tuning (T2-FSMC)'),
                                      ('ot2fsmc', 'AFTER tuning (OT2-FSMC)'))
            if v in results.values]
    fig, axes = new_figure(len(rows), 3, size=(14.0, 4.0 * len(rows)))
    for (v, text), (ax_e, ax_de, ax_k) in zip(rows, axes):
        vals = results.values[v]
        _input_sets(ax_e, vals, 'fuzzy.e_sets', 'fuzzy.e_scale', ('rad', 'm', 'm'), 'e / E')
        _input_sets(ax_de, vals, 'fuzzy.de_sets', 'fuzzy.de_scale', ('rad/s', 'm/s', 'm/s'),
                    'e_dot / DE')
        _output_sets(ax_k, vals)
        ax_e.set_title('error e (Fig. 9)')
        ax_de.set_title('error rate e_dot (Fig. 10)')
        ax_k.set_title('reaching gain K_r (Fig. 11)')
        ax_e.set_ylabel(f'{text}\nmembership grade')
    fig.suptitle('IT2 sets: upper MF solid, lower MF dashed, FOU shaded; output sets as '
                 'interval centroids [y_left, y_right]')
    return save_figure(fig, out_dir, 'membership.png')


def plot_convergence(history: dict, path: Path, out_dir: Path) -> str:
    """WOA best cost after every iteration (the tune CLI's history file)."""
    cost = numbers(history['best_cost'])
    fig, ((ax,),) = new_figure(1, 1, size=(8.0, 4.8))
    ax.step(np.arange(1, cost.size + 1), cost, where='post', color='tab:green', lw=1.8,
            label='best cost')
    if isinstance(history.get('default_cost'), (int, float)):
        ax.axhline(history['default_cost'], color='gray', ls='--',
                   label=f"default set {history['default_cost']:.5g}")
    meta = ', '.join(f'{k} {history[k]}' for k in ('variant', 'population', 'seed')
                     if k in history)
    scen = ','.join(history.get('scenarios', []))
    ax.set(xlabel='iteration', ylabel='cost (f, Eq. 28)',
           title=f'WOA convergence ({meta}{", scenarios " + scen if scen else ""})\n{path.name}')
    ax.legend()
    return save_figure(fig, out_dir, 'convergence.png')


def _distribution_panel(ax, results: Results, get, ylabel: str):
    """Box + strip of the Monte Carlo per variant, the corners and the nominal plant marked."""
    variants = list(results.episodes)
    pos = np.arange(len(variants))
    data = [get(results.mc[v]) for v in variants]
    ax.boxplot(data, positions=pos, widths=0.45, showfliers=False,
               medianprops=dict(color='black'))
    rng = np.random.default_rng(0)  # jitter only
    for p, v, d in zip(pos, variants, data):
        ax.scatter(p + rng.uniform(-0.18, 0.18, d.size), d, s=9, alpha=0.45,
                   color=STYLE[v]['color'], zorder=3)
        det = get(results.episodes[v].metrics)
        ax.scatter([p + 0.34], det[:1], marker='*', s=90, color='black', zorder=4,
                   label='nominal' if p == 0 else None)
        for i, (c, marker, y) in enumerate(zip(results.cases[1:], CORNER_MARKERS, det[1:])):
            ax.scatter([p + 0.28 + 0.05 * i], [y], marker=marker, s=40, facecolor='none',
                       edgecolor='black', zorder=4, label=c.label if p == 0 else None)
    ax.set_xticks(pos, [LAW_LABELS[v] for v in variants])
    ax.set_ylabel(ylabel)


def plot_robustness(results: Results, out_dir: Path) -> str:
    """f and total chattering over the Monte Carlo (box + points), corners and nominal marked."""
    fig, ((ax_f, ax_c),) = new_figure(1, 2, size=(13.0, 5.5))
    _distribution_panel(ax_f, results, lambda m: np.asarray(m.cost), 'f (Eq. 28)')
    _distribution_panel(ax_c, results, lambda m: np.asarray(m.chattering).sum(axis=-1),
                        'chattering: total variation of u, summed over joints')
    s = results.settings
    ax_f.set_title(f'f over {s.samples} sampled plants (+-4 %, disturbed) and the corners')
    ax_c.set_title('chattering, same plants')
    ax_f.legend(fontsize=8, loc='best')
    return save_figure(fig, out_dir, 'robustness.png')


def write_plots(results: Results, history: Path | None, history_doc: dict | None) -> list[str]:
    out = results.settings.out_dir
    names = [plot_tracking(results, j, out) for j in range(3)]
    names += [plot_control(results, j, out) for j in range(3)]
    names.append(plot_membership(results, out))
    if history_doc is not None:
        names.append(plot_convergence(history_doc, history, out))
    names.append(plot_robustness(results, out))
    return names
