"""The comparison report as a library: build it from Settings (report_sim) and write it.

`run` is the report of the shipped parameter sets: simulate, summarise, judge, write report.md,
results.json and the figures, print the tables. `build` is what the report executable does once
its options are parsed (a campaign's report through campaign_report, else `run`), with its exit
status and one line on stderr for a stop or a failed write; the campaign executable calls it
for --report. `finished` gives those statuses for any job.
"""
from __future__ import annotations

import shlex
import sys
import time
from importlib import resources
from pathlib import Path

from cylarm_common.exits import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, NotedStop

from . import campaign_report, engine_figures, entry_points
from .jsonio import check_fields, dumps, encode, load
from .report_markdown import nominal_rows, render_markdown, robustness_table, scenario_text
from .report_plots import write_plots
from .report_sim import (DEFAULT_DURATION, DEFAULT_SAMPLES, DISTURBANCE_MAX_AMPLITUDE, PROG,
                         Settings, simulate_cases)
from .report_stats import notes_for, results_document, summarise, verdicts
from .table import metrics_table

#: Where a WOA history is looked for when --history is not given, in order.
#: Where a WOA history is looked for when --history is not given, in order.
HISTORY_NAME = 'ot2fsmc.history.json'


FALLBACK_HISTORY = Path('out/tune_ot2fsmc.history.json')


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


def run(settings: Settings, stop: NotedStop | None = None) -> dict:
    """Simulate, summarise, judge, write every output; returns the results.json document.
    Within ``stop.raising()`` until the files are written: a stop then raises
    KeyboardInterrupt with nothing written, and once they are, they are finished."""
    t0 = time.perf_counter()
    entry_points.load(('law', 'plant', 'episode'))   # outside raising(): see entry_points.load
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


def campaign_settings(campaign_dir, out_dir, samples: int | None = None) -> Settings:
    """The Settings of ``report --campaign CAMPAIGN_DIR --out-dir OUT_DIR [--samples N]``: 200
    held-out plants of campaign_report.HOLDOUT_SEED unless `samples` says otherwise (what the
    campaign executable's --report builds)."""
    argv = ['--campaign', str(campaign_dir), '--out-dir', str(out_dir)]
    if samples is not None:
        argv += ['--samples', str(samples)]
    return Settings(out_dir=Path(out_dir), samples=samples or DEFAULT_SAMPLES, seed=None,
                    duration=DEFAULT_DURATION,
                    command=' '.join([PROG] + [shlex.quote(x) for x in argv]),
                    campaign=Path(campaign_dir))


def finished(job) -> int:
    """job()'s exit status; a stop while it computes (KeyboardInterrupt) is status 0 and a file
    that could not be written status 1, each with one line on stderr."""
    try:
        return job()
    except KeyboardInterrupt:
        print(f'{PROG}: stopped before the report was written', file=sys.stderr)
        return EXIT_OK
    except OSError as exc:  # writing the report failed (the folder was checked before)
        print(f'{PROG}: error: {exc}', file=sys.stderr)
        return EXIT_FAILED


def build(settings: Settings, stop: NotedStop) -> int:
    """The report `settings` describe, written; its exit status (`finished`, and 2 with one line
    for a campaign folder that cannot be reported on)."""
    return finished(lambda: _build(settings, stop))


def _build(settings: Settings, stop: NotedStop) -> int:
    if settings.campaign is not None:
        try:
            campaign_report.run(settings.campaign, settings.out_dir, settings.samples,
                                settings.seed, settings.command, stop)
        except ValueError as exc:
            print(f'{PROG}: error: {exc}', file=sys.stderr)
            return EXIT_BAD_INPUT
        return EXIT_OK
    run(settings, stop)
    return EXIT_OK
