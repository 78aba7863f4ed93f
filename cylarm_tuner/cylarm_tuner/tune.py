"""tune: WOA-tune a controller variant offline and write a ROS parameter file.

    tune [--variant ot2fsmc] [--population 30] [--iterations 100] [--seed 0]
         [--scenarios nominal[,corners,noise,...,random:N]] [--aggregate mean|max]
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
import math
import shlex
import sys

import numpy as np

from cylarm_common.exits import EXIT_BAD_INPUT, EXIT_OK, EXIT_PUSH_FAILED, NotedStop

from . import entry_points, objective as objective_mod, scenarios as scenarios_mod
from .cli import OneLineParser, positive_seconds
from .episode import Scenario
from .files import atomic_write, check_writable
from .progress import Progress
from .space import TUNABLE
from .tuning import (INITS, PROG, TuneOptions, best_values, default_checkpoint, history_path,
                     params_text, read_checkpoint, run_woa, write_checkpoint, write_history)
from .woa_state import COORDINATES, WOAInterrupted, WOAState, result_from_state

EXIT_BAD_INPUT, EXIT_PUSH = EXIT_BAD_INPUT, EXIT_PUSH_FAILED
EXIT_INTERRUPTED = EXIT_OK  # a stop asked for is a normal end: best so far and checkpoint kept


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(
        prog=PROG, see_help=True,
        description='WOA-tune a cylarm controller variant offline (paper cost Eq. 28) '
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
                    help=f"comma list of {', '.join(scenarios_mod.SCENARIOS)} and random:N "
                    '(msgs_docs/scenarios.md; default nominal)')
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
            given['scenarios'] = scenarios_mod.parse_scenarios(given['scenarios'])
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

    entry_points.load(('episode',))   # outside raising(): see entry_points.load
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
        atomic_write(opts.out, params_text(values, opts, state, default_cost))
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
