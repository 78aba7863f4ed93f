"""report: the controller comparison of the paper (Sec. 4, Figs. 9-17), reproduced in process.

    python -m cylarm_tuner.report [--out-dir out/report] [--samples 200] [--seed 0]
                                  [--duration 20] [--history FILE] [--quick]
    python -m cylarm_tuner.report --campaign out/campaign --out-dir docs/report [--samples 200]

With --campaign the report compares the campaign's tuned sets over their seeds on the tuning
scenarios and on held-out plants (campaign_report; --seed is then the held-out plants' seed,
default campaign_report.HOLDOUT_SEED). Without it, as follows.

Runs smc, t1fsmc, t2fsmc and ot2fsmc, each with its shipped parameter set
(``schema.defaults(variant)``), on the paper scenario (``episode.Scenario``: q(0) = 0,
dt = 10 ms, efforts clipped to +-10, reference r1 = sin(t/2), r2 = 0.2 + 0.05 cos(t/1.5),
r3 = 0.1 + 0.1 sin(t/3)) against three sets of plants:

1. the nominal plant (Table 2), no disturbance;
2. the +-4 % corners of Eq. 29-30 (``objective.plant_cases('corners')``): all masses and
   inertias -4 %, all +4 %, and the two mixed corners (masses -4 % with inertias +4 %, and the
   reverse); no disturbance. The nominal plant and the corners run as ONE batched episode;
3. a Monte Carlo of N plants (``objective.plant_cases('random:N', seed)``: each of the six
   masses and inertias independently uniform within +-4 %) WITH a disturbance, in ONE batched
   episode per variant: on every joint j, d_j(t) = A_j sin(w_j t + phi_j) with A_j uniform in
   [0, 0.3] (N m on joint 1, N on joints 2-3), w_j uniform in [0.5, 5] rad/s and phi_j uniform
   in [0, 2 pi), drawn per plant from numpy.random.default_rng([1, seed]) (one (N, 9) draw, so
   the first n plants of N are the n plants of a smaller run with the same seed).

It prints the metrics table of the nominal plant (``table.metrics_table``: f of Eq. 28 with the
joints summed, per-joint RMSE, steady-state max error, chattering as total variation, energy net
of gravity, saturated time), the robustness table (mean, median, p95 and worst f over the
corners and over the Monte Carlo, mean chattering), and verdicts on the paper's claims,
computed from those numbers. Into --out-dir it writes report.md, results.json (every number)
and the plots tracking_joint{1,2,3}.png, control_joint{1,2,3}.png (Figs. 12-17),
membership.png (Figs. 9-11: t2fsmc defaults before tuning, ot2fsmc after), convergence.png (the
WOA curve of --history, if one is found) and robustness.png.

--quick: 20 plants and 6 s episodes (for tests), unless --samples or --duration say otherwise.

--bag FILE: the metrics and figures of a recorded run instead (bag_report, with its options
--reference, --variant, --joints, --settle-time, --allow-truncated, --no-plots).

Ctrl-C or SIGTERM stops the simulation with nothing written (status 0); once the files are
being written they are finished first. Exit status (README, "Exit status"): 0 done or stopped,
1 a file could not be written, 2 bad options or an unusable campaign folder (one line).
"""
from __future__ import annotations

if __name__ == '__main__':  # an executable: a signal during the imports below exits 0
    from cylarm_common.exits import exit_on_signals
    exit_on_signals('report: stopped before it started; nothing written')

import argparse
import math
import shlex
import sys
import time
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path

import numpy as np

from cylarm_common.exits import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, NotedStop
from cylarm_controller_node import schema
from cylarm_controller_node.laws import VARIANTS

from .episode import Scenario
from .jsonio import check_fields, dumps, encode, load
from .metrics import Metrics
from .objective import UNCERTAINTY, PlantCase
from .bag_report import add_arguments as add_bag_arguments
from .labels import LAW_LABELS
from .report_plots import write_plots
from .report_sim import (DEFAULT_DURATION, DEFAULT_OUT_DIR, DEFAULT_SAMPLES,
                         DISTURBANCE_MAX_AMPLITUDE, PROG, Results, Settings, disturbance_text,
                         simulate_cases)
from . import engine_figures
from .table import metrics_table, render
from .tune import OneLineParser, check_writable

QUICK_SAMPLES = 20
QUICK_DURATION = 6.0  # s (the steady state then starts at 3 s: Settings.settle_time)

#: Where a WOA history is looked for when --history is not given, in order.
HISTORY_NAME = 'ot2fsmc.history.json'
FALLBACK_HISTORY = Path('out/tune_ot2fsmc.history.json')


# ---------------------------------------------------------------------------------------------
# Numbers

def distribution(x) -> dict:
    """mean, median, p95 and worst (max) of a 1-D sample."""
    x = np.asarray(x, dtype=float)
    return {'mean': float(np.mean(x)), 'median': float(np.median(x)),
            'p95': float(np.percentile(x, 95)), 'worst': float(np.max(x))}


def _metrics_dict(m: Metrics) -> dict:
    return {name: np.asarray(v).tolist() for name, v in m.as_dict().items()}


def summarise(results: Results) -> dict:
    """Per variant: the nominal metrics, and f / chattering statistics over corners and MC."""
    stats = {}
    for v, ep in results.episodes.items():
        m, mc = ep.metrics, results.mc[v]
        nominal = m.item(0)
        stats[v] = {
            'label': LAW_LABELS[v],
            'nominal': {'f': float(nominal.cost), 'chattering': nominal.chattering.tolist(),
                        'f_transient': float(nominal.cost_transient),
                        'f_steady': float(nominal.cost_steady), 'rmse': nominal.rmse.tolist(),
                        'max_error_steady': nominal.max_error_steady.tolist(),
                        'energy_net': nominal.energy_net.tolist(),
                        'saturated': nominal.saturated.tolist()},
            'corners': {'f': distribution(m.cost[1:]),
                        'chattering_mean': m.chattering[1:].mean(axis=0).tolist()},
            'monte_carlo': {'f': distribution(mc.cost),
                            'chattering_mean': mc.chattering.mean(axis=0).tolist()},
        }
    return stats


def _case_dict(c: PlantCase) -> dict:
    return {f.name: getattr(c, f.name) for f in fields(c)}


def results_document(results: Results, stats: dict, verdict_list: list, notes: list,
                     history: Path | None, wall: float) -> dict:
    """results.json: settings, plants, per-case metrics of every variant, statistics, verdicts."""
    s = results.settings
    return {
        'command': s.command,
        'settings': {'samples': s.samples, 'seed': s.seed, 'duration_s': s.duration,
                     'dt_s': Scenario().dt, 'settle_time_s': s.settle_time, 'quick': s.quick,
                     'uncertainty': UNCERTAINTY, 'disturbance': disturbance_text()},
        'plants': {'deterministic': [_case_dict(c) for c in results.cases],
                   'monte_carlo': [_case_dict(c) for c in results.mc_cases]},
        'parameters': results.values,
        'per_case': {v: {'deterministic': _metrics_dict(results.episodes[v].metrics),
                         'monte_carlo': _metrics_dict(results.mc[v])} for v in results.episodes},
        'stats': stats,
        'verdicts': [vd.as_dict() for vd in verdict_list],
        'notes': notes,
        'history': None if history is None else str(history),
        'ot2fsmc_file_header': param_file_header('ot2fsmc'),
        'simulation_s': round(results.elapsed, 3),
        'wall_s': round(wall, 3),
    }


# ---------------------------------------------------------------------------------------------
# Verdicts: every claim is a list of strict inequalities a < b between measured numbers

@dataclass(frozen=True)
class Verdict:
    claim: str
    holds: bool
    evidence: str  # every comparison, with its numbers and the relation that was found

    def line(self) -> str:
        verdict = 'HOLDS' if self.holds else 'DOES NOT HOLD'
        return f'claim: {self.claim}: {verdict} ({self.evidence})'

    def as_dict(self) -> dict:
        return {'claim': self.claim, 'holds': self.holds, 'evidence': self.evidence}


def _relation(a: float, b: float) -> str:
    return '<' if a < b else ('=' if a == b else ('>' if a > b else '?'))


def ordering(claim: str, chain: list[tuple[str, float]], fmt: str = '.6g') -> Verdict:
    """Holds iff chain[0] < chain[1] < ... (strictly; NaN never holds)."""
    holds = all(a < b for (_, a), (_, b) in zip(chain, chain[1:]))
    text = f'{chain[0][0]} {chain[0][1]:{fmt}}'
    for (_, a), (name, b) in zip(chain, chain[1:]):
        text += f' {_relation(a, b)} {name} {b:{fmt}}'
    return Verdict(claim, holds, text)


def all_below(claim: str, pairs: list, fmt: str = '.4g') -> Verdict:
    """Holds iff a < b element-wise for every (name_a, a, name_b, b); a, b scalars or vectors.

    The evidence lists every pair: 'A 1 < B 2' for scalars, 'A 1/2 vs B 3/1 (<, >)' for vectors.
    """
    holds, parts = True, []
    for na, a, nb, b in pairs:
        a, b = np.atleast_1d(np.asarray(a, dtype=float)), np.atleast_1d(np.asarray(b, dtype=float))
        holds = holds and bool(np.all(a < b))
        rel = [_relation(x, y) for x, y in zip(a, b)]
        show = lambda x: '/'.join(f'{v:{fmt}}' for v in x)  # noqa: E731
        parts.append(f'{na} {show(a)} {rel[0]} {nb} {show(b)}' if a.size == 1 else
                     f"{na} {show(a)} vs {nb} {show(b)} ({', '.join(rel)})")
    return Verdict(claim, holds, '; '.join(parts))


def _dig(d: dict, key):
    """d[key[0]][key[1]]...: a float, or an array for per-joint figures."""
    for k in key:
        d = d[k]
    return float(d) if np.ndim(d) == 0 else np.asarray(d, dtype=float)


def _chatter_pairs(stats: dict, key: tuple[str, ...]) -> list:
    """(fuzzy variant, its per-joint chattering, 'SMC', SMC's) for every fuzzy variant."""
    return [(LAW_LABELS[v], _dig(stats[v], key), 'SMC', _dig(stats['smc'], key))
            for v in schema.FUZZY_VARIANTS if v in stats]


def verdicts(stats: dict) -> list[Verdict]:
    """The paper's claims (Sec. 4) checked against `stats` (as `summarise` returns it).

    Needs, per variant: nominal.f, nominal.chattering (3), corners.f.worst,
    monte_carlo.f.median, monte_carlo.f.worst and monte_carlo.chattering_mean (3).
    """
    chain = ('ot2fsmc', 't2fsmc', 'smc')
    f = lambda *key: [(LAW_LABELS[v], _dig(stats[v], key)) for v in chain]  # noqa: E731
    out = [
        ordering('f(OT2-FSMC) < f(T2-FSMC) < f(SMC) on the nominal plant (Eq. 28)',
                 f('nominal', 'f')),
        all_below('the fuzzy variants chatter less than SMC on the nominal plant (total '
                  'variation of u, joints 1/2/3)',
                  _chatter_pairs(stats, ('nominal', 'chattering'))),
        ordering('f(OT2-FSMC) < f(T2-FSMC) < f(SMC), median over the Monte Carlo (sampled '
                 'plants with disturbance)', f('monte_carlo', 'f', 'median')),
        all_below('the fuzzy variants chatter less than SMC over the Monte Carlo (mean total '
                  'variation of u, joints 1/2/3)', _chatter_pairs(stats, ('monte_carlo',
                                                                 'chattering_mean'))),
        ordering('f(OT2-FSMC) < f(T2-FSMC) < f(SMC), worst +-4 % corner (Eq. 29-30)',
                 f('corners', 'f', 'worst')),
        ordering('f(OT2-FSMC) < f(T2-FSMC) < f(SMC), worst plant of the Monte Carlo',
                 f('monte_carlo', 'f', 'worst')),
    ]
    if 't1fsmc' in stats:  # not a claim of the paper (it has no type-1 baseline)
        out.append(all_below(
            'interval type-2 beats type-1: f(T2-FSMC) < f(T1-FSMC), nominal and Monte Carlo '
            'median (this project\'s baseline, not the paper\'s)',
            [(f'{where}: T2-FSMC', _dig(stats['t2fsmc'], key), 'T1-FSMC',
              _dig(stats['t1fsmc'], key))
             for where, key in (('nominal', ('nominal', 'f')),
                                ('MC median', ('monte_carlo', 'f', 'median')))], fmt='.6g'))
    return out


def _comparable(history: dict, settings: Settings) -> bool:
    """Whether a history's cost is the nominal f that this report computes."""
    return (history.get('scenarios') == ['nominal'] and history.get('aggregate', 'mean') == 'mean'
            and not history.get('chattering_weight') and 'final_cost' in history
            and isinstance(history['final_cost'], (int, float))
            and history.get('duration') == settings.duration)


def param_file_header(variant: str) -> list[str]:
    """The leading comment lines of a variant's shipped parameter file (how it was made)."""
    path = schema.config_path(variant)
    if not path.is_file():
        return []
    lines = []
    for line in path.read_text().splitlines():
        if not line.startswith('#'):
            break
        lines.append(line.lstrip('#').strip())
    return [x for x in lines if x]


def notes_for(results: Results, stats: dict, history: dict | None,
              history_reason: str) -> list[str]:
    """Facts a reader needs to interpret the verdicts, computed from the inputs."""
    notes = []
    a, b = results.values.get('t2fsmc'), results.values.get('ot2fsmc')
    if a is not None and b is not None:
        same = all(np.array_equal(np.asarray(a[k]), np.asarray(b[k])) if not isinstance(a[k], str)
                   else a[k] == b[k] for k in a if k != 'variant')
        if same:
            notes.append('the shipped ot2fsmc parameter set equals t2fsmc\'s (apart from '
                         '`variant`): it has not been tuned, so OT2-FSMC and T2-FSMC give the same '
                         'numbers and every strict ordering between them fails.')
    if history is None:
        notes.append(f'convergence.png skipped: {history_reason}')
    elif 'ot2fsmc' in stats and _comparable(history, results.settings):
        # The tuner's objective: f plus its chattering weight times the mean total variation.
        nominal = stats['ot2fsmc']['nominal']
        weight = float(history.get('chattering_weight', 0.0))
        here = nominal['f'] + weight * float(np.mean(nominal['chattering']))
        final = float(history['final_cost'])
        same = abs(final - here) <= 1e-9 * max(abs(here), 1e-300)
        what = 'f' if not weight else f'f + {weight:g} x mean chattering TV'
        notes.append(f'the WOA history\'s final cost {final:.6g} (nominal plant, '
                     f"{history['duration']:g} s) {'equals' if same else 'differs from'} "
                     f'OT2-FSMC\'s {what} {here:.6g} here: the history '
                     + ('belongs to' if same else 'does NOT describe') + ' the shipped ot2fsmc '
                     'parameter set.')
    hits = {v: int(np.sum(ep.metrics.endstop_hits)) + int(np.sum(results.mc[v].endstop_hits))
            for v, ep in results.episodes.items()}
    if any(hits.values()):
        notes.append('end-stop contacts (all cases): '
                     + ', '.join(f'{LAW_LABELS[v]} {n}' for v, n in hits.items()))
    return notes


# ---------------------------------------------------------------------------------------------
# Tables

def nominal_rows(results: Results) -> dict[str, Metrics]:
    return {LAW_LABELS[v]: ep.metrics.item(0) for v, ep in results.episodes.items()}


def nominal_table_markdown(results: Results) -> str:
    """table.metrics_table of the nominal plant, as a markdown table."""
    return metrics_table(nominal_rows(results), markdown=True)


def robustness_table(stats: dict, results: Results, markdown: bool = False) -> str:
    s = results.settings
    sets = (('corners', f'{len(results.cases) - 1} corners, d = 0'),
            ('monte_carlo', f'MC N={s.samples}, disturbed'))
    header = ['controller', 'plants', 'mean f', 'median f', 'p95 f', 'worst f',
              'mean chattering TV q1/q2/q3']
    rows = []
    for v, st in stats.items():
        for key, text in sets:
            d = st[key]
            rows.append([st['label'], text] + [f"{d['f'][k]:.5f}" for k in
                                               ('mean', 'median', 'p95', 'worst')]
                        + ['/'.join(f'{x:.0f}' for x in d['chattering_mean'])])
    return render(header, rows, markdown)


def scenario_text(results: Results) -> str:
    s = results.settings
    return (f'paper scenario, {s.duration:g} s at dt = {Scenario().dt * 1e3:g} ms from q = 0, '
            f'efforts clipped to +-10; steady state from t = {s.settle_time:g} s; '
            f'f = sqrt(int sum_j e_j^2 dt) (Eq. 28, rad and m summed)')


def render_markdown(results: Results, stats: dict, verdict_list: list, notes: list,
                    history: Path | None, plots: list[str], wall: float) -> str:
    s = results.settings
    corner_labels = ', '.join(c.label for c in results.cases[1:])
    lines = [
        '# Controller comparison: SMC, T1-FSMC, T2-FSMC, OT2-FSMC',
        '',
        'Generated by:',
        '',
        f'    {s.command}',
        '',
        f'equivalent to `{PROG} --out-dir {shlex.quote(str(s.out_dir))} --samples {s.samples} '
        f'--seed {s.seed} --duration {s.duration:g}'
        + (f' --history {shlex.quote(str(history))}' if history and '--history' in s.command
           else '') + '`'
        + (f' (WOA history: the shipped {history.name})' if history and '--history' not in
           s.command else '')
        + f'; simulation {results.elapsed:.1f} s, total {wall:.1f} s wall.',
        '',
        f'- Scenario: {scenario_text(results)}.',
        '- Parameters: each variant\'s shipped parameter file (`schema.defaults(variant)`), '
        'as its header says (below; no header: the schema defaults, i.e. the paper\'s WOA '
        'sliding-surface gains and this project\'s hand-set fuzzy sets). These are the sets a '
        'user starts the nodes with, tuned or not: the verdicts below compare them as shipped. '
        'The comparison of every variant tuned on the same terms over many seeds is the '
        'campaign report (`python -m cylarm_tuner.report --campaign DIR`, docs/report/).',
        *[f'- {LAW_LABELS[v]} parameter file header: '
          + ('; '.join(f'`{x}`' for x in param_file_header(v)) or '(none: the schema defaults)')
          + '.' for v in VARIANTS],
        f'- Corners (Eq. 29-30, +-{100 * UNCERTAINTY:g} %, no disturbance): {corner_labels} '
        '(all three masses scaled together, all three inertias together).',
        f'- Monte Carlo: {s.samples} plants, each mass and inertia independently uniform within '
        f'+-{100 * UNCERTAINTY:g} % (`objective.plant_cases(\'random:{s.samples}\', '
        f'{s.seed})`), with the disturbance {disturbance_text()}. One batched episode per '
        'variant.',
        '',
        '## Nominal plant, no disturbance',
        '',
        nominal_table_markdown(results),
        '',
        'RMSE and max|e| in rad / m / m; chattering = total variation sum_k |u_k - u_(k-1)| '
        '(N m / N / N); energy net = int (u - G)^2 dt; f_steady from the settle time on.',
        '',
        '## Robustness',
        '',
        robustness_table(stats, results, markdown=True),
        '',
        '## Verdicts',
        '',
    ]
    lines += [f'- {v.line()}' for v in verdict_list]
    if notes:
        lines += ['', 'Notes:', ''] + [f'- {n}' for n in notes]
    lines += ['', '## Plots', '']
    lines += [f'![{p}]({p})' for p in plots]
    return '\n'.join(lines) + '\n'


# ---------------------------------------------------------------------------------------------
# WOA history

def find_history(explicit: Path | None = None, candidates=None) -> tuple[Path | None, str]:
    """(path, '') of the WOA history to plot, or (None, why not)."""
    if explicit is not None:
        return (Path(explicit), '') if Path(explicit).is_file() else \
            (None, f'{explicit} does not exist')
    if candidates is None:
        candidates = [resources.files('cylarm_controller_node').joinpath('config', HISTORY_NAME),
                      FALLBACK_HISTORY]
    for c in candidates:
        if c.is_file():
            return Path(str(c)), ''
    return None, ('no WOA history found (looked for ' + ', '.join(str(c) for c in candidates)
                  + '; pass --history FILE, as written by the tune CLI)')


def load_history(path: Path) -> dict:
    """A WOA history (tune's <stem>.history.json); ValueError naming the file and what it lacks
    (it is plotted: a list of numbers in best_cost, at least one)."""
    doc = load(path, 'a WOA history')
    check_fields(doc, {'best_cost': 'numbers'}, str(path))
    if not doc['best_cost']:
        raise ValueError(f'{path}: best_cost is empty')
    return doc


# ---------------------------------------------------------------------------------------------
# CLI

def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog=PROG, description=__doc__.splitlines()[0],
                       epilog='Exit status: 0 done or stopped by Ctrl-C/SIGTERM, 1 a file could '
                       'not be written, 2 bad options, bag or campaign folder.')
    ap.add_argument('--out-dir', default=DEFAULT_OUT_DIR, help=f'default {DEFAULT_OUT_DIR}')
    ap.add_argument('--samples', type=int, default=None,
                    help=f'Monte Carlo plants (default {DEFAULT_SAMPLES}, --quick {QUICK_SAMPLES})')
    ap.add_argument('--seed', type=int, default=None,
                    help='Monte Carlo seed (default 0; with --campaign the held-out seed)')
    ap.add_argument('--duration', type=float, default=None,
                    help=f'episode length in s (default {DEFAULT_DURATION:g}, --quick '
                    f'{QUICK_DURATION:g})')
    ap.add_argument('--history', default=None,
                    help=f'WOA history JSON for convergence.png (default: config/{HISTORY_NAME} '
                    f'of cylarm_controller_node, then {FALLBACK_HISTORY})')
    ap.add_argument('--quick', action='store_true', help='few plants, short episodes (tests)')
    ap.add_argument('--campaign', default=None, metavar='DIR',
                    help='build the report from this campaign folder (campaign executable)')
    bag = ap.add_argument_group(
        'a recorded run', 'with --bag the report is the metrics and figures of that run '
        '(bag_report; --out-dir then defaults to <bag>_report beside it)')
    bag.add_argument('--bag', metavar='FILE', default=None,
                     help='an MCAP bag of a run (ours, or a real arm\'s ros2 bag record)')
    add_bag_arguments(bag)
    ap.bag_actions = bag._group_actions  # given without --bag: an error (settings_from_args)
    return ap


def settings_from_args(argv=None) -> Settings:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = build_parser()
    a = ap.parse_args(argv)
    stray = [x.option_strings[0] for x in ap.bag_actions if getattr(a, x.dest) != x.default]
    if stray:
        ap.error(f"{', '.join(stray)}: an option of --bag (a recorded run)")
    samples = a.samples if a.samples is not None else (
        QUICK_SAMPLES if a.quick else DEFAULT_SAMPLES)
    duration = a.duration if a.duration is not None else (
        QUICK_DURATION if a.quick else DEFAULT_DURATION)
    if samples < 1:
        ap.error('--samples must be >= 1')
    if not (math.isfinite(duration) and duration > 0):
        ap.error('--duration must be > 0')
    if a.history is not None and not Path(a.history).is_file():
        ap.error(f'--history {a.history}: no such file')
    if a.campaign is not None and not (Path(a.campaign) / 'campaign.json').is_file():
        ap.error(f'--campaign {a.campaign}: no campaign.json there')
    reason = check_writable(Path(a.out_dir) / 'report.md')
    if reason:
        ap.error(f'--out-dir: {reason}')
    seed = a.seed if a.seed is not None or a.campaign else 0
    return Settings(out_dir=Path(a.out_dir), samples=samples, seed=seed, duration=duration,
                    history=None if a.history is None else Path(a.history), quick=a.quick,
                    command=' '.join([PROG] + [shlex.quote(x) for x in argv]),
                    campaign=None if a.campaign is None else Path(a.campaign))


def run(settings: Settings, stop: NotedStop | None = None) -> dict:
    """Simulate, summarise, judge, write every output; returns the results.json document.
    Within ``stop.raising()`` until the files are written: a stop then raises
    KeyboardInterrupt with nothing written, and once they are, they are finished."""
    t0 = time.perf_counter()
    with (stop or NotedStop()).raising():
        results = simulate_cases(settings)
        stats = summarise(results)
        verdict_list = verdicts(stats)
        history, reason = find_history(settings.history)
        history_doc = None
        if history is not None:
            try:
                history_doc = load_history(history)
            except (OSError, ValueError) as exc:
                history, reason = None, f'unreadable WOA history: {exc}'
        notes = notes_for(results, stats, history_doc, reason)
    settings.out_dir.mkdir(parents=True, exist_ok=True)
    plots = write_plots(results, history, history_doc)
    plots += engine_figures.write(settings.out_dir, settings.duration)  # native vs MuJoCo
    wall = time.perf_counter() - t0
    md = render_markdown(results, stats, verdict_list, notes, history, plots, wall)
    (settings.out_dir / 'report.md').write_text(md)
    doc = encode(results_document(results, stats, verdict_list, notes, history, wall))
    (settings.out_dir / 'results.json').write_text(dumps(doc, indent=1)
                                                   + '\n')
    print(f'Nominal plant, no disturbance: {scenario_text(results)}')
    print(metrics_table(nominal_rows(results)))
    print()
    print(f'Robustness: {len(results.cases) - 1} corners of Eq. 29-30 (+-4 %) without '
          f'disturbance; Monte Carlo of {settings.samples} plants (seed {settings.seed}) with a '
          f'random sine disturbance (A <= {DISTURBANCE_MAX_AMPLITUDE:g})')
    print(robustness_table(stats, results))
    print()
    for v in verdict_list:
        print(v.line())
    for n in notes:
        print(f'note: {n}')
    print(f'\nwrote {settings.out_dir}/: report.md, results.json, {", ".join(plots)} '
          f'(simulation {results.elapsed:.1f} s, total {wall:.1f} s)')
    return doc


def main(argv=None) -> int:
    """The CLI; Ctrl-C and SIGTERM are noted from its first line to its last (exits.NotedStop)
    and raise KeyboardInterrupt only while it computes."""
    argv = sys.argv[1:] if argv is None else list(argv)
    with NotedStop() as stop:
        try:
            return _main(argv, stop)
        except KeyboardInterrupt:
            print(f'{PROG}: stopped before the report was written', file=sys.stderr)
            return EXIT_OK
        except OSError as exc:  # writing the report failed (the folder was checked before)
            print(f'{PROG}: error: {exc}', file=sys.stderr)
            return EXIT_FAILED


def _main(argv: list, stop: NotedStop) -> int:
    if any(a == '--bag' or a.startswith('--bag=') for a in argv):  # a recorded run: bag_report
        from .bag_report import main as bag_main
        with stop.raising():
            return bag_main(argv)
    settings = settings_from_args(argv)
    if settings.campaign is not None:
        from .campaign_report import run as run_campaign
        try:
            run_campaign(settings.campaign, settings.out_dir, settings.samples, settings.seed,
                         settings.command, stop)
        except ValueError as exc:
            print(f'{PROG}: error: {exc}', file=sys.stderr)
            return EXIT_BAD_INPUT
        return EXIT_OK
    run(settings, stop)
    return EXIT_OK


if __name__ == '__main__':
    from cylarm_common.exits import run_main
    run_main(main)
