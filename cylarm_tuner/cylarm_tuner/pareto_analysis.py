"""The analysis behind pareto_report: a sweep of campaigns (one chattering weight each) judged on
every scenario, its fronts, and the paper's claims answered one by one.

Every tuned set of the sweep runs ONE batched episode over the plants of all SCENARIOS: the
held-out plants (report_sim.monte_carlo_cases, no tuning seed), the nominal plant and each
scenario where the controllers can differ (campaign_report.HARD; `noise` with the set's tuning
seed). Per scenario each set gives the means over that scenario's plants of f (Eq. 28), the
steady-state f_steady (t >= the settle time) and the chattering (the effort's total variation).

Fronts (per scenario, variant and seed): the nondominated (f_steady, chattering) of the sets of
every weight (pareto.front). One reference point R per scenario over every front of it; a
front's figure is the share of the box from the best point of all fronts to R it leaves
undominated (1 - hypervolume / box): lower is better, as a cost.

At equal tracking error: for two variants, the level L = the worst of their fronts' best
f_steady, the one tracking error every front of both reaches; each front's figure is the least
chattering among its points with f_steady <= L.

The claims, for OT2-FSMC (t2fsmc tuned) against each other tuned variant, on the sets of the
lowest weight (the paper's cost, when the sweep includes weight 0): "reduces tracking error" is f
on the nominal plant (the paper scenario, whose floor docs/design.md §12 bounds); "eliminates
chattering" is the chattering at equal tracking error on held-out plants; "robust against
uncertainty" is each hard scenario's degradation f_scenario / f_nominal. Every one is paired
over seeds (campaign_stats.judge), with what sample would decide it where the data do not.
"""
from __future__ import annotations

import numpy as np

from . import campaign_stats as cs, pareto
from .campaign_report import HARD, QUESTIONS
from .labels import row_label
from .metrics import DEFAULT_SETTLE_TIME
from .report_sim import monte_carlo_cases, simulate
from .scenarios import plant_cases

HELD_OUT = 'held-out'
SCENARIOS = (HELD_OUT,) + HARD          # HARD starts with 'nominal'
F, F_STEADY, CHATTERING = 0, 1, 2       # the figures of one set on one scenario
CLAIMS = ('reduces tracking error', 'eliminates chattering', 'robust against uncertainty')
#: The claims' comparisons: OT2-FSMC against each other tuned variant (QUESTIONS' pairs).
PAIRS = tuple((a, b) for _q, a, b in QUESTIONS if not b.endswith('untuned'))


def cases_of(scenario: str, seed: int, samples: int, holdout_seed: int) -> list:
    if scenario == HELD_OUT:
        return monte_carlo_cases(samples, holdout_seed)
    return plant_cases([scenario], seed)


def figures(recs: dict, spec, samples: int, holdout_seed: int, progress=None,
            stop=lambda: False) -> dict:
    """{scenario: {(weight, variant, seed): (f, f_steady, chattering)}} of every tuned set;
    KeyboardInterrupt when stop() is true between two sets."""
    out = {sc: {} for sc in SCENARIOS}
    plants = {}   # tuning seed -> (every scenario's plants, each scenario's slice of them)
    for i, ((w, v, s), r) in enumerate(sorted(recs.items())):
        if stop():
            raise KeyboardInterrupt
        if s not in plants:
            cases, spans = [], {}
            for sc in SCENARIOS:
                c = cases_of(sc, s, samples, holdout_seed)
                spans[sc] = slice(len(cases), len(cases) + len(c))
                cases += c
            plants[s] = cases, spans
        cases, spans = plants[s]
        m = simulate(r['best_values'], cases, spec.duration, DEFAULT_SETTLE_TIME).metrics
        for sc, sl in spans.items():
            out[sc][w, v, s] = (float(np.mean(m.cost[sl])), float(np.mean(m.cost_steady[sl])),
                                float(np.mean(m.chattering[sl])))
        if progress:
            progress(i + 1, len(recs))
    return out


def fronts(points: dict, spec) -> dict:
    """{variant: {seed: front (k, 2)}} of (f_steady, chattering) over every weight."""
    out = {}
    for v in spec.variants:
        for s in spec.seeds:
            p = [(xy[F_STEADY], xy[CHATTERING]) for (_w, v2, s2), xy in points.items()
                 if v2 == v and s2 == s]
            if p:
                out.setdefault(v, {})[s] = pareto.front(p)
    return out


def undominated(front: np.ndarray, reference, ideal) -> float:
    """The share of the box [ideal, reference] that `front` leaves undominated."""
    box = float(np.prod(np.asarray(reference) - np.asarray(ideal)))
    return 1.0 - pareto.hypervolume(front, reference) / box


def chattering_at(front: np.ndarray, level: float) -> float:
    """The least chattering among the front's points with f_steady <= level (a front is sorted
    by f_steady with the chattering descending: the last such point)."""
    ok = front[front[:, 0] <= level]
    if not len(ok):
        raise ValueError(f'no point of the front reaches f_steady <= {level:g}')
    return float(ok[-1, 1])


def equal_tracking(fa: dict, fb: dict) -> tuple[float, dict, dict]:
    """(L, {seed: chattering at L} of a, of b): L the worst best f_steady of all their fronts."""
    level = max(float(f[0, 0]) for f in list(fa.values()) + list(fb.values()))
    return (level, {s: chattering_at(f, level) for s, f in fa.items()},
            {s: chattering_at(f, level) for s, f in fb.items()})


def analyse(points: dict, spec) -> dict:
    """One scenario's fronts, reference, ideal, undominated shares and verdicts (the QUESTIONS
    on the undominated share, and on the chattering at equal tracking error)."""
    fr = fronts(points, spec)
    every = [f for by_seed in fr.values() for f in by_seed.values()]
    reference = pareto.reference_point(every)
    ideal = np.concatenate(every).min(axis=0)
    missed = {v: {s: undominated(f, reference, ideal) for s, f in by_seed.items()}
              for v, by_seed in fr.items()}
    comps, equal = [], []
    for question, a, b in QUESTIONS:
        if a in missed and b in missed:
            comps.append({'question': question,
                          **cs.judge(row_label(a), missed[a], row_label(b), missed[b])})
            level, ca, cb = equal_tracking(fr[a], fr[b])
            equal.append({'question': question, 'level': level,
                          **cs.judge(row_label(a), ca, row_label(b), cb)})
    return {'fronts': fr, 'reference': reference, 'ideal': ideal, 'undominated': missed,
            'comparisons': comps, 'equal_tracking': equal}


def _by_seed(points: dict, w: float, v: str, figure: int) -> dict:
    return {s: xy[figure] for (w2, v2, s), xy in points.items() if w2 == w and v2 == v}


def claims(by_scenario: dict, analyses: dict, weights, floor_doc=None) -> list[dict]:
    """The paper's three claims for each PAIRS (a, b) present in the sweep: one dict per
    (claim, pair, where) with its judge() verdict; the tracking claim with the median share
    above the floor of each variant when `floor_doc` (floor.py's file) is given."""
    w = min(weights)
    nominal = by_scenario['nominal']
    variants = {v for (_w, v, _s) in nominal}
    out = []
    for a, b in PAIRS:
        if a not in variants or b not in variants:
            continue
        fa, fb = _by_seed(nominal, w, a, F), _by_seed(nominal, w, b, F)
        item = {'claim': 'reduces tracking error', 'a': a, 'b': b,
                'where': 'f on the nominal plant (the paper scenario)', **cs.judge(
                    row_label(a), fa, row_label(b), fb)}
        if floor_doc is not None:
            lo = float(floor_doc['bound']['f'])
            item['above_floor_pct'] = {v: float(100.0 * (np.median(list(f.values())) / lo - 1))
                                       for v, f in ((a, fa), (b, fb))}
        out.append(item)
        eq = next(e for e in analyses[HELD_OUT]['equal_tracking']
                  if e['comparison']['a'] == row_label(a) and e['comparison']['b'] == row_label(b))
        out.append({'claim': 'eliminates chattering', 'a': a, 'b': b,
                    'where': f"held-out plants, at equal tracking error (f_steady <= "
                             f"{eq['level']:.3g}, from the fronts)",
                    **{k: eq[k] for k in ('comparison', 'verdict', 'seeds_to_decide')}})
        for h in HARD[1:]:
            da, db = ({s: by_scenario[h][w, v, s][F] / nominal[w, v, s][F]
                       for s in f} for v, f in ((a, fa), (b, fb)))
            out.append({'claim': 'robust against uncertainty', 'a': a, 'b': b,
                        'where': f'{h}: f / f on the nominal plant',
                        **cs.judge(row_label(a), da, row_label(b), db)})
    return sorted(out, key=lambda c: CLAIMS.index(c['claim']))   # stable: pairs in order
