"""Tracking against chattering and the paper's claims: Pareto fronts from a sweep of campaigns
that differ only in their chattering weight, on every scenario, compared by hypervolume and at
equal tracking error, paired by seed.

    python -m cylarm_tuner.pareto_report --campaigns out/w0 out/w1 ... --out-dir docs/pareto
        [--samples 50] [--seed 1000000] [--floor docs/report/floor.json] [--quiet]
    (the campaign command runs it with --sweep ... --pareto DIR)

Each campaign tunes every variant with the same budget (WOA population x iterations, seeds) on
the cost f + w x chattering, one weight w per campaign, so every variant has, per seed, one
tuned set per weight: the same number of evaluations per variant. Each set is judged on the
held-out plants (--samples, seed --seed, no tuning seed), the nominal plant and each scenario
where the controllers can differ, by two objectives, both minimised: the steady-state tracking
error f_steady (f over t >= the settle time, Eq. 28) and the chattering (the effort's total
variation). pareto_analysis.py has the fronts, the figures that compare them and the claims.

Writes pareto.md, pareto.json and fronts_<scenario>.png (every variant's fronts, each seed's and
the front of all its seeds) for each scenario. Campaign folders that differ in anything but the
weight, or a single one, a floor file that is not one, and an unwritable --out-dir are refused
with one line (exit 2); Ctrl-C or SIGTERM while it computes: status 0, nothing written.
"""
from __future__ import annotations

if __name__ == '__main__':  # an executable: a signal during the imports below exits 0
    from cylarm_common.exits import exit_on_signals
    exit_on_signals('pareto_report: stopped before it started; nothing written')

import sys
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from cylarm_common.exits import NotedStop, noted

from . import campaign_files, floor, pareto, table
from . import pareto_analysis as pa
from .campaign_files import HOLDOUT_SEED
from .cli import EXIT_BAD_INPUT, EXIT_OK, OneLineParser
from .files import atomic_write, check_writable
from .jsonio import dumps, encode
from .labels import row_label
from .metrics import DEFAULT_SETTLE_TIME
from .progress import hms
from .report_plots import new_figure, save_figure

PROG = 'pareto_report'
DEFAULT_SAMPLES = 50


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
        done = campaign_files.records(f, s)
        missing = [f'{v} {sum((v, k) in done for k in s.seeds)} of {len(s.seeds)}'
                   for v in s.variants if any((v, k) not in done for k in s.seeds)]
        if missing:   # fronts and paired tests need every (variant, seed) at every weight
            raise ValueError(f"{f}: an incomplete campaign ({', '.join(missing)} seeds done): "
                             'run its campaign command again to finish it')
        for (v, seed), r in done.items():
            recs[s.chattering_weight, v, seed] = r
    return base, weights, recs


def plot(result: dict, scenario: str, out_dir: Path) -> str:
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
    ax.set(xlabel=f'f_steady on {scenario} (mean over its plants)',
           ylabel='chattering TV (mean)',
           title=f'{scenario}: fronts per seed (dots) and of all seeds (lines)')
    ax.legend()
    return save_figure(fig, out_dir, f'fronts_{scenario}.png')


def _front_table(result: dict) -> str:
    header = ['variant', 'seeds', 'points per front (median)', 'undominated share (median)',
              'best f_steady', 'least chattering']
    body = []
    for v, by_seed in result['fronts'].items():
        pooled = np.concatenate(list(by_seed.values()))
        body.append([row_label(v), str(len(by_seed)),
                     f'{np.median([len(f) for f in by_seed.values()]):g}',
                     f"{np.median(list(result['undominated'][v].values())):.4f}",
                     f'{pooled[:, 0].min():.4g}', f'{pooled[:, 1].min():.4g}'])
    return table.render(header, body, markdown=True)


def _claim_lines(items: list[dict]) -> list[str]:
    lines, last = [], None
    for c in items:
        if c['claim'] != last:
            lines += ['', f"**\"{c['claim'].capitalize()}\"**", '']
            last = c['claim']
        floor = ''
        if 'above_floor_pct' in c:
            floor = ' Median above the floor of f: ' + ', '.join(
                f'{row_label(v)} {pct:.2f} %' for v, pct in c['above_floor_pct'].items()) + '.'
        lines.append(f"- {row_label(c['a'])} vs {row_label(c['b'])}, {c['where']}: "
                     f"{c['verdict']}.{floor}")
    return lines


def render(analyses: dict, claims: list, weights, spec, command: str, samples: int, seed: int,
           floor_doc) -> str:
    lines = ['# Tracking against chattering, and the paper\'s claims', '', 'Generated by:', '',
             f'    {command}', '',
             f"- Chattering weights {', '.join(f'{w:g}' for w in weights)}: one campaign each, "
             f'WOA {spec.population} x {spec.iterations} on {",".join(spec.scenarios)}, seeds '
             f'{min(spec.seeds)}-{max(spec.seeds)}: the same budget per variant.',
             f'- Every tuned set judged on each scenario: {samples} held-out plants (seed '
             f'{seed}), the nominal plant and each of msgs_docs/scenarios.md where the '
             f'controllers can differ; f_steady (t >= {DEFAULT_SETTLE_TIME:g} s), f and '
             'chattering, each the mean over the scenario\'s plants.',
             '- Per scenario one reference point R over all its fronts; the undominated share is '
             'the part of the box from the best point of all fronts to R that a front leaves: '
             'lower is better. At equal tracking error: the least chattering of each front at '
             'the one f_steady every front of both variants reaches.',
             '- Paired Wilcoxon tests over seeds, two-sided, alpha = 0.05; where a test cannot '
             'decide, the seeds that would at 80 % power (a bootstrap of the observed '
             'differences).',
             '- The floor of f (docs/design.md §12) bounds f on the nominal plant (the paper '
             'scenario), not f_steady: the fronts do not mark it; the tracking claim does'
             + ('.' if floor_doc else ' when a floor file is given (--floor).'), '',
             f'## The paper\'s claims, one by one (the sets of weight {min(weights):g})']
    lines += _claim_lines(claims) or [
        '', 'None: the claims compare OT2-FSMC (t2fsmc) with the other tuned variants, and the '
        'sweep has ' + ('no t2fsmc.' if 't2fsmc' not in spec.variants else 'no other variant.')]
    for sc, result in analyses.items():
        lines += ['', f'## {sc}', '', _front_table(result), '',
                  f"Reference point R = ({result['reference'][0]:.4g}, "
                  f"{result['reference'][1]:.4g}).", '']
        lines += [f"- {c['question']} (undominated share) {c['verdict']}"
                  for c in result['comparisons']]
        lines += [f"- {c['question']} (chattering at f_steady <= {c['level']:.3g}) "
                  f"{c['verdict']}" for c in result['equal_tracking']]
        lines += ['', f'![fronts_{sc}.png](fronts_{sc}.png)']
    return '\n'.join(lines) + '\n'


def build_parser() -> OneLineParser:
    ap = OneLineParser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument('--campaigns', nargs='+', required=True, metavar='DIR',
                    help='campaign folders that differ only in --chattering-weight')
    ap.add_argument('--out-dir', required=True)
    ap.add_argument('--samples', type=int, default=DEFAULT_SAMPLES,
                    help=f'held-out plants (default {DEFAULT_SAMPLES})')
    ap.add_argument('--seed', type=int, default=HOLDOUT_SEED, help='of the held-out plants')
    ap.add_argument('--floor', default=None, metavar='FILE',
                    help='a floor file (./cylarm floor): the tracking claim gives each variant\'s '
                    'share above it')
    ap.add_argument('--quiet', action='store_true', help='no progress output')
    return ap


def main(argv=None, stop: NotedStop | None = None) -> int:
    """The CLI; Ctrl-C or SIGTERM while it computes ends it with status 0 and nothing written
    (`stop`: the caller's NotedStop, when it holds the signals already)."""
    with noted(stop) as held:
        return _main(argv, held)


def _main(argv, stop: NotedStop) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = build_parser()
    a = ap.parse_args(argv)
    if a.samples < 1:
        ap.error('--samples must be >= 1')
    try:
        if a.seed < 0:
            raise ValueError(f'--seed must be >= 0, got {a.seed}')
        spec, weights, recs = load_sweep(a.campaigns)
        if spec.duration <= DEFAULT_SETTLE_TIME:
            raise ValueError(f'the campaigns\' {spec.duration:g} s episodes end before the steady '
                             f'state starts (t >= {DEFAULT_SETTLE_TIME:g} s): no f_steady')
        if a.seed in spec.seeds:
            raise ValueError(f'held-out seed {a.seed} is a tuning seed of the campaigns')
        if not recs:
            raise ValueError('no finished tune in the campaigns yet')
        floor_doc = floor.load(a.floor) if a.floor else None
        if floor_doc is not None:
            made_for = floor.scenario_of(floor_doc).duration
            if abs(made_for - spec.duration) > 1e-9:
                raise ValueError(f'--floor {a.floor}: the floor of {made_for:g} s episodes; the '
                                 f"campaigns' episodes are {spec.duration:g} s")
        out = Path(a.out_dir)
        out.mkdir(parents=True, exist_ok=True)
        reason = check_writable(out / 'pareto.md')
        if reason:
            raise ValueError(f'--out-dir: {reason}')
    except (ValueError, OSError) as exc:
        print(f'{PROG}: error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    t0 = time.perf_counter()

    def progress(i, n):
        if not a.quiet and (i == n or i % max(1, n // 10) == 0):
            el = time.perf_counter() - t0
            print(f'{PROG}: {i}/{n} sets on {len(pa.SCENARIOS)} scenarios, elapsed {hms(el)} '
                  f'ETA {hms(el * (n - i) / i)}', file=sys.stderr, flush=True)
    try:
        by_scenario = pa.figures(recs, spec, a.samples, a.seed, progress,
                                 stop=lambda: stop.requested)
    except KeyboardInterrupt:
        print(f'{PROG}: stopped before the report was written', file=sys.stderr)
        return EXIT_OK
    analyses = {sc: pa.analyse(pts, spec) for sc, pts in by_scenario.items()}
    claims = pa.claims(by_scenario, analyses, weights, floor_doc)
    # the command that makes these files (--quiet changes nothing in them)
    command = ' '.join(['python -m cylarm_tuner.pareto_report'] + [x for x in argv
                                                                   if x != '--quiet'])
    for sc, result in analyses.items():
        plot(result, sc, out)
    atomic_write(out / 'pareto.md', render(analyses, claims, weights, spec, command, a.samples,
                                           a.seed, floor_doc))
    doc = {'command': command, 'weights': weights, 'held_out': {'samples': a.samples,
                                                                 'seed': a.seed},
           'floor': None if floor_doc is None else floor_doc['bound']['f'],
           'scenarios': {sc: {
               'reference': r['reference'], 'ideal': r['ideal'],
               'fronts': {v: {str(s): f for s, f in by.items()} for v, by in r['fronts'].items()},
               'undominated': {v: {str(s): x for s, x in by.items()}
                               for v, by in r['undominated'].items()},
               'comparisons': r['comparisons'], 'equal_tracking': r['equal_tracking']}
               for sc, r in analyses.items()},
           'claims': claims}
    atomic_write(out / 'pareto.json', dumps(encode(doc), indent=1) + '\n')
    for c in claims:
        print(f"{c['claim']}: {row_label(c['a'])} vs {row_label(c['b'])}, {c['where']}: "
              f"{c['verdict']}")
    print(f'wrote {out}/: pareto.md, pareto.json, fronts_<scenario>.png for '
          f"{', '.join(analyses)}")
    return EXIT_OK


if __name__ == '__main__':
    from cylarm_common.exits import run_main
    run_main(main)
