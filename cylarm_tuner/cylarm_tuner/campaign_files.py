"""A campaign folder: its settings (CampaignSpec, campaign.json), the record of each finished
tune, the summary, and how they are read. What it holds (campaign.py writes it):

* ``campaign.json``: the settings, the command and the date every file carries (written once);
* ``tunes/<variant>/seed<k>.yaml``: the parameter file, as ``tune --out`` writes it (its header
  has the ``tune`` command that reproduces it), ``seed<k>.history.json`` beside it, and
  ``seed<k>.record.json``: one machine-readable record (options, best set, costs, the
  convergence curve), written last, so its presence means the tune is complete;
* ``summary.json``: every finished tune's cost and the best seed per variant.
"""
from __future__ import annotations

import json
import shlex
from dataclasses import dataclass, fields
from pathlib import Path

from .jsonio import check_fields, load
from .files import atomic_write, now
from .scenarios import parse_scenarios
from .tuning import TuneOptions

PROG = 'campaign'  # the campaign executable, as campaign.json's command names it
FORMAT, VERSION = 'cylarm_tuner.campaign', 1
RECORD_FORMAT = 'cylarm_tuner.campaign.record'
DEFAULT_VARIANTS = ('smc', 't1fsmc', 't2fsmc', 't2fsmc-surface')
#: campaign.json's fields and the kinds of the spec's (jsonio.check_fields)
CAMPAIGN_FIELDS = {'spec': 'object', 'command': 'text', 'date': 'text'}
SPEC_FIELDS = {'variants': 'texts', 'seeds': 'integers', 'population': 'integer',
               'iterations': 'integer', 'duration': 'number', 'scenarios': 'texts',
               'aggregate': 'text', 'chattering_weight': 'number', 'coordinates': 'text',
               'init': 'text'}
#: what the readers of a record use (summary, report, install_best)
RECORD_FIELDS = {'variant': 'text', 'law': 'text', 'seed': 'integer', 'best_cost': 'number',
                 'default_cost': 'number', 'best_x': 'numbers', 'best_values': 'object',
                 'best_scenario_cost': 'numbers', 'best_chattering': 'numbers',
                 'convergence': 'numbers', 'options': 'object'}


#: The seed of the held-out plants the reports judge a campaign's sets on: far from any tuning
#: seed a campaign would use (a campaign with it and a report is refused).
HOLDOUT_SEED = 1_000_000

@dataclass(frozen=True)
class CampaignSpec:
    """What determines a campaign's result (all tunes share every field but the seed)."""

    variants: tuple = DEFAULT_VARIANTS
    seeds: tuple = tuple(range(10))
    population: int = 30
    iterations: int = 200
    duration: float = 20.0
    scenarios: tuple = ('nominal',)
    aggregate: str = 'mean'
    chattering_weight: float = 0.0
    coordinates: str = 'centred'
    init: str = 'defaults'

    def tune_options(self, out: str, variant: str, seed: int) -> TuneOptions:
        path = str(Path(out) / 'tunes' / variant / f'seed{seed}.yaml')
        return TuneOptions(variant=variant, population=self.population,
                           iterations=self.iterations, seed=seed, scenarios=list(self.scenarios),
                           aggregate=self.aggregate, chattering_weight=self.chattering_weight,
                           duration=self.duration, init=self.init, coordinates=self.coordinates,
                           out=path, checkpoint='')

    def as_dict(self) -> dict:
        return {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v
                for f in fields(self)}

    @classmethod
    def from_dict(cls, d: dict, where: str = 'spec') -> 'CampaignSpec':
        """The spec of a campaign file's ``spec`` object; ValueError naming ``where`` and what
        is missing or of another kind."""
        if not isinstance(d, dict):
            raise ValueError(f'{where} is not an object')
        check_fields(d, SPEC_FIELDS, where)
        try:
            parse_scenarios(d['scenarios'])
        except ValueError as exc:
            raise ValueError(f'{where}: scenarios: {exc}') from None
        return cls(**{f.name: tuple(d[f.name]) if isinstance(d[f.name], list) else d[f.name]
                      for f in fields(cls)})

    def command(self, out: str) -> str:
        seeds = ','.join(str(s) for s in self.seeds)
        return shlex.join([PROG, '--variants', ','.join(self.variants), '--seeds', seeds,
                           '--population', str(self.population),
                           '--iterations', str(self.iterations),
                           '--duration', f'{self.duration:g}',
                           '--scenarios', ','.join(self.scenarios),
                           '--aggregate', self.aggregate,
                           '--chattering-weight', f'{self.chattering_weight:g}',
                           '--coordinates', self.coordinates, '--out', out])


def record_path(params_path: str) -> str:
    return str(params_path)[:-len('.yaml')] + '.record.json'


def load_record(path, variant: str | None = None, seed: int | None = None) -> dict | None:
    """A finished tune's record, or None if there is none (then it runs). A file that is not a
    whole record (of ``variant`` and ``seed``, when given) is a ValueError naming it: records
    are written whole (temp file and rename), so it was damaged, or is another program's."""
    try:
        doc = load(path, 'a campaign tune record')
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise ValueError(f'{path}: {exc.strerror or exc}') from None
    fix = 'remove it to run that tune again'
    if doc.get('format') != RECORD_FORMAT:
        raise ValueError(f'{path}: not a campaign tune record (format {doc.get("format")!r}); '
                         f'{fix}')
    try:
        check_fields(doc, RECORD_FIELDS, str(path))
    except ValueError as exc:
        raise ValueError(f'{exc}; {fix}') from None
    from cylarm_controller_node import schema
    try:
        want = set(schema.defaults(doc['law']))
    except (KeyError, ValueError):
        raise ValueError(f"{path}: law {doc['law']!r} is not a control law; {fix}") from None
    if set(doc['best_values']) != want:
        lacks = sorted(want - set(doc['best_values'])) or sorted(set(doc['best_values']) - want)
        raise ValueError(f"{path}: best_values is not a parameter set of {doc['law']} "
                         f"({', '.join(lacks[:3])}{' ...' if len(lacks) > 3 else ''}); {fix}")
    if (variant, seed) != (None, None) and (doc['variant'], doc['seed']) != (variant, seed):
        raise ValueError(f"{path}: the record of {doc['variant']} seed {doc['seed']}, not of "
                         f'{variant} seed {seed}; {fix}')
    return doc


# ---------------------------------------------------------------------------------------------
# The campaign folder

def load_campaign(out) -> dict:
    """campaign.json of a campaign folder (its settings, command and date); ValueError naming
    the file and what is wrong with it, or why it cannot be read."""
    path = Path(out) / 'campaign.json'
    try:
        doc = load(path, 'a campaign file')
    except OSError as exc:
        raise ValueError(f'{path}: {exc.strerror or exc}') from None
    if doc.get('format') != FORMAT:
        raise ValueError(f'{path} is not a campaign file (format {doc.get("format")!r})')
    check_fields(doc, CAMPAIGN_FIELDS, str(path))
    CampaignSpec.from_dict(doc['spec'], f'{path}: spec')
    return doc


def load_spec(out) -> CampaignSpec:
    """The settings of the campaign in ``out``."""
    return CampaignSpec.from_dict(load_campaign(out)['spec'])


def records(out, spec: CampaignSpec | None = None) -> dict:
    """(variant, seed) -> record of every finished tune of the campaign in ``out``."""
    spec = spec or load_spec(out)
    found = {}
    for v in spec.variants:
        for s in spec.seeds:
            rec = load_record(record_path(spec.tune_options(str(out), v, s).out), v, s)
            if rec is not None:
                found[v, s] = rec
    return found


def summary(spec: CampaignSpec, done: dict) -> dict:
    """Per variant: the finished seeds' costs and the best seed (ties: the lowest seed)."""
    per = {}
    for v in spec.variants:
        costs = {s: done[v, s]['best_cost'] for s in spec.seeds if (v, s) in done}
        finite = {s: c for s, c in costs.items() if isinstance(c, (int, float))}
        best = min(finite, key=lambda s: (finite[s], s)) if finite else None
        per[v] = {'done': len(costs), 'of': len(spec.seeds),
                  'best_seed': best, 'best_cost': None if best is None else finite[best],
                  'costs': {str(s): c for s, c in costs.items()}}
    return {'format': FORMAT + '.summary', 'version': VERSION, 'spec': spec.as_dict(),
            'complete': len(done) == len(spec.variants) * len(spec.seeds), 'variants': per}


def check_folder(out: str, spec: CampaignSpec) -> dict | None:
    """The campaign file of `out` when it holds this campaign, None when there is none yet
    (nothing is written); ValueError with one line for a campaign with other settings."""
    if not (Path(out) / 'campaign.json').is_file():
        return None
    doc = load_campaign(out)
    if doc.get('spec') != spec.as_dict():
        theirs = CampaignSpec.from_dict(doc['spec'])
        diff = [f'{f.name} {getattr(theirs, f.name)!r} there, {getattr(spec, f.name)!r} here'
                for f in fields(spec) if getattr(theirs, f.name) != getattr(spec, f.name)]
        raise ValueError(f'{out} holds a campaign with other settings ({"; ".join(diff)}): '
                         f'give the same options to resume it, or another --out')
    return doc


def open_folder(out: str, spec: CampaignSpec) -> str:
    """Create or reopen the campaign folder; the date its files carry."""
    path = Path(out) / 'campaign.json'
    doc = check_folder(out, spec)
    if doc is not None:
        return doc['date']
    date = now()
    atomic_write(path, json.dumps({'format': FORMAT, 'version': VERSION,
                                    'spec': spec.as_dict(), 'command': spec.command(out),
                                    'date': date}, indent=1) + '\n')
    return date
