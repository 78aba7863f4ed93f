"""A tune as a library: its options (TuneOptions), the WOA run on a tuning problem, and its
files: the parameter file (a ROS parameter file with a header saying how it was made), the
history (the convergence curve) and the checkpoint (options and WOA state, to resume).

The tune executable (tune.py) parses options and calls these; a campaign (campaign.py) runs
the same tune as a task. Files are written whole (files.atomic_write) and dated by files.now.
"""
from __future__ import annotations

import json
import shlex
from dataclasses import asdict, dataclass, field

import numpy as np

from cylarm_common.paramspec import plain
from cylarm_controller_node import schema

from .files import atomic_write, now
from .jsonio import check_fields, encode, number
from .scenarios import parse_scenarios
from .space import SearchSpace
from .woa import woa
from .woa_state import WOAState, state_from_dict, state_to_dict

PROG = 'tune'  # the tune executable, as a parameter file's "reproduce" line names it
CHECKPOINT_FORMAT = 'cylarm_tuner.tune.checkpoint'


#: a checkpoint's options (jsonio.check_fields): all but init, coordinates and the paths are
#: required (the coordinates are those the WOA state holds)
OPTION_KINDS = {'variant': 'text', 'population': 'integer', 'iterations': 'integer',
                'seed': 'integer', 'scenarios': 'texts', 'aggregate': 'text',
                'chattering_weight': 'number', 'duration': 'number', 'init': 'text',
                'coordinates': 'text', 'out': 'text', 'checkpoint': 'text',
                'checkpoint_every': 'integer'}


REQUIRED_OPTIONS = ('variant', 'population', 'iterations', 'seed', 'scenarios', 'aggregate',
                    'chattering_weight', 'duration')


CHECKPOINT_VERSION = 1


INITS = ('defaults', 'random')


@dataclass
class TuneOptions:
    """The options that determine the result (and the output paths)."""

    variant: str = 'ot2fsmc'
    population: int = 30
    iterations: int = 100
    seed: int = 0
    scenarios: list = field(default_factory=lambda: ['nominal'])
    aggregate: str = 'mean'
    chattering_weight: float = 0.0
    duration: float = 20.0
    init: str = 'defaults'
    coordinates: str = 'centred'
    out: str = ''
    checkpoint: str = ''
    checkpoint_every: int = 10

    RESULT_FIELDS = ('variant', 'population', 'iterations', 'seed', 'scenarios', 'aggregate',
                     'chattering_weight', 'duration', 'init', 'coordinates')

    def command(self) -> str:
        """The command line that reproduces this run's result and file."""
        args = [PROG, '--variant', self.variant, '--population', str(self.population),
                '--iterations', str(self.iterations), '--seed', str(self.seed),
                '--scenarios', ','.join(self.scenarios), '--aggregate', self.aggregate,
                '--chattering-weight', f'{self.chattering_weight:g}',
                '--duration', f'{self.duration:g}', '--init', self.init,
                '--coordinates', self.coordinates, '--out', self.out]
        return shlex.join(args)


def _stem(out: str) -> str:
    p = str(out)
    for suffix in ('.yaml', '.yml'):
        if p.endswith(suffix):
            return p[:-len(suffix)]
    return p


def history_path(out: str) -> str:
    return _stem(out) + '.history.json'


def default_checkpoint(out: str) -> str:
    return _stem(out) + '.ckpt.json'


def best_values(space: SearchSpace, best_x, base: dict) -> dict:
    """The complete parameter set: ``base`` with the tuned entries of ``best_x`` (repaired)."""
    values = space.decode(np.asarray(best_x, dtype=float), base)
    values['variant'] = space.variant
    reasons = schema.validate(values)
    if reasons:  # the repair makes this impossible; never write an invalid file
        raise RuntimeError('tuned set is invalid: ' + '; '.join(reasons))
    return values


def params_text(values: dict, opts: TuneOptions, state: WOAState, default_cost: float,
                date: str | None = None) -> str:
    done = state.t >= state.iterations
    header = '\n'.join([
        f'cylarm_controller parameters for variant {opts.variant}, tuned offline by WOA '
        f'(cylarm_tuner.tune)',
        f'cost {state.leader_cost:.10g}: paper f (Eq. 28)'
        + (f' + {opts.chattering_weight:g} x mean chattering TV' if opts.chattering_weight
           else '')
        + f", {opts.aggregate} over scenarios {','.join(opts.scenarios)}, {opts.duration:g} s "
        f'episodes, chattering weight {opts.chattering_weight:g}; the default set scores '
        f'{default_cost:.10g}',
        f'seed {opts.seed}, population {opts.population}, iterations {state.t}/{opts.iterations}'
        + ('' if done else ' (INTERRUPTED: best so far)') + f', init {opts.init}, '
        f'coordinates {opts.coordinates}, evaluations {state.evaluations}',
        f'scenarios {",".join(opts.scenarios)}, aggregate {opts.aggregate}',
        f'reproduce: {opts.command()}',
        f'date {date or now()}',
        f'load with: --ros-args --params-file {opts.out}',
    ])
    return schema.dump_params(values, schema.NODE_NAME, header=header)


def checkpoint_doc(opts: TuneOptions, state: WOAState, default_cost: float,
                   base_values: dict) -> dict:
    """The checkpoint: options, the base (untuned) parameter set, the WOA state.

    The base set is stored so that a resumed run completes with the parameters it started
    with even if the shipped parameter files changed in between."""
    return {'format': CHECKPOINT_FORMAT, 'version': CHECKPOINT_VERSION, 'written': now(),
            'options': asdict(opts), 'default_cost': encode(default_cost),
            'base_values': plain(base_values), 'woa': state_to_dict(state)}


def write_checkpoint(path, opts, state, default_cost, base_values):
    atomic_write(path, json.dumps(checkpoint_doc(opts, state, default_cost, base_values))
                  + '\n')


def read_checkpoint(path) -> tuple[TuneOptions, WOAState, float, dict]:
    """The checkpoint's options, WOA state, default cost and base set; ValueError (with the
    reason) for anything that is not a complete checkpoint of this format."""
    with open(path) as f:
        try:
            doc = json.load(f)
        except json.JSONDecodeError as exc:
            raise ValueError(f'not JSON ({exc})') from None
    if not isinstance(doc, dict):
        kind = {type(None): 'null', list: 'array', str: 'string', bool: 'boolean'}.get(
            type(doc), 'number')
        raise ValueError(f'not a tune checkpoint (a JSON {kind}, not an object)')
    if doc.get('format') != CHECKPOINT_FORMAT or doc.get('version') != CHECKPOINT_VERSION:
        raise ValueError(f'not a tune checkpoint (format {doc.get("format")!r}, '
                         f'version {doc.get("version")!r})')
    try:
        known = {k: v for k, v in doc['options'].items() if k in TuneOptions.__dataclass_fields__}
        check_fields(known, {k: kind for k, kind in OPTION_KINDS.items()
                             if k in known or k in REQUIRED_OPTIONS}, 'options')
        for k in ('chattering_weight', 'duration'):  # "inf" or "nan" as jsonio writes them
            known[k] = number(known[k])
        if known.get('init', INITS[0]) not in INITS:
            raise ValueError(f"options: init {known['init']!r} is not one of {', '.join(INITS)}")
        try:
            parse_scenarios(known['scenarios'])
        except ValueError as exc:
            raise ValueError(f'options: scenarios: {exc}') from None
        state = state_from_dict(doc['woa'])
        known['coordinates'] = state.coordinates  # what the state searched in
        return (TuneOptions(**known), state, number(doc['default_cost']),
                dict(doc['base_values']))
    except (KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f'incomplete checkpoint ({type(exc).__name__}: {exc})') from None


def history_doc(opts, state, default_cost, problem=None, best=None) -> dict:
    """The convergence curve and the best set's per-scenario figures (the history file)."""
    doc = {'variant': opts.variant, 'population': opts.population,
           'iterations': opts.iterations, 'completed': state.t, 'seed': opts.seed,
           'scenarios': opts.scenarios, 'aggregate': opts.aggregate,
           'chattering_weight': opts.chattering_weight, 'duration': opts.duration,
           'init': opts.init, 'coordinates': opts.coordinates,
           'evaluations': state.evaluations,
           'best_cost': encode(state.history),
           'final_cost': encode(state.leader_cost), 'default_cost': encode(default_cost)}
    if problem is not None and best is not None:
        doc['scenario_labels'] = problem.labels
        doc['best_scenario_cost'] = encode(best['scenario_cost'][0])
        doc['best_chattering'] = encode(best['chattering'][0].mean(axis=0))
    return doc


def write_history(path, opts, state, default_cost, problem=None, best=None, elapsed=None):
    doc = history_doc(opts, state, default_cost, problem, best)
    if elapsed is not None:
        doc['elapsed_s'] = round(float(elapsed), 3)
    atomic_write(path, json.dumps(doc, indent=1) + '\n')


def run_woa(problem, opts: TuneOptions, state: WOAState | None = None,
            callback=None) -> WOAState:
    """The WOA run of these options on ``problem``, from the start or from ``state``; with
    init 'defaults' agent 0 is the problem's base (untuned) set (woa's ``init``)."""
    space = problem.space
    if state is not None and state.done:
        return state
    init = space.encode(problem.base_values)[None] if opts.init == 'defaults' else None
    return woa(problem, space.lower, space.upper, opts.population, opts.iterations, opts.seed,
               coordinates=opts.coordinates, init=init, callback=callback, state=state).state
