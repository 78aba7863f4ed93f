"""tune: WOA-tune a controller variant offline and write a ROS parameter file.

    tune [--variant ot2fsmc] [--population 30] [--iterations 100] [--seed 0]
         [--scenarios nominal[,corners,random:N,disturbance]] [--aggregate mean|max]
         [--chattering-weight 0] [--duration 20] [--init defaults|random]
         [--coordinates centred|unit|raw]
         [--out out/tune_<variant>.yaml] [--checkpoint FILE] [--checkpoint-every 10]
         [--push /cylarm_controller] [--push-timeout 5] [--quiet]
    tune --resume out/tune_<variant>.ckpt.json [--out ...] [--push ...]
    (also: python -m cylarm_tuner.tune ...)

The cost is the paper's f (Eq. 28) of the in-process episodes (objective.TuningProblem); the
optimiser is cylarm_tuner.woa (Eq. 20-27) in coordinates centred on the schema's search ranges
(space.SearchSpace; --coordinates). --variant is a control law or a surface-only ablation such
as t2fsmc-surface (space.parse_tunable). Everything is deterministic for the options that affect
the result (variant, population, iterations, seed, scenarios, aggregate, chattering weight,
duration, init, coordinates); the paths, --push and --quiet do not change it.

Initial population (--init): 'defaults' (the default) makes agent 0 the variant's untuned schema
defaults (``schema.defaults(variant, preset=False)``, never a shipped tuned file), clipped into
the search box; the other agents are woa()'s own draws for the seed (woa's ``init``); so the
tuned cost is never worse than the default set's. 'random' is woa()'s own initialisation (all
agents uniform in the box).

Outputs (written atomically: temp file + os.replace):

* --out: a ROS parameter file (``--ros-args --params-file FILE``) for node cylarm_controller
  holding the COMPLETE parameter set of the variant: its defaults with the best tuned values,
  ``variant`` set to the requested variant. A header comment gives the cost, the options, the
  command that reproduces the file, and the date (``SOURCE_DATE_EPOCH`` overrides the clock,
  for reproducible files).
* beside it ``<stem>.history.json``: the best cost after every iteration (the convergence
  curve), the default set's cost, the best set's per-scenario costs.
* --checkpoint (default ``<stem>.ckpt.json``): the WOA state and the options, every
  --checkpoint-every iterations and at the end, so a kill loses little.

Ctrl-C or SIGTERM writes the best-so-far parameter file and the checkpoint, says in one line
how to resume, and exits with status 0 (before the first iteration: nothing is written; while
the files are written or the push waits: the files are finished first). ``--resume
CHECKPOINT`` restores the options from the checkpoint and continues to the same final result as
the uninterrupted run.

--push NODE: after the file is written, send the set (minus read-only parameters) to the live
node with SetParametersAtomically (push.py), waiting at most --push-timeout s (default 5) for
the node and its answer. Exit status 3 if that fails; the file stays.

Every output path, the --push node name and --push-timeout are checked before the run starts.

Exit status (README, "Exit status"): 0 done or stopped by Ctrl-C/SIGTERM, 2 bad options or
checkpoint (one line naming the problem), 3 push failed.
"""
from __future__ import annotations

if __name__ == '__main__':  # an executable: a signal during the imports below exits 0
    from cylarm_common.exits import exit_on_signals
    exit_on_signals('tune: stopped before it started; nothing written')

import argparse
import datetime as _dt
import json
import math
import os
import shlex
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from cylarm_common.exits import EXIT_BAD_INPUT, EXIT_OK, EXIT_PUSH_FAILED, NotedStop
from cylarm_common.paramspec import plain
from cylarm_controller_node import schema

from . import objective as objective_mod, warmup
from .episode import Scenario
from .jsonio import check_fields, encode, number
from .space import TUNABLE, SearchSpace
from .woa import (COORDINATES, WOAInterrupted, WOAState, result_from_state, state_from_dict,
                  state_to_dict, woa)

CHECKPOINT_FORMAT = 'cylarm_tuner.tune.checkpoint'
#: a checkpoint's options (jsonio.check_fields): all but init, coordinates and the paths are
#: required (older checkpoints lack coordinates, which their WOA state then gives)
OPTION_KINDS = {'variant': 'text', 'population': 'integer', 'iterations': 'integer',
                'seed': 'integer', 'scenarios': 'texts', 'aggregate': 'text',
                'chattering_weight': 'number', 'duration': 'number', 'init': 'text',
                'coordinates': 'text', 'out': 'text', 'checkpoint': 'text',
                'checkpoint_every': 'integer'}
REQUIRED_OPTIONS = ('variant', 'population', 'iterations', 'seed', 'scenarios', 'aggregate',
                    'chattering_weight', 'duration')
CHECKPOINT_VERSION = 1
EXIT_BAD_INPUT, EXIT_PUSH = EXIT_BAD_INPUT, EXIT_PUSH_FAILED
EXIT_INTERRUPTED = EXIT_OK  # a stop asked for is a normal end: best so far and checkpoint kept
INITS = ('defaults', 'random')
PROG = 'tune'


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


# ---------------------------------------------------------------------------------------------
# Files

def _atomic_write(path, text: str):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
    try:
        with os.fdopen(fd, 'w') as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _now() -> str:
    epoch = os.environ.get('SOURCE_DATE_EPOCH')
    t = _dt.datetime.fromtimestamp(int(epoch), _dt.timezone.utc) if epoch else \
        _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0)
    return t.isoformat()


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
        f'date {date or _now()}',
        f'load with: --ros-args --params-file {opts.out}',
    ])
    return schema.dump_params(values, schema.NODE_NAME, header=header)


def checkpoint_doc(opts: TuneOptions, state: WOAState, default_cost: float,
                   base_values: dict) -> dict:
    """The checkpoint: options, the base (untuned) parameter set, the WOA state.

    The base set is stored so that a resumed run completes with the parameters it started
    with even if the shipped parameter files changed in between."""
    return {'format': CHECKPOINT_FORMAT, 'version': CHECKPOINT_VERSION, 'written': _now(),
            'options': asdict(opts), 'default_cost': encode(default_cost),
            'base_values': plain(base_values), 'woa': state_to_dict(state)}


def write_checkpoint(path, opts, state, default_cost, base_values):
    _atomic_write(path, json.dumps(checkpoint_doc(opts, state, default_cost, base_values))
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
        state = state_from_dict(doc['woa'])
        known['coordinates'] = state.coordinates  # older checkpoints: what the state searched in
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
    _atomic_write(path, json.dumps(doc, indent=1) + '\n')


# ---------------------------------------------------------------------------------------------
# Progress on stderr

def _hms(s: float) -> str:
    if not math.isfinite(s):
        return '?'
    s = int(round(s))
    if s >= 3600:
        return f'{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}'
    return f'{s // 60}:{s % 60:02d}'


class Progress:
    """Iteration i/N, best cost, evaluations/s, elapsed, ETA: one updating line on a TTY, one
    line every few iterations otherwise."""

    def __init__(self, total: int, population: int, start_t: int, quiet=False, stream=None):
        self.total, self.population, self.start_t = total, population, start_t
        self.quiet = quiet
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, 'isatty', lambda: False)())
        self.every = max(1, total // 20)
        self.t0 = time.perf_counter()
        self._open = False

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def update(self, state: WOAState):
        if self.quiet:
            return
        done = state.t - self.start_t
        el = self.elapsed()
        rate = done * self.population / el if el > 0 else float('nan')
        eta = (state.iterations - state.t) * el / done if done else float('nan')
        line = (f'iteration {state.t}/{state.iterations}  best {state.leader_cost:.6g}  '
                f'{rate:.1f} eval/s  elapsed {_hms(el)}  ETA {_hms(eta)}')
        if self.tty:
            self.stream.write('\r' + line + '\x1b[K')
            self._open = True
            if state.t >= state.iterations:
                self.finish()
        elif state.t % self.every == 0 or state.t >= state.iterations:
            self.stream.write(line + '\n')
        self.stream.flush()

    def finish(self):
        if self._open:
            self.stream.write('\n')
            self.stream.flush()
            self._open = False

    def say(self, msg: str):
        if not self.quiet:
            self.finish()
            self.stream.write(msg + '\n')
            self.stream.flush()


# ---------------------------------------------------------------------------------------------
# The run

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


def check_writable(path) -> str | None:
    """Why ``path`` cannot be written (None if it can): its folder is created if missing and a
    temporary file is made and removed there, so a run never ends on an unwritable output."""
    p = Path(path)
    if p.is_dir():
        return f'{path} is a directory'
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f'.{p.name}.', suffix='.probe', dir=p.parent)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        return f'cannot write {path}: {exc.strerror or exc}'
    return None


def positive_seconds(text: str) -> float:
    """An argparse type: a finite time > 0 in seconds (a timeout: nan, inf or <= 0 would wait
    for ever or not at all)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number of seconds') from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f'{text} s: a timeout must be finite and > 0')
    return v


class OneLineParser(argparse.ArgumentParser):
    """An argument error is one line naming the problem (and exit status 2), not the usage."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f'{self.prog}: error: {message} (see {self.prog} --help)\n')


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(
        prog=PROG, description='WOA-tune a cylarm controller variant offline (paper cost Eq. 28) '
        'and write a ROS parameter file.', epilog='Exit status: 0 done, 2 bad options, '
        '3 push failed; Ctrl-C/SIGTERM: 0 with the best so far written (resume with --resume '
        'CHECKPOINT), also while the push waits.')
    d = TuneOptions()
    ap.add_argument('--variant', choices=TUNABLE, default=None,
                    help=f'control law to tune (default {d.variant}: the t2fsmc law), or a '
                    'surface-only ablation (<fuzzy variant>-surface: Kp, Ki, Kd only)')
    ap.add_argument('--population', type=int, default=None, help=f'whales (default {d.population})')
    ap.add_argument('--iterations', type=int, default=None, help=f'default {d.iterations}')
    ap.add_argument('--seed', type=int, default=None, help=f'default {d.seed}')
    ap.add_argument('--scenarios', default=None,
                    help='comma list of nominal, corners (the 2x2 +-4%% m/J corners), random:N, '
                    'disturbance (default nominal)')
    ap.add_argument('--aggregate', choices=objective_mod.AGGREGATES, default=None,
                    help='over scenarios (default mean)')
    ap.add_argument('--chattering-weight', type=float, default=None,
                    help='weight of the mean effort total variation (default 0: paper cost)')
    ap.add_argument('--duration', type=float, default=None, help='episode length, s (default 20)')
    ap.add_argument('--init', choices=INITS, default=None,
                    help='initial population: defaults (agent 0 = current defaults, the rest '
                    'random; the default) or random')
    ap.add_argument('--coordinates', choices=COORDINATES, default=None,
                    help='WOA search coordinates: centred on the box (default), unit [0, 1] or '
                    'raw')
    ap.add_argument('--out', default=None, help='parameter file (default out/tune_<variant>.yaml)')
    ap.add_argument('--checkpoint', default=None,
                    help='checkpoint file (default beside --out, <stem>.ckpt.json)')
    ap.add_argument('--checkpoint-every', type=int, default=None,
                    help='iterations between checkpoints (default 10)')
    ap.add_argument('--resume', metavar='CHECKPOINT', default=None,
                    help='continue an interrupted run; its options come from the checkpoint')
    ap.add_argument('--push', metavar='NODE', default=None,
                    help='after writing, set the parameters on this live node (e.g. '
                    '/cylarm_controller) with SetParametersAtomically')
    ap.add_argument('--push-timeout', type=positive_seconds, default=5.0, metavar='S',
                    help='seconds to wait for the node and for its answer (default 5; finite, '
                    '> 0)')
    ap.add_argument('--quiet', action='store_true', help='no progress output')
    return ap


def _options(args, ap):
    given = {k: getattr(args, k) for k in TuneOptions.RESULT_FIELDS if getattr(args, k) is not None}
    if 'scenarios' in given:
        try:
            given['scenarios'] = objective_mod.parse_scenarios(given['scenarios'])
        except ValueError as exc:
            ap.error(f'--scenarios: {exc}')
    state = default_cost = base = None
    if args.resume:
        try:
            opts, state, default_cost, base = read_checkpoint(args.resume)
        except OSError as exc:
            ap.error(f'cannot resume from {args.resume}: {exc.strerror or exc}')
        except ValueError as exc:
            ap.error(f'cannot resume from {args.resume}: {exc}')
        for k, v in given.items():
            if v != getattr(opts, k):
                ap.error(f'--{k.replace("_", "-")} {v} conflicts with the checkpoint '
                         f'({getattr(opts, k)}); drop it to resume')
        if args.out:
            opts.out = args.out
        opts.checkpoint = args.checkpoint or args.resume
    else:
        opts = TuneOptions(**given)
        opts.out = args.out or f'out/tune_{opts.variant}.yaml'
        opts.checkpoint = args.checkpoint or default_checkpoint(opts.out)
    if args.checkpoint_every is not None:
        opts.checkpoint_every = args.checkpoint_every
    if opts.population < 1 or opts.iterations < 1:
        ap.error('--population and --iterations must be >= 1')
    if opts.checkpoint_every < 1:
        ap.error('--checkpoint-every must be >= 1')
    dt = Scenario().dt
    if not (math.isfinite(opts.duration) and opts.duration >= dt):
        ap.error(f'--duration must be finite and at least one control period ({dt:g} s), '
                 f'got {opts.duration:g}')
    if not (math.isfinite(opts.chattering_weight) and opts.chattering_weight >= 0):
        ap.error(f'--chattering-weight must be finite and >= 0, got {opts.chattering_weight:g}')
    for what, path in (('--out', opts.out), ('--checkpoint', opts.checkpoint)):
        reason = check_writable(path)
        if reason:
            ap.error(f'{what}: {reason}')
    if args.push is not None:
        from .push import node_name_problem
        reason = node_name_problem(args.push)
        if reason:
            ap.error(f'--push: {reason}')
    return opts, state, default_cost, base


def main(argv=None, hook=None) -> int:
    """CLI entry point. ``hook(state)``, called after every iteration, is for tests (e.g. to
    raise KeyboardInterrupt as a Ctrl-C would).

    Ctrl-C and SIGTERM are noted from the first line to the last (exits.NotedStop) and raise
    KeyboardInterrupt only in the optimisation, which keeps its last complete iteration: the
    option checks, the files and the push are never cut in the middle."""
    with NotedStop() as stop:
        return _main(argv, hook, stop)


def _main(argv, hook, stop: NotedStop) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    opts, state, default_cost, base = _options(args, ap)
    try:
        problem = objective_mod.TuningProblem(
            opts.variant, opts.scenarios, opts.aggregate, opts.chattering_weight, opts.duration,
            opts.seed, base_values=base)
    except ValueError as exc:
        ap.error(str(exc))
    space = problem.space
    base = problem.base_values
    if state is not None and not (np.array_equal(state.lower, space.lower)
                                  and np.array_equal(state.upper, space.upper)):
        ap.error(f'cannot resume from {args.resume}: the search space of {opts.variant} changed '
                 f'since the checkpoint was written')
    start_t = 0 if state is None else state.t
    progress = Progress(opts.iterations, opts.population, start_t, quiet=args.quiet)
    progress.say(f'tuning {problem.describe()}: {space.dim} parameters, population '
                 f'{opts.population}, {opts.iterations} iterations, seed {opts.seed}, '
                 f'{opts.coordinates} coordinates'
                 + (f' (resuming at iteration {start_t})' if start_t else ''))
    latest = [state]  # the last complete iteration boundary, whatever interrupts the run
    costs = [default_cost]

    def callback(s: WOAState):
        latest[0] = s
        progress.update(s)
        if s.t % opts.checkpoint_every == 0 and s.t < s.iterations:
            write_checkpoint(opts.checkpoint, opts, s, costs[0], base)
        if hook is not None:
            hook(s)

    warmup.load(('episode',))   # outside raising(): see warmup.load
    try:
        with stop.raising():
            if costs[0] is None:  # the current defaults' cost, for the header (one episode)
                costs[0] = float(problem(space.encode(base)[None])[0])
            run_woa(problem, opts, state, callback)
    except KeyboardInterrupt as exc:  # WOAInterrupted carries the boundary it stopped at
        if isinstance(exc, WOAInterrupted) and (latest[0] is None or exc.state.t > latest[0].t):
            latest[0] = exc.state
    state, default_cost = latest[0], costs[0]
    if state is None or default_cost is None or state.t == start_t < state.iterations:
        progress.finish()
        print(f'{PROG}: interrupted before the first iteration; nothing written',
              file=sys.stderr)
        return EXIT_INTERRUPTED
    return _finish(opts, args, problem, state, default_cost, progress, stop)


def _finish(opts, args, problem, state, default_cost, progress, stop: NotedStop) -> int:
    progress.finish()
    interrupted = state.t < state.iterations
    space = problem.space
    result = result_from_state(state)
    if state.t > 0:
        values = best_values(space, result.best_x, problem.base_values)
        _atomic_write(opts.out, params_text(values, opts, state, default_cost))
    write_checkpoint(opts.checkpoint, opts, state, default_cost, problem.base_values)
    hist = history_path(opts.out)
    best = None
    if state.t > 0 and not interrupted:
        best = problem.evaluate(result.best_x[None])
    write_history(hist, opts, state, default_cost, problem, best, progress.elapsed())
    if interrupted:
        print(f'{PROG}: interrupted after {state.t}/{state.iterations} iterations, best cost so '
              f'far {state.leader_cost:.6g}; '
              + (f'best-so-far parameters {opts.out}, ' if state.t > 0 else '')
              + f'checkpoint {opts.checkpoint}; resume with: {PROG} --resume '
              f'{shlex.quote(opts.checkpoint)}', file=sys.stderr)
        return EXIT_INTERRUPTED
    if not args.quiet:
        print(f'best cost {state.leader_cost:.6g} (default set {default_cost:.6g}) after '
              f'{state.evaluations} evaluations, {progress.elapsed():.1f} s', file=sys.stderr)
        print(f'wrote {opts.out}, {hist}, {opts.checkpoint}', file=sys.stderr)
    if args.push:
        if stop.requested:
            print(f'{PROG}: stopped before the push to {args.push}; the parameter file is '
                  f'written: {opts.out}', file=sys.stderr)
            return EXIT_INTERRUPTED
        from .push import push_parameters
        ok, reasons = push_parameters(args.push, best_values(space, result.best_x,
                                                             problem.base_values),
                                      timeout=args.push_timeout,
                                      stop=lambda: stop.requested)
        if stop.requested:
            print(f'{PROG}: push to {args.push} interrupted ({"; ".join(reasons)}); the '
                  f'parameter file is written: {opts.out}', file=sys.stderr)
            return EXIT_INTERRUPTED
        if not ok:
            for r in reasons:
                print(f'push failed: {r}', file=sys.stderr)
            print(f'the parameter file was written anyway: {opts.out}', file=sys.stderr)
            return EXIT_PUSH
        if not args.quiet:
            print(f'pushed the parameter set to {args.push}', file=sys.stderr)
    return EXIT_OK


if __name__ == '__main__':
    from cylarm_common.exits import run_main
    run_main(main)
