"""campaign: tune every variant on the same terms over many seeds, on a Dask cluster.

    campaign [--variants smc,t1fsmc,t2fsmc,t2fsmc-surface] [--seeds 0-9] [--population 30]
             [--iterations 200] [--duration 20] [--scenarios nominal] [--aggregate mean]
             [--chattering-weight 0] [--coordinates centred] [--out out/campaign]
             [--scheduler tcp://host:8786 | --workers 2] [--report docs/report]
             [--sweep 1e-5,1e-4 --pareto docs/pareto] [--samples N] [--quiet]
    campaign --preset full     # the comparison docs/report and docs/pareto come from
    campaign --preset quick    # its reduced version, about 2 minutes (./cylarm demo --quick)
    (also: ros2 run cylarm_tuner campaign ..., python -m cylarm_tuner.campaign ...)

One tune per (variant, seed) (campaign_run.run_tune), each exactly what ``tune`` would do with
the same options (tuning.run_woa on objective.TuningProblem), all on the same terms: the same
budget (population x iterations), seeds, scenarios, aggregate, chattering weight, episode length
and initialisation rule (agent 0 = the variant's untuned schema defaults, ``schema.defaults(v,
preset=False)``; no variant starts from another's tuned set). A seed fixes both the WOA stream
and the random scenarios, so the variants of one seed are paired. ``<fuzzy>-surface`` is the
ablation that tunes only the sliding-surface gains with the fuzzy sets at their defaults
(space.py).

The tunes are the tasks of the engine (engine.Engine): an embedded local cluster by default,
or the cluster of ``--scheduler``. Results come back to this process, which writes the
campaign folder under --out (campaign_files.py: campaign.json, each tune's parameter file,
history and record, summary.json).

The only time a file holds is the campaign's date: campaign.json's, written once when the
campaign starts (``SOURCE_DATE_EPOCH`` overrides the clock), and the same date in every
parameter file's header, resumed tunes included. No file holds a duration or a host, so a
campaign gives the same bytes wherever it ran, for the same date.
Stopped (Ctrl-C, SIGTERM) it ends with status 0, stopped by a lost cluster with status 1; run
the same command again and it resumes: finished tunes (their records) are kept and only the
others run, to the result of an uninterrupted campaign. A signal is noted, never raised inside
Dask's calls: the campaign stops within 0.1 s while it waits for tunes (while its embedded
cluster starts: once the cluster is up), and the embedded cluster's workers never see a
terminal's Ctrl-C (engine.Engine). Other settings with an existing --out are refused (exit 2),
and so is a campaign file or a record that is not whole (one line naming the file and what it
lacks).

Every wait on another process is bounded: a --scheduler must answer within --connect-timeout
s (default 10), and so must it while the tunes run (asked every 5 s); a cluster without any
worker for 60 s counts as lost, and the embedded cluster's workers must start within 120 s
(exit 1). A tune itself is not bounded.

--report DIR: once every tune is done, build the comparison report from the campaign into DIR
(what ``python -m cylarm_tuner.report --campaign OUT --out-dir DIR`` builds, 200 held-out
plants: report_run.build).

--sweep W1,W2,...: the same campaign again at each of these chattering weights, into
OUT/sweep/w<W> (each a campaign folder of its own, resumed like OUT), on the same engine: the
sweep behind the Pareto fronts. --pareto DIR: once every tune of OUT and the sweep is done, the
floor of f for the campaign's episode length (floor.py, into DIR/floor.json unless it is there)
and the fronts and claims report (pareto_report.py, 50 held-out plants) into DIR. --samples N
sets the held-out plants of both reports.

--preset full|quick sets the options above to the project's comparison (PRESETS); options given
on the command line override a preset's.

Exit status (README, "Exit status"): 0 done or stopped, 1 the cluster went away (run again to
resume), 2 bad options, an unusable folder or scheduler address (one line naming it).
"""
from __future__ import annotations

if __name__ == '__main__':  # an executable: a signal during the imports below exits 0
    from cylarm_common.exits import exit_on_signals
    exit_on_signals('campaign: stopped before it started; nothing written')

import asyncio
import logging
import math
import sys
from concurrent.futures import CancelledError
from dataclasses import replace
from pathlib import Path

from cylarm_common.exits import EXIT_FAILED, EXIT_OK, NotedStop

from . import objective as objective_mod, scenarios as scenarios_mod
from .campaign_files import HOLDOUT_SEED, PROG, CampaignSpec, records
from .campaign_run import run_all
from .cli import OneLineParser, positive_seconds
from .engine import CONNECT_TIMEOUT, ClusterFailed, SchedulerUnreachable, Stopped
from .files import check_writable
from .metrics import DEFAULT_SETTLE_TIME
from .space import TUNABLE
from .woa_state import COORDINATES

DEFAULT_OUT = 'out/campaign'
EXIT_LOST = EXIT_FAILED  # the cluster went away or did not start (finished tunes are kept)
#: The project's comparison (README, docs/report, docs/pareto) and its reduced version: every
#: variant on the same terms, the paper's cost (weight 0) and a sweep of chattering weights.
PRESETS = {
    'full': {'seeds': '0-9', 'population': 30, 'iterations': 200, 'duration': 20.0,
             'sweep': '3e-6,1e-5,3e-5,1e-4,3e-4,1e-3', 'out': DEFAULT_OUT,
             'report': 'docs/report', 'pareto': 'docs/pareto'},
    'quick': {'seeds': '0-4', 'population': 8, 'iterations': 10, 'duration': 8.0,
              'sweep': '1e-4,1e-3', 'out': 'out/quick', 'report': '{out}/report',
              'pareto': '{out}/pareto', 'samples': 20},
}


def parse_seeds(text: str) -> tuple:
    """'0-9', '0,3,5', '2' or '0-2,7' -> sorted distinct seeds (>= 0)."""
    seeds = set()
    for part in text.split(','):
        a, sep, b = part.strip().partition('-')
        try:
            lo, hi = int(a), int(b if sep else a)
        except ValueError:
            raise ValueError(f'{part!r} is not a seed or a range a-b') from None
        if lo < 0 or hi < lo:
            raise ValueError(f'{part!r}: seeds are >= 0 and ranges ascending')
        seeds.update(range(lo, hi + 1))
    return tuple(sorted(seeds))


def build_parser() -> OneLineParser:
    d = CampaignSpec()
    ap = OneLineParser(prog=PROG, see_help=True,
                       description='Tune controller variants over many seeds on the same terms, '
                       'as tasks on a Dask cluster (embedded by default).',
                       epilog='Exit status: 0 done or stopped by Ctrl-C/SIGTERM (run again to '
                       'resume), 1 the cluster went away or a result could not be written (run '
                       'again to resume), 2 bad options, an unusable --out folder or --scheduler.')
    ap.add_argument('--variants', default=','.join(d.variants),
                    help=f"comma list of {', '.join(TUNABLE)} (default {','.join(d.variants)})")
    ap.add_argument('--seeds', default='0-9', help='seeds: 0-9, 0,3,5 ... (default 0-9)')
    ap.add_argument('--population', type=int, default=d.population)
    ap.add_argument('--iterations', type=int, default=d.iterations)
    ap.add_argument('--duration', type=float, default=d.duration, help='episode length, s')
    ap.add_argument('--scenarios', default='nominal', help='as tune --scenarios')
    ap.add_argument('--aggregate', choices=objective_mod.AGGREGATES, default=d.aggregate)
    ap.add_argument('--chattering-weight', type=float, default=d.chattering_weight)
    ap.add_argument('--coordinates', choices=COORDINATES, default=d.coordinates)
    ap.add_argument('--out', default=DEFAULT_OUT, help=f'campaign folder (default {DEFAULT_OUT})')
    ap.add_argument('--scheduler', default=None, metavar='ADDRESS',
                    help='a running Dask scheduler, e.g. tcp://host:8786 (default: an embedded '
                    'local cluster, closed at the end)')
    ap.add_argument('--connect-timeout', type=positive_seconds, default=CONNECT_TIMEOUT,
                    metavar='S', help='seconds the --scheduler has to answer, at the start and '
                    f'while the tunes run (default {CONNECT_TIMEOUT:g}); a cluster without any '
                    'worker for 60 s counts as lost')
    ap.add_argument('--workers', type=int, default=None,
                    help='worker processes of the embedded cluster (default min(2, CPUs))')
    ap.add_argument('--report', default=None, metavar='DIR',
                    help='when the campaign is complete, build its comparison report into DIR')
    ap.add_argument('--sweep', default=None, metavar='W1,W2',
                    help='also run the campaign at each of these chattering weights, into '
                    'OUT/sweep/w<W> (the sweep behind --pareto)')
    ap.add_argument('--pareto', default=None, metavar='DIR',
                    help='when OUT and its --sweep are complete, write the floor of f, the '
                    'Pareto fronts and the claims report into DIR')
    ap.add_argument('--samples', type=int, default=None, metavar='N',
                    help='held-out plants of --report (default 200) and --pareto (default 50)')
    ap.add_argument('--preset', choices=sorted(PRESETS), default=None,
                    help="the project's comparison: " + '; '.join(
                        f"{k}: {', '.join(f'--{o} {v}' for o, v in p.items())}"
                        for k, p in PRESETS.items()) + ' (options given override it)')
    ap.add_argument('--quiet', action='store_true', help='no progress output')
    return ap


def parse_args(argv):
    """The options, with a --preset's values where the command line gives none."""
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.preset:
        ap = build_parser()
        ap.set_defaults(**{k.replace('-', '_'): v for k, v in PRESETS[args.preset].items()})
        args = ap.parse_args(argv)
        for name in ('report', 'pareto'):   # a preset's reports go beside its --out
            if isinstance(getattr(args, name), str):
                setattr(args, name, getattr(args, name).replace('{out}', args.out))
    return ap, args


def parse_weights(text: str, base: float) -> tuple:
    """'1e-5,1e-4' -> distinct finite weights >= 0, none equal to the campaign's own."""
    try:
        ws = tuple(float(w) + 0.0 for w in text.split(','))   # + 0.0: -0 is 0
    except ValueError:
        raise ValueError(f'--sweep: {text!r} is not a comma list of numbers') from None
    bad = [w for w in ws if not (math.isfinite(w) and w >= 0)]
    if bad or len(set(ws)) != len(ws) or base in ws:
        raise ValueError(f'--sweep: {text!r}: weights must be finite, >= 0, distinct and not '
                         f'the campaign\'s own --chattering-weight {base:g}')
    return ws


def sweep_jobs(spec: CampaignSpec, out: str, weights) -> list:
    """[(spec, folder)] of the campaign and its sweep: OUT first, then OUT/sweep/w<W>."""
    # repr: the shortest text that reads back as the same weight, so two weights never share
    # a folder (1e-05 and 1.000001e-05 would under :g)
    return [(spec, out)] + [(replace(spec, chattering_weight=w), str(Path(out) / 'sweep' /
                                                                    f'w{w!r}')) for w in weights]


def spec_from_args(args, ap) -> CampaignSpec:
    variants = tuple(v.strip() for v in args.variants.split(',') if v.strip())
    bad = [v for v in variants if v not in TUNABLE]
    if bad or not variants or len(set(variants)) != len(variants):
        ap.error(f"--variants: {', '.join(bad) or 'empty or repeated'}; expected a comma list "
                 f"of {', '.join(TUNABLE)}")
    try:
        seeds = parse_seeds(args.seeds)
        scenarios = tuple(scenarios_mod.parse_scenarios(args.scenarios))
    except ValueError as exc:
        ap.error(str(exc))
    spec = CampaignSpec(variants=variants, seeds=seeds, population=args.population,
                        iterations=args.iterations, duration=args.duration, scenarios=scenarios,
                        aggregate=args.aggregate, chattering_weight=args.chattering_weight,
                        coordinates=args.coordinates)
    if spec.population < 1 or spec.iterations < 1:
        ap.error('--population and --iterations must be >= 1')
    try:  # the objective's own checks (duration, weight), once, before any task
        objective_mod.TuningProblem(variants[0], scenarios, spec.aggregate,
                                    spec.chattering_weight, spec.duration, seeds[0])
    except ValueError as exc:
        ap.error(str(exc))
    if args.workers is not None and args.workers < 1:
        ap.error('--workers must be >= 1')
    return spec



def _stopped(jobs, why: str):
    n = sum(len(records(out, spec)) for spec, out in jobs)
    total = sum(len(spec.variants) * len(spec.seeds) for spec, _out in jobs)
    where = jobs[0][1] + (' and its sweep' if len(jobs) > 1 else '')
    tail = (f'all {total} tunes done in {where}' if n == total else
            f'{n} of {total} tunes done and kept in {where}; run the same command again to '
            'resume')
    print(f'{why}: {tail}', file=sys.stderr, flush=True)


def main(argv=None) -> int:
    """The campaign CLI; Ctrl-C and SIGTERM are noted (exits.NotedStop) from its first line to
    its last, so that they never raise inside Dask's calls."""
    with NotedStop() as stop:
        return _main(argv, stop)


def _main(argv, stop: NotedStop) -> int:
    ap, args = parse_args(argv)
    spec = spec_from_args(args, ap)
    try:
        weights = parse_weights(args.sweep, spec.chattering_weight) if args.sweep else ()
    except ValueError as exc:
        ap.error(str(exc))
    if args.pareto and not weights:
        ap.error('--pareto needs --sweep: a front needs the campaign at two weights at least')
    if args.pareto and spec.duration <= DEFAULT_SETTLE_TIME:
        ap.error(f'--pareto: the {spec.duration:g} s episodes end before the steady state '
                 f'starts (t >= {DEFAULT_SETTLE_TIME:g} s)')
    if args.pareto:
        from .episode import Scenario
        from .floor import duration_problem
        problem = duration_problem(spec.duration, Scenario().dt)
        if problem:
            ap.error(f'--pareto: the floor of f: {problem}')
    if (args.report or args.pareto) and HOLDOUT_SEED in spec.seeds:
        ap.error(f'--seeds: {HOLDOUT_SEED} is the seed of the reports\' held-out plants; '
                 'a tuning seed must differ from it')
    if args.samples is not None and args.samples < 1:
        ap.error('--samples must be >= 1')
    for option, path in (('--out', Path(args.out) / 'campaign.json'),
                         ('--report', args.report and Path(args.report) / 'report.md'),
                         ('--pareto', args.pareto and Path(args.pareto) / 'pareto.md')):
        reason = path and check_writable(path)
        if reason:
            ap.error(f'{option}: {reason}')
    jobs = sweep_jobs(spec, args.out, weights)
    # Dask's client logs its reconnection attempts with tracebacks; this CLI says in one line
    # what happened instead (a lost cluster, a stop).
    import distributed.client  # noqa: F401  (its loggers exist from here on)
    from distributed.comm.core import CommClosedError
    for name in [n for n in logging.root.manager.loggerDict if n.startswith('distributed')]:
        logging.getLogger(name).setLevel(logging.CRITICAL)
    try:
        finals = run_all(jobs, args.scheduler, args.workers, args.quiet,
                         stop=lambda: stop.requested, connect_timeout=args.connect_timeout)
    except SchedulerUnreachable as exc:
        ap.error(f'--scheduler {args.scheduler}: {exc}')
    except (Stopped, KeyboardInterrupt):
        _stopped(jobs, 'stopped')
        return EXIT_OK
    except ClusterFailed as exc:
        _stopped(jobs, str(exc))
        return EXIT_LOST
    except (CancelledError, asyncio.CancelledError, CommClosedError) as exc:  # cluster lost
        _stopped(jobs, f'the cluster went away ({type(exc).__name__})')
        return EXIT_LOST
    except ValueError as exc:  # an unusable campaign folder
        ap.error(str(exc))
    except (OSError, TimeoutError) as exc:  # writing a result, or the cluster, failed mid-run
        _stopped(jobs, f'{PROG}: {exc}')
        return EXIT_FAILED
    if not all(f['complete'] for f in finals):
        return EXIT_OK
    return _reports(args, spec, jobs, stop)


def _reports(args, spec, jobs, stop: NotedStop) -> int:
    """--report, then --pareto (the floor, the fronts): each only if nothing stopped before it.
    The report's modules (matplotlib, CasADi among them) are no concern of the tunes."""
    for option, folder in (('report', args.report), ('pareto', args.pareto)):
        if not folder:
            continue
        if stop.requested:
            _stopped(jobs, f'stopped before the {option} ({folder})')
            return EXIT_OK
        if option == 'report':
            from . import report_run
            rc = report_run.build(report_run.campaign_settings(args.out, folder, args.samples),
                                  stop)
        else:
            rc = _pareto(args, spec, jobs, stop)
        if rc != EXIT_OK or stop.requested:   # a stop in it: its own line said so
            return rc
    return EXIT_OK


def _pareto(args, spec, jobs, stop: NotedStop) -> int:
    from . import floor, pareto_report
    floor_file = Path(args.pareto) / 'floor.json'
    if not _floor_matches(floor_file, spec.duration):
        rc = floor.main(['--out', str(floor_file), '--duration', f'{spec.duration!r}']
                        + (['--quiet'] if args.quiet else []), stop)
        if rc != EXIT_OK or stop.requested:   # failed, or stopped: its own line said so
            return rc
    argv = ['--campaigns', *[out for _spec, out in jobs], '--out-dir', args.pareto,
            '--floor', str(floor_file)]
    if args.samples is not None:
        argv += ['--samples', str(args.samples)]
    if args.quiet:
        argv.append('--quiet')
    return pareto_report.main(argv, stop)


def _floor_matches(path: Path, duration: float) -> bool:
    """A floor file of an earlier run for episodes of this length (a resumed campaign)."""
    from . import floor
    try:
        return abs(floor.scenario_of(floor.load(path)).duration - duration) < 1e-9
    except (OSError, ValueError, KeyError):
        return False


if __name__ == '__main__':
    from cylarm_common.exits import run_main
    run_main(main)
