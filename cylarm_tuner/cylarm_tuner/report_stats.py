"""The numbers of the comparison report and what they say: statistics over the plants, the
verdicts on the paper's claims (each a list of strict inequalities between measured numbers),
the notes a reader needs to interpret them, and results.json. No files are written here.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from cylarm_controller_node import schema

from .episode import Scenario
from .labels import LAW_LABELS
from .metrics import Metrics
from .scenarios import UNCERTAINTY, PlantCase
from .report_sim import Results, Settings, disturbance_text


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


# ---------------------------------------------------------------------------------------------
# Notes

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
