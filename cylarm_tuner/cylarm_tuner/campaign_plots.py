"""The figures of a campaign report: distributions and convergence over seeds, and the paper's
tracking, control and membership figures (report_plots) for each variant's best set. They draw
what they are given: the best sets' episodes come from campaign_report.best_set_results."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .jsonio import numbers
from .labels import row_label
from .report_plots import (new_figure, plot_control, plot_membership, plot_tracking,
                           save_figure)

if TYPE_CHECKING:
    from .report_sim import Results

PALETTE = ('tab:red', 'tab:orange', 'tab:green', 'tab:purple', 'tab:brown', 'tab:pink',
           'tab:gray', 'tab:olive', 'tab:cyan', 'tab:blue')


def _colour(i: int) -> str:
    return PALETTE[i % len(PALETTE)]


def plot_distributions(rows, out_dir: Path) -> str:
    """Box + strip over seeds per row: f and chattering, tuning scenarios and held-out plants."""
    panels = (('f_tuning', 'f, tuning scenarios'), ('f_heldout', 'f, held-out plants (mean)'),
              ('chattering_tuning', 'chattering TV, tuning scenarios'),
              ('chattering_heldout', 'chattering TV, held-out plants'))
    fig, axes = new_figure(2, 2, size=(14.0, 9.0))
    rng = np.random.default_rng(0)  # jitter only
    pos = np.arange(len(rows))
    for ax, (fig_name, title) in zip(axes.ravel(), panels):
        data = [np.array(list(r.series(fig_name).values())) for r in rows]
        ax.boxplot(data, positions=pos, widths=0.5, showfliers=False,
                   medianprops=dict(color='black'))
        for i, (p, d) in enumerate(zip(pos, data)):
            ax.scatter(p + rng.uniform(-0.15, 0.15, d.size), d, s=14, alpha=0.7,
                       color=_colour(i), zorder=3)
        ax.set_xticks(pos, [row_label(r.name) for r in rows], rotation=20, ha='right', fontsize=8)
        ax.set_title(title)
    fig.suptitle('over the tuning seeds: one point per seed (untuned rows: the same set on '
                 'every seed)')
    return save_figure(fig, out_dir, 'distributions.png')


def plot_convergence_band(recs: dict, spec, out_dir: Path) -> str:
    """WOA best cost per iteration: median over seeds and the min-max band, per variant."""
    fig, ((ax,),) = new_figure(1, 1, size=(9.0, 5.5))
    for i, v in enumerate(spec.variants):
        curves = [recs[v, s]['convergence'] for s in spec.seeds if (v, s) in recs]
        if not curves:
            continue
        c = numbers(curves)
        it = np.arange(1, c.shape[1] + 1)
        ax.plot(it, np.nanmedian(c, axis=0), color=_colour(i),
                label=f'{row_label(v)} (median of {len(curves)})')
        ax.fill_between(it, np.nanmin(c, axis=0), np.nanmax(c, axis=0), color=_colour(i),
                        alpha=0.2, lw=0)
    ax.set(xlabel='iteration', ylabel='best cost so far',
           title=f'WOA convergence over seeds ({spec.population} whales; band: min-max)')
    ax.legend(fontsize=8)
    return save_figure(fig, out_dir, 'convergence.png')


def write_campaign_plots(rows, recs: dict, spec, best: Results | None,
                         out_dir: Path) -> list[str]:
    """distributions.png and convergence.png of the rows and records, and the paper's tracking,
    control and membership figures of the best sets' episodes `best` (if any)."""
    names = [plot_distributions(rows, out_dir), plot_convergence_band(recs, spec, out_dir)]
    if best is None:
        return names
    names += [plot_tracking(best, j, out_dir) for j in range(3)]
    names += [plot_control(best, j, out_dir) for j in range(3)]
    if 't2fsmc' in best.values or 'ot2fsmc' in best.values:
        names.append(plot_membership(best, out_dir))
    return names
