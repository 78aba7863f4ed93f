"""The comparison report of a campaign: every variant over its seeds, on the tuning scenarios and
on held-out plants, with paired tests and the verdicts they support.

    python -m cylarm_tuner.report --campaign out/campaign --out-dir docs/report [--samples 200]
                                  [--seed 1000000]

Per campaign variant (each tuned set of each seed) and for the untuned defaults of every law in
the campaign (``schema.defaults(law, preset=False)``, the sets every tune starts from):

* f on the tuning scenarios (the aggregate of the best set's per-scenario f, from the records)
  and the mean chattering (effort total variation, mean over scenarios and joints);
* f and chattering on held-out plants: a Monte Carlo of --samples plants with disturbance
  (``report_sim.monte_carlo_cases(samples, seed)``: masses and inertias within +-4 %, a random sine
  disturbance per joint), seed --seed, which must not be a tuning seed, so these plants were
  never seen by a tune. Per tuned set: the mean over the plants, and the worst plant;
* f on the nominal plant and on each scenario where the controllers can differ (HARD: noise,
  delay, friction, uncertainty20, payload, disturbance3x; msgs_docs/scenarios.md), and its
  ratio to the nominal f, the degradation;
* median, mean, standard deviation and worst over the seeds, and the best set's figures (the
  seed with the lowest tuning cost, as the campaign summary picks it);
* paired tests on the seeds (campaign_stats: Wilcoxon signed-rank with the rank-biserial
  effect size) and the verdicts they support, including 'no', on held-out plants and on each
  HARD scenario.

Writes report.md, results.json and the plots (campaign_plots: distributions over seeds,
convergence over seeds; report_plots: tracking, control and membership of each best set, whose
episodes `best_set_results` simulates).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cylarm_common.exits import NotedStop
from cylarm_controller_node import schema

from . import campaign_files
from .campaign_files import HOLDOUT_SEED
from . import campaign_stats as cs
from .campaign_plots import write_campaign_plots
from .jsonio import dumps, encode, number
from .labels import row_label
from .objective import TuningProblem
from .report_sim import Results, Settings, deterministic_cases, disturbance_text, \
    monte_carlo_cases, simulate
from . import entry_points, table

#: (question, a, b): is a lower than b? Asked where both are in the campaign.
QUESTIONS = (
    ('Does OT2-FSMC (T2-FSMC tuned) beat a tuned SMC?', 't2fsmc', 'smc'),
    ('Does the type-2 fuzzy part add anything over tuning the surface alone?', 't2fsmc',
     't2fsmc-surface'),
    ('Does type-2 add anything over type-1 (both tuned)?', 't2fsmc', 't1fsmc'),
    ('Does tuning improve on the untuned T2-FSMC defaults?', 't2fsmc', 't2fsmc untuned'),
)
#: The named plants where the controllers can differ (scenarios.py, msgs_docs/scenarios.md),
#: after the nominal plant they are measured against: f of every set on each (the mean over its
#: plants; `noise` with the tuning seed of the set).
HARD = ('nominal', 'noise', 'delay', 'friction', 'uncertainty20', 'payload', 'disturbance3x')
FIGURES = ('f_tuning', 'chattering_tuning', 'f_heldout', 'chattering_heldout',
           'worst_plant') + tuple(f'f_{h}' for h in HARD)


@dataclass
class Row:
    """One line of the comparison: per seed the figures of FIGURES."""

    name: str
    law: str
    tuned: bool
    per_seed: dict = field(default_factory=dict)  # seed -> {figure: value}
    best_seed: int | None = None
    best_values: dict | None = None

    def series(self, figure: str) -> dict:
        return {s: v[figure] for s, v in sorted(self.per_seed.items())}


def _tuning_f(costs, aggregate: str) -> float:
    c = np.asarray(costs, dtype=float)
    return float(c.mean() if aggregate == 'mean' else c.max())


def _heldout(name: str, X, spec, cases) -> dict:
    """Held-out figures of the candidates X (P, dim): mean f, mean chattering, worst plant f."""
    prob = TuningProblem(name, duration=spec.duration, cases=cases)
    # one candidate per call: a batch of (candidates x plants) episodes keeps every trajectory
    # in memory, and the costs do not depend on how the candidates are grouped
    evs = [prob.evaluate(x[None]) for x in np.atleast_2d(X)]
    cost = np.concatenate([e['scenario_cost'] for e in evs])
    chat = np.concatenate([e['chattering'] for e in evs])
    return {'f_heldout': cost.mean(axis=1), 'chattering_heldout': chat.mean(axis=(1, 2)),
            'worst_plant': cost.max(axis=1)}


def _on_hard(name: str, x, spec, seed: int) -> dict:
    """f of candidate x (its tuning seed `seed`) on each HARD scenario."""
    return {f'f_{h}': float(TuningProblem(name, h, 'mean', 0.0, spec.duration, seed)
                            .evaluate(x[None])['scenario_cost'].mean()) for h in HARD}


def tuned_row(name: str, spec, recs: dict, cases) -> Row:
    seeds = [s for s in spec.seeds if (name, s) in recs]
    row = Row(name, recs[name, seeds[0]]['law'], True)
    X = np.array([recs[name, s]['best_x'] for s in seeds], dtype=float)
    held = _heldout(name, X, spec, cases)
    for i, s in enumerate(seeds):
        r = recs[name, s]
        row.per_seed[s] = {'f_tuning': _tuning_f(r['best_scenario_cost'], spec.aggregate),
                           'chattering_tuning': float(np.mean(r['best_chattering'])),
                           **{k: float(v[i]) for k, v in held.items()},
                           **_on_hard(name, X[i], spec, s)}
    costs = {s: number(recs[name, s]['best_cost']) for s in seeds}  # "inf" of a diverged tune
    row.best_seed = min(costs, key=lambda s: (not np.isfinite(costs[s]), costs[s], s))
    row.best_values = recs[name, row.best_seed]['best_values']
    return row


def untuned_row(law: str, spec, cases) -> Row:
    """The untuned defaults of ``law``: on each seed's tuning scenarios, and held out."""
    row = Row(f'{law} untuned', law, False, best_values=schema.defaults(law, preset=False))
    held = None
    for s in spec.seeds:
        prob = TuningProblem(law, list(spec.scenarios), spec.aggregate, 0.0, spec.duration, s)
        x = prob.space.encode(prob.base_values)[None]
        ev = prob.evaluate(x)
        held = held or {k: float(v[0]) for k, v in _heldout(law, x, spec, cases).items()}
        row.per_seed[s] = {'f_tuning': _tuning_f(ev['scenario_cost'][0], spec.aggregate),
                           'chattering_tuning': float(ev['chattering'][0].mean()), **held,
                           **_on_hard(law, x[0], spec, s)}
    return row


def evaluate(campaign_dir, samples: int, holdout_seed: int) -> tuple[dict, object, list]:
    """(campaign.json, spec, rows) with every figure; ValueError if nothing can be reported."""
    doc = campaign_files.load_campaign(campaign_dir)
    spec = campaign_files.CampaignSpec.from_dict(doc['spec'])  # load_campaign checked it
    if holdout_seed in spec.seeds:
        raise ValueError(f'held-out seed {holdout_seed} is a tuning seed of the campaign: choose '
                         f'one outside {min(spec.seeds)}-{max(spec.seeds)}')
    recs = campaign_files.records(campaign_dir, spec)
    if not recs:
        raise ValueError(f'{campaign_dir}: no finished tune yet')
    cases = monte_carlo_cases(samples, holdout_seed)
    rows = [tuned_row(v, spec, recs, cases) for v in spec.variants
            if any(k[0] == v for k in recs)]
    laws = []
    for r in rows:
        if r.law not in laws:
            laws.append(r.law)
    rows += [untuned_row(law, spec, cases) for law in laws]
    return doc, spec, rows


def _asked(rows: list[Row], wheres) -> list[dict]:
    """The QUESTIONS that the campaign can answer, on each (where, figure) of `wheres`."""
    by = {r.name: r for r in rows}
    out = []
    for question, a, b in QUESTIONS:
        if a not in by or b not in by:
            continue
        for where, fig in wheres:
            out.append({'question': question, 'where': where, 'figure': fig,
                        **cs.judge(row_label(a), by[a].series(fig), row_label(b),
                                   by[b].series(fig))})
    return out


def comparisons(rows: list[Row]) -> list[dict]:
    """The QUESTIONS on held-out plants and on the tuning scenarios."""
    return _asked(rows, (('held-out plants', 'f_heldout'), ('tuning scenarios', 'f_tuning'),
                         ('held-out chattering', 'chattering_heldout')))


def hard_comparisons(rows: list[Row]) -> list[dict]:
    """The QUESTIONS on each HARD scenario but the nominal plant: f, paired over seeds."""
    return _asked(rows, [(h, f'f_{h}') for h in HARD[1:]])


# ---------------------------------------------------------------------------------------------
# Tables

def seeds_done(spec, rows: list[Row]) -> str:
    """How many seeds each variant's figures come from: '4 per variant' when every tune is
    done, else each variant's own count (an incomplete campaign)."""
    n = len(spec.seeds)
    done = {v: 0 for v in spec.variants}
    done.update({r.name: len(r.per_seed) for r in rows if r.tuned})
    if all(k == n for k in done.values()):
        return f'{n} per variant'
    return ('an incomplete campaign: ' + ', '.join(f'{v} {k}' for v, k in done.items())
            + f' of {n} seeds done')


def stats_table(rows: list[Row], figure: str, fmt: str = '.5f') -> str:
    header = ['variant', 'seeds', 'median', 'mean', 'std', 'worst', 'best']
    body = []
    for r in rows:
        d = cs.describe(list(r.series(figure).values()))
        body.append([row_label(r.name), str(d['n'])] + [f'{d[k]:{fmt}}' for k in
                                                    ('median', 'mean', 'std', 'worst', 'best')])
    return table.render(header, body, markdown=True)


def hard_table(rows: list[Row]) -> str:
    """Median over seeds of f on each HARD scenario, and of its ratio to the same set's f on
    the nominal plant."""
    header = ['variant'] + list(HARD)
    body = []
    for r in rows:
        nominal = r.series('f_nominal')
        cells = [row_label(r.name), f"{np.median(list(nominal.values())):.5f}"]
        for h in HARD[1:]:
            f = r.series(f'f_{h}')
            ratio = np.median([f[s] / nominal[s] for s in f])
            cells.append(f'{np.median(list(f.values())):.5f} ({ratio:.3f}x)')
        body.append(cells)
    return table.render(header, body, markdown=True)


def best_table(rows: list[Row]) -> str:
    header = ['variant', 'best seed', 'f tuning', 'f held-out (mean)', 'f held-out (worst plant)',
              'chattering tuning', 'chattering held-out']
    body = []
    for r in rows:
        s = r.best_seed if r.tuned else min(r.per_seed)
        v = r.per_seed[s]
        body.append([row_label(r.name), str(s) if r.tuned else '-', f"{v['f_tuning']:.5f}",
                     f"{v['f_heldout']:.5f}", f"{v['worst_plant']:.5f}",
                     f"{v['chattering_tuning']:.0f}", f"{v['chattering_heldout']:.0f}"])
    return table.render(header, body, markdown=True)


def render(doc: dict, spec, rows: list[Row], comps: list[dict], plots: list[str],
           command: str, samples: int, holdout_seed: int, hard: list[dict] = ()) -> str:
    seeds = f'{min(spec.seeds)}-{max(spec.seeds)}' if len(spec.seeds) > 1 else str(spec.seeds[0])
    lines = [
        '# Controller comparison from a tuning campaign', '',
        'Generated by:', '', f'    {command}', '',
        f'from the campaign (tuning seeds {seeds}, {seeds_done(spec, rows)}):', '',
        f"    {doc['command']}", '',
        f'- Every variant tuned on the same terms: WOA {spec.population} x {spec.iterations}, '
        f"scenarios {','.join(spec.scenarios)}, aggregate {spec.aggregate}, chattering weight "
        f'{spec.chattering_weight:g}, {spec.duration:g} s episodes, {spec.coordinates} '
        'coordinates, agent 0 = the untuned schema defaults of the variant.',
        f'- Held-out plants: {samples} sampled plants (masses and inertias within +-4 %) with '
        f'the disturbance {disturbance_text()}, seed {holdout_seed}, disjoint from the tuning '
        'seeds: no tune saw these plants.',
        '- "untuned" rows: the schema defaults every tune starts from.', '',
        '## f on the tuning scenarios (over seeds)', '', stats_table(rows, 'f_tuning'), '',
        '## f on held-out plants (mean over the plants, over seeds)', '',
        stats_table(rows, 'f_heldout'), '',
        '## Worst held-out plant (over seeds)', '', stats_table(rows, 'worst_plant'), '',
        '## Chattering (effort total variation, mean over scenarios and joints)', '',
        'Tuning scenarios:', '', stats_table(rows, 'chattering_tuning', '.0f'), '',
        'Held-out plants:', '', stats_table(rows, 'chattering_heldout', '.0f'), '',
        '## Scenarios where the controllers can differ', '',
        'f of each set on the nominal plant and on each scenario of msgs_docs/scenarios.md '
        '(the mean over its plants): the median over seeds, and in brackets the median of its '
        'ratio to the same set on the nominal plant (the degradation).', '',
        hard_table(rows), '',
        '## Best set per variant (lowest tuning cost over the seeds)', '', best_table(rows), '',
        '## Verdicts (paired over seeds; unpaired where an incomplete campaign gives two '
        'variants different seeds; two-sided, alpha = 0.05; r < 0: the first is lower; where '
        'a paired test cannot decide, the seeds that would at 80 % power)',
        '',
    ]
    lines += _verdict_lines(comps)
    lines += ['', '## Verdicts on the scenarios where the controllers can differ (f, paired over '
              'seeds, as above)', '']
    lines += _verdict_lines(hard)
    lines += ['', '## Plots', '',
              'Tracking, control and membership figures: SMC and T1-FSMC = their campaign best '
              'sets, T2-FSMC = the untuned defaults, OT2-FSMC = the campaign best t2fsmc set.', '']
    lines += [f'![{p}]({p})' for p in plots]
    return '\n'.join(lines) + '\n'


def _verdict_lines(comps) -> list[str]:
    lines, last = [], None
    for c in comps:
        if c['question'] != last:
            lines += ['', f"**{c['question']}**", '']
            last = c['question']
        lines.append(f"- {c['where']}: {c['verdict']}")
    return lines


def results_document(doc, spec, rows, comps, command, samples, holdout_seed,
                     hard=()) -> dict:
    return {'command': command, 'campaign': doc, 'held_out': {'samples': samples,
                                                                'seed': holdout_seed},
            'rows': [{'name': r.name, 'label': row_label(r.name), 'law': r.law, 'tuned': r.tuned,
                      'best_seed': r.best_seed, 'best_values': r.best_values,
                      'per_seed': {str(s): v for s, v in r.per_seed.items()},
                      'stats': {f: cs.describe(list(r.series(f).values())) for f in FIGURES}}
                     for r in rows],
            'comparisons': comps, 'hard_scenarios': list(HARD),
            'hard_comparisons': list(hard)}


# ---------------------------------------------------------------------------------------------
# The best sets on the paper scenario (for the tracking, control and membership figures)

def best_sets(rows) -> dict:
    """Plot key -> parameter set, keys of labels.LAW_LABELS: SMC and T1-FSMC tuned, T2-FSMC
    untuned (before tuning), OT2-FSMC = the best tuned t2fsmc set (after tuning)."""
    by = {r.name: r for r in rows}
    sets = {}
    for key, name in (('smc', 'smc'), ('t1fsmc', 't1fsmc'), ('t2fsmc', 't2fsmc untuned'),
                      ('ot2fsmc', 't2fsmc')):
        if name in by:
            sets[key] = dict(by[name].best_values, variant=key)
    return sets


def best_set_results(rows, spec, out_dir: Path) -> Results | None:
    """The nominal and corner episodes of every valid best set (best_sets) on the paper
    scenario of the campaign's episode length, no Monte Carlo; None if there is no set."""
    sets = best_sets(rows)
    if not sets:
        return None
    settings = Settings(out_dir=out_dir, duration=spec.duration)
    cases = deterministic_cases()
    episodes = {k: simulate(v, cases, spec.duration, settings.settle_time)
                for k, v in sets.items() if not schema.validate(v)}
    return Results(settings, sets, cases, [], episodes, {}, 0.0)


def run(campaign_dir, out_dir, samples: int, holdout_seed: int | None, command: str,
        stop: NotedStop | None = None) -> dict:
    """Evaluate and write the report; within ``stop.raising()`` until the files are written
    (a stop then raises KeyboardInterrupt with nothing written; once they are, they are
    finished)."""
    t0 = time.perf_counter()
    holdout_seed = HOLDOUT_SEED if holdout_seed is None else holdout_seed
    entry_points.load(('episode',))   # outside raising(): see entry_points.load
    with (stop or NotedStop()).raising():
        doc, spec, rows = evaluate(campaign_dir, samples, holdout_seed)
        comps, hard = comparisons(rows), hard_comparisons(rows)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    recs = campaign_files.records(campaign_dir, spec)
    plots = write_campaign_plots(rows, recs, spec, best_set_results(rows, spec, out_dir),
                                 out_dir)
    wall = time.perf_counter() - t0
    (out_dir / 'report.md').write_text(render(doc, spec, rows, comps, plots, command, samples,
                                              holdout_seed, hard))
    result = encode(results_document(doc, spec, rows, comps, command, samples, holdout_seed,
                                     hard))
    (out_dir / 'results.json').write_text(dumps(result, indent=1) + '\n')
    for c in comps:
        print(f"{c['question']} [{c['where']}] {c['verdict']}")
    print(f'wrote {out_dir}/: report.md, results.json, {", ".join(plots)} ({wall:.1f} s)')
    return result
