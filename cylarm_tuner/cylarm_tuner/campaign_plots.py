"""The figures of a campaign report: distributions and convergence over seeds, and the paper's
tracking, control and membership figures (report_plots) for each variant's best set."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from cylarm_controller_node import schema

from .jsonio import numbers
from .report_plots import (STYLE, _figure, _save, plot_control, plot_membership,
                           plot_tracking)

PALETTE = ('tab:red', 'tab:orange', 'tab:green', 'tab:purple', 'tab:brown', 'tab:pink',
           'tab:gray', 'tab:olive', 'tab:cyan', 'tab:blue')


def _colour(i: int) -> str:
    return PALETTE[i % len(PALETTE)]


def plot_distributions(rows, out_dir: Path) -> str:
    """Box + strip over seeds per row: f and chattering, tuning scenarios and held-out plants."""
    from .campaign_report import label

    panels = (('f_tuning', 'f, tuning scenarios'), ('f_heldout', 'f, held-out plants (mean)'),
              ('chattering_tuning', 'chattering TV, tuning scenarios'),
              ('chattering_heldout', 'chattering TV, held-out plants'))
    fig, axes = _figure(2, 2, size=(14.0, 9.0))
    rng = np.random.default_rng(0)  # jitter only
    pos = np.arange(len(rows))
    for ax, (fig_name, title) in zip(axes.ravel(), panels):
        data = [np.array(list(r.series(fig_name).values())) for r in rows]
        ax.boxplot(data, positions=pos, widths=0.5, showfliers=False,
                   medianprops=dict(color='black'))
        for i, (p, d) in enumerate(zip(pos, data)):
            ax.scatter(p + rng.uniform(-0.15, 0.15, d.size), d, s=14, alpha=0.7,
                       color=_colour(i), zorder=3)
        ax.set_xticks(pos, [label(r.name) for r in rows], rotation=20, ha='right', fontsize=8)
        ax.set_title(title)
    fig.suptitle('over the tuning seeds: one point per seed (untuned rows: the same set on '
                 'every seed)')
    return _save(fig, out_dir, 'distributions.png')


def plot_convergence_band(recs: dict, spec, out_dir: Path) -> str:
    """WOA best cost per iteration: median over seeds and the min-max band, per variant."""
    from .campaign_report import label

    fig, ((ax,),) = _figure(1, 1, size=(9.0, 5.5))
    for i, v in enumerate(spec.variants):
        curves = [recs[v, s]['convergence'] for s in spec.seeds if (v, s) in recs]
        if not curves:
            continue
        c = numbers(curves)
        it = np.arange(1, c.shape[1] + 1)
        ax.plot(it, np.nanmedian(c, axis=0), color=_colour(i),
                label=f'{label(v)} (median of {len(curves)})')
        ax.fill_between(it, np.nanmin(c, axis=0), np.nanmax(c, axis=0), color=_colour(i),
                        alpha=0.2, lw=0)
    ax.set(xlabel='iteration', ylabel='best cost so far',
           title=f'WOA convergence over seeds ({spec.population} whales; band: min-max)')
    ax.legend(fontsize=8)
    return _save(fig, out_dir, 'convergence.png')


def best_sets(rows) -> dict:
    """Plot key -> parameter set, keys of report_plots.LABELS: SMC and T1-FSMC tuned, T2-FSMC
    untuned (before tuning), OT2-FSMC = the best tuned t2fsmc set (after tuning)."""
    by = {r.name: r for r in rows}
    sets = {}
    for key, name in (('smc', 'smc'), ('t1fsmc', 't1fsmc'), ('t2fsmc', 't2fsmc untuned'),
                      ('ot2fsmc', 't2fsmc')):
        if name in by:
            sets[key] = dict(by[name].best_values, variant=key)
    return sets


def write_campaign_plots(rows, recs: dict, spec, out_dir: Path) -> list[str]:
    from .report import Results, Settings, deterministic_cases, simulate

    names = [plot_distributions(rows, out_dir), plot_convergence_band(recs, spec, out_dir)]
    sets = best_sets(rows)
    if not sets:
        return names
    settings = Settings(out_dir=out_dir, duration=spec.duration)
    cases = deterministic_cases()
    episodes = {k: simulate(v, cases, spec.duration, settings.settle_time)
                for k, v in sets.items() if k in STYLE and not schema.validate(v)}
    results = Results(settings, sets, cases, [], episodes, {}, 0.0)
    names += [plot_tracking(results, j, out_dir) for j in range(3)]
    names += [plot_control(results, j, out_dir) for j in range(3)]
    if 't2fsmc' in sets or 'ot2fsmc' in sets:
        names.append(plot_membership(results, out_dir))
    return names
