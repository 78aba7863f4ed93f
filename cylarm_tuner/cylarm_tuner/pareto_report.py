"""Tracking against chattering: Pareto fronts from a sweep of campaigns that differ only in
their chattering weight, compared by hypervolume, paired by seed.

    python -m cylarm_tuner.pareto_report --campaigns out/w0 out/w1 ... --out-dir docs/pareto
        [--samples 50] [--seed 1000000]

Each campaign tunes every variant with the same budget (WOA population x iterations, seeds) on
the cost f + w x chattering, one weight w per campaign, so every variant has, per seed, one
tuned set per weight: the same number of evaluations per variant. Each set is judged on
held-out plants (report_sim.monte_carlo_cases: --samples plants with disturbance, seed --seed,
no tuning seed) by two objectives, both minimised: the steady-state tracking error f_steady
(f over t >= the settle time, Eq. 28) and the chattering (the effort's total variation), each
the mean over the plants. Per variant and seed the sets' nondominated points are its front
(pareto.py). All fronts share one reference point R (pareto.reference_point over every
point); a front's figure is the share of the box between the best point of all fronts and R
that it leaves undominated (1 - its hypervolume / the box's area, in [0, 1]): lower is better,
so the paired tests of campaign_stats read as in the campaign report.

Writes pareto.md, pareto.json and fronts.png (every variant's fronts, each seed's and the front
of all its seeds). Campaign folders that differ in anything but the weight, or a single one,
are refused with one line naming the difference.
"""
from __future__ import annotations

import sys
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from . import campaign_files, pareto, table
from . import campaign_stats as cs
from .campaign_report import HOLDOUT_SEED, QUESTIONS
from .cli import EXIT_BAD_INPUT, EXIT_OK, OneLineParser
from .jsonio import dumps, encode
from .labels import row_label
from .metrics import DEFAULT_SETTLE_TIME
from .report_plots import new_figure, save_figure
from .report_sim import monte_carlo_cases, simulate

PROG = 'pareto_report'
DEFAULT_SAMPLES = 50
OBJECTIVES = ('f_steady', 'chattering')


def load_sweep(folders) -> tuple[campaign_files.CampaignSpec, list[float], dict]:
    """(the common spec with weight 0, the weights, {(weight, variant, seed): record}); ValueError
    with one line for fewer than two folders or folders that differ in more than the weight."""
    if len(folders) < 2:
        raise ValueError('a Pareto front needs at least two campaigns (two chattering weights); '
                         f'got {len(folders)}')
    specs = []
    for f in folders:
        doc = campaign_files.load_campaign(f)
        specs.append(campaign_files.CampaignSpec.from_dict(doc['spec']))
    base = replace(specs[0], chattering_weight=0.0)
    for f, s in zip(folders, specs):
        if replace(s, chattering_weight=0.0) != base:
            diff = [k.name for k in fields(s) if k.name != 'chattering_weight'
                    and getattr(s, k.name) != getattr(base, k.name)]
            raise ValueError(f'{f}: made with other settings than {folders[0]} '
                             f"({', '.join(diff) or 'spec'}); only the chattering weight may "
                             'differ')
    weights = [s.chattering_weight for s in specs]
    if len(set(weights)) != len(weights):
        raise ValueError(f'two campaigns with the same chattering weight: {weights}')
    recs = {}
    for f, s in zip(folders, specs):
        for (v, seed), r in campaign_files.records(f, s).items():
            recs[s.chattering_weight, v, seed] = r
    return base, weights, recs


def objectives(recs: dict, spec, samples: int, seed: int) -> dict:
    """{(weight, variant, tuning seed): (f_steady, chattering)} of each tuned set, the means
    over the held-out plants."""
    cases = monte_carlo_cases(samples, seed)
    out = {}
    for key, r in recs.items():
        m = simulate(r['best_values'], cases, spec.duration, DEFAULT_SETTLE_TIME).metrics
        out[key] = (float(np.mean(m.cost_steady)), float(np.mean(m.chattering)))
    return out


def fronts(points: dict, spec) -> dict:
    """{variant: {seed: front (k, 2)}} from the points of every weight."""
    out = {}
    for v in spec.variants:
        for s in spec.seeds:
            p = [xy for (w, v2, s2), xy in points.items() if v2 == v and s2 == s]
            if p:
                out.setdefault(v, {})[s] = pareto.front(p)
    return out


def undominated(front: np.ndarray, reference, ideal) -> float:
    """The share of the box [ideal, reference] that `front` leaves undominated."""
    box = float(np.prod(np.asarray(reference) - np.asarray(ideal)))
    return 1.0 - pareto.hypervolume(front, reference) / box


def analyse(points: dict, spec) -> dict:
    fr = fronts(points, spec)
    every = [f for by_seed in fr.values() for f in by_seed.values()]
    reference = pareto.reference_point(every)
    ideal = np.concatenate(every).min(axis=0)
    missed = {v: {s: undominated(f, reference, ideal) for s, f in by_seed.items()}
              for v, by_seed in fr.items()}
    comps = []
    for question, a, b in QUESTIONS:
        if a in missed and b in missed:
            c = cs.compare(row_label(a), missed[a], row_label(b), missed[b])
            comps.append({'question': question, 'comparison': c.as_dict(),
                          'verdict': cs.verdict(c)})
    return {'fronts': fr, 'reference': reference, 'ideal': ideal, 'undominated': missed,
            'comparisons': comps}


def plot(result: dict, out_dir: Path) -> str:
    fig, axes = new_figure()
    ax = axes[0, 0]
    for i, (v, by_seed) in enumerate(result['fronts'].items()):
        color = f'C{i}'   # campaign variants (t2fsmc-surface...) have no report style
        for f in by_seed.values():
            ax.plot(f[:, 0], f[:, 1], '.', color=color, alpha=0.3)
        pooled = pareto.front(np.concatenate(list(by_seed.values())))
        ax.step(pooled[:, 0], pooled[:, 1], where='post', color=color,
                label=f'{row_label(v)} (all seeds)')
    ax.plot(*result['reference'], 'kx', label='reference point')
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set(xlabel='f_steady on held-out plants (mean)', ylabel='chattering TV (mean)',
           title='Tracking against chattering: fronts per seed (dots) and of all seeds (lines)')
    ax.legend()
    return save_figure(fig, out_dir, 'fronts.png')


def render(result: dict, weights, spec, command: str, samples: int, seed: int) -> str:
    header = ['variant', 'seeds', 'points per front (median)', 'undominated share (median)',
              'best f_steady', 'least chattering']
    body = []
    for v, by_seed in result['fronts'].items():
        pooled = np.concatenate(list(by_seed.values()))
        body.append([row_label(v), str(len(by_seed)),
                     f'{np.median([len(f) for f in by_seed.values()]):g}',
                     f"{np.median(list(result['undominated'][v].values())):.4f}",
                     f'{pooled[:, 0].min():.4g}', f'{pooled[:, 1].min():.4g}'])
    lines = ['# Tracking against chattering', '', 'Generated by:', '', f'    {command}', '',
             f"- Chattering weights {', '.join(f'{w:g}' for w in weights)}: one campaign each, "
             f'WOA {spec.population} x {spec.iterations} on {",".join(spec.scenarios)}, seeds '
             f'{min(spec.seeds)}-{max(spec.seeds)}: the same budget per variant.',
             f'- Judged on {samples} held-out plants (seed {seed}): f_steady (t >= '
             f'{DEFAULT_SETTLE_TIME:g} s) and chattering, each the mean over the plants.',
             f"- Reference point R = ({result['reference'][0]:.4g}, "
             f"{result['reference'][1]:.4g}); the undominated share is the part of the box from "
             'the best point of all fronts to R that a front leaves: lower is better.',
             '- The floor of f (docs/design.md §12) bounds the whole-episode f of the paper '
             'scenario, not f_steady on these plants: it is not marked.', '',
             table.render(header, body, markdown=True), '',
             '## Verdicts (undominated share, paired over seeds, two-sided, alpha = 0.05)', '']
    lines += [f"- {c['question']} {c['verdict']}" for c in result['comparisons']]
    lines += ['', '![fronts.png](fronts.png)', '']
    return '\n'.join(lines)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = OneLineParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument('--campaigns', nargs='+', required=True, metavar='DIR',
                    help='campaign folders that differ only in --chattering-weight')
    ap.add_argument('--out-dir', required=True)
    ap.add_argument('--samples', type=int, default=DEFAULT_SAMPLES)
    ap.add_argument('--seed', type=int, default=HOLDOUT_SEED)
    a = ap.parse_args(argv)
    if a.samples < 1:
        ap.error('--samples must be >= 1')
    try:
        spec, weights, recs = load_sweep(a.campaigns)
        if spec.duration <= DEFAULT_SETTLE_TIME:
            raise ValueError(f'the campaigns\' {spec.duration:g} s episodes end before the steady '
                             f'state starts (t >= {DEFAULT_SETTLE_TIME:g} s): no f_steady')
        if a.seed in spec.seeds:
            raise ValueError(f'held-out seed {a.seed} is a tuning seed of the campaigns')
        if not recs:
            raise ValueError('no finished tune in the campaigns yet')
    except (ValueError, OSError) as exc:
        print(f'{PROG}: error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    result = analyse(objectives(recs, spec, a.samples, a.seed), spec)
    out = Path(a.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    command = ' '.join(['python -m cylarm_tuner.pareto_report'] + argv)
    plot(result, out)
    (out / 'pareto.md').write_text(render(result, weights, spec, command, a.samples, a.seed))
    doc = {'command': command, 'weights': weights, 'held_out': {'samples': a.samples,
                                                                 'seed': a.seed},
           'reference': result['reference'], 'ideal': result['ideal'],
           'fronts': {v: {str(s): f for s, f in by.items()} for v, by in result['fronts'].items()},
           'undominated': {v: {str(s): x for s, x in by.items()}
                           for v, by in result['undominated'].items()},
           'comparisons': result['comparisons']}
    (out / 'pareto.json').write_text(dumps(encode(doc), indent=1) + '\n')
    for c in result['comparisons']:
        print(f"{c['question']} {c['verdict']}")
    print(f'wrote {out}/: pareto.md, pareto.json, fronts.png')
    return EXIT_OK


if __name__ == '__main__':
    from cylarm_common.exits import run_main
    run_main(main)
