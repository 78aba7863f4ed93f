"""A campaign as a library: one tune per (variant, seed) as a task of the engine (run_tune, on a
worker: it returns the files' texts and writes nothing), its files written here as results
come back (write_tune, the record last), progress lines, `Campaign`, a campaign folder
(campaign_files) whose tunes left run on any engine, and `run` (`run_all` for a sweep of
several), which runs or resumes one on a Dask engine with progress and returns the summary:

    Campaign(CampaignSpec(variants=('smc', 't2fsmc'), seeds=(0, 1)), 'out/c').run(Engine())

The campaign executable (campaign.py) parses its options and calls `run`.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict
from pathlib import Path

from . import objective as objective_mod
from .campaign_files import (RECORD_FORMAT, CampaignSpec, check_folder, open_folder,
                             record_path, records, summary)
from .engine import CONNECT_TIMEOUT, Engine, Stopped
from .files import atomic_write
from .jsonio import encode
from .progress import hms
from .tuning import (TuneOptions, best_values, history_doc, history_path, params_text,
                     run_woa)
from .woa_state import result_from_state


# ---------------------------------------------------------------------------------------------
# One tune: the task (runs on a worker; returns texts, writes nothing)

def run_tune(opts: dict, date: str) -> dict:
    """The tune of ``opts`` (TuneOptions fields): {'params', 'history', 'record'} file texts,
    and 'elapsed' (s, for progress only: never written into a file)."""
    t0 = time.perf_counter()
    o = TuneOptions(**opts)
    problem = objective_mod.TuningProblem(o.variant, o.scenarios, o.aggregate,
                                          o.chattering_weight, o.duration, o.seed)
    space = problem.space
    default_cost = float(problem(space.encode(problem.base_values)[None])[0])
    state = run_woa(problem, o)
    best_x = result_from_state(state).best_x
    values = best_values(space, best_x, problem.base_values)
    best = problem.evaluate(best_x[None])
    hist = history_doc(o, state, default_cost, problem, best)
    record = {
        'format': RECORD_FORMAT, 'version': 1, 'variant': o.variant, 'law': space.variant,
        'seed': o.seed, 'options': asdict(o), 'tuned': list(space.param_names),
        'best_cost': encode(state.leader_cost), 'default_cost': encode(default_cost),
        'best_x': encode(best_x), 'best_values': values,
        'scenario_labels': problem.labels,
        'best_scenario_cost': hist['best_scenario_cost'],
        'best_chattering': hist['best_chattering'],
        'convergence': hist['best_cost'], 'evaluations': int(state.evaluations),
        'files': {'params': o.out, 'history': history_path(o.out)},
    }
    return {'params': params_text(values, o, state, default_cost, date=date),
            'history': json.dumps(hist, indent=1) + '\n',
            'record': json.dumps(record, indent=1) + '\n',
            'elapsed': time.perf_counter() - t0}


def write_tune(opts: TuneOptions, texts: dict):
    """The tune's files; the record last, so that a record means a complete tune."""
    atomic_write(opts.out, texts['params'])
    atomic_write(history_path(opts.out), texts['history'])
    atomic_write(record_path(opts.out), texts['record'])


# ---------------------------------------------------------------------------------------------
# Progress

class CampaignProgress:
    """One line per finished tune: done / running / left, best cost per variant, ETA."""

    def __init__(self, spec: CampaignSpec, done: dict, quiet=False, stream=None):
        self.spec, self.done, self.quiet = spec, done, quiet
        self.stream = sys.stderr if stream is None else stream
        self.total = len(spec.variants) * len(spec.seeds)
        self.at_start = len(done)
        self.t0 = time.perf_counter()

    def line(self, running: int) -> str:
        n = len(self.done)
        el = time.perf_counter() - self.t0
        new = n - self.at_start
        eta = (self.total - n) * el / new if new else float('nan')
        best = summary(self.spec, self.done)['variants']
        bests = ', '.join(f"{v} {b['best_cost']:.6g}" if b['best_cost'] is not None
                          else f'{v} -' for v, b in best.items())
        return (f'campaign: {n}/{self.total} done, {running} running, '
                f'{self.total - n - running} left; best {bests}; elapsed {hms(el)} '
                f'ETA {hms(eta)}')

    def say(self, msg: str):
        if not self.quiet:
            self.stream.write(msg + '\n')
            self.stream.flush()


# ---------------------------------------------------------------------------------------------
# The campaign

class Campaign:
    """A campaign as a library: its folder `out`, opened (or resumed) for `spec` with the tunes
    already done, and `run(engine)` for the rest on an engine.Engine. Options and progress stay
    outside (`run` below, campaign.py); `on_tune(key)` hears of each tune written."""

    def __init__(self, spec: CampaignSpec, out):
        self.spec, self.out = spec, str(out)
        self.date = open_folder(self.out, spec)
        self.done = records(self.out, spec)   # (variant, seed) -> record
        self._write_summary()

    @property
    def todo(self) -> dict:
        """'variant-seedS' -> (variant, seed) of every tune not done yet."""
        return {f'{v}-seed{s}': (v, s) for s in self.spec.seeds for v in self.spec.variants
                if (v, s) not in self.done}

    def summary(self) -> dict:
        return summary(self.spec, self.done)

    def _write_summary(self):
        atomic_write(Path(self.out) / 'summary.json', json.dumps(self.summary(), indent=1) + '\n')

    def run(self, engine, stop=lambda: False, task=run_tune, on_tune=lambda key: None) -> dict:
        """Every tune left, as tasks of `engine` (its map(task, tasks, stop)); each one's files
        and the summary are written as it finishes. Returns the summary."""
        todo = self.todo
        tasks = {k: (asdict(self.spec.tune_options(self.out, v, s)), self.date)
                 for k, (v, s) in todo.items()}
        for key, texts in engine.map(task, tasks, stop):
            v, s = todo[key]
            write_tune(self.spec.tune_options(self.out, v, s), texts)
            self.done[v, s] = json.loads(texts['record'])
            self._write_summary()
            on_tune(key)
        return self.summary()


def run(spec: CampaignSpec, out: str, scheduler=None, workers=None, quiet=False,
        task=run_tune, stop=lambda: False, connect_timeout: float = CONNECT_TIMEOUT) -> dict:
    """Run (or resume) the campaign into ``out`` on a Dask engine, with progress; returns the
    summary. ``stop()`` true (looked at while tunes run) raises engine.Stopped, and so does a
    KeyboardInterrupt: either way every finished tune is on disk."""
    return run_all([(spec, out)], scheduler, workers, quiet, task, stop, connect_timeout)[0]


def run_all(jobs, scheduler=None, workers=None, quiet=False, task=run_tune,
            stop=lambda: False, connect_timeout: float = CONNECT_TIMEOUT) -> list[dict]:
    """`run` for several campaigns [(spec, out), ...] (a sweep), one after the other on one
    engine; every folder is opened (and checked) before any tune runs. Their summaries."""
    # Every folder checked first; a new one is written only once the engine is up, so that a
    # campaign refused by its scheduler (or stopped while it connects) leaves nothing behind.
    new = [check_folder(out, spec) is None for spec, out in jobs]
    campaigns = [None if fresh else Campaign(spec, out) for fresh, (spec, out) in zip(new, jobs)]
    if any(new) or any(c.todo for c in campaigns if c is not None):
        if stop():
            raise Stopped
        with Engine(scheduler, workers, connect_timeout, stop=stop) as engine:
            campaigns = [c or Campaign(spec, out) for c, (spec, out) in zip(campaigns, jobs)]
            for c in campaigns:
                if c.todo:
                    _run_one(c, engine, quiet, task, stop)
    finals = [c.summary() for c in campaigns]
    for c, final in zip(campaigns, finals):
        CampaignProgress(c.spec, c.done, quiet).say(
            f'campaign {c.out}: complete' if final['complete'] else f'campaign {c.out}: '
            'incomplete')
    return finals


def _run_one(campaign: Campaign, engine, quiet, task, stop):
    progress = CampaignProgress(campaign.spec, campaign.done, quiet)
    todo = campaign.todo
    progress.say(f'campaign {campaign.out}: {len(campaign.done)} of {progress.total} tunes done, '
                 f'{len(todo)} to run on the {engine.where}')

    def finished(_key):
        left = sum(1 for vs in todo.values() if vs not in campaign.done)
        progress.say(progress.line(min(engine.running(), left)))
    campaign.run(engine, stop, task, finished)
