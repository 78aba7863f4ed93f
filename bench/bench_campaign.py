"""Wall time of a tuning campaign, embedded, and its throughput on a local cluster of separate
processes against the embedded default, in the same run.

Run: PYTHONPATH=cylarm_sim_node:cylarm_controller_node:cylarm_tuner \\
         .venv/bin/python bench/bench_campaign.py [--full] [--seeds 0-2] [--population 10]
                                                  [--iterations 10] [--duration 20]

The campaign is the comparison's (smc, t1fsmc, t2fsmc and the surface-only ablation
t2fsmc-surface: 4 tunes per seed, nominal scenario). Default: a reduced size that runs in a few
minutes; --full: 10 seeds x 30 whales x 200 iterations of 20 s episodes (the README's figure).

Prints
* the embedded campaign's wall time (``campaign.run`` with no address: LocalCluster start-up,
  the tunes, shut-down), its tunes/s and episodes/s;
* the same campaign on a cluster of a ``dask scheduler`` and 2 ``dask worker`` processes
  (started before the clock runs), and that its files equal the embedded ones byte for byte;
* the same-run baseline: one tune per variant in this process, serially; from it the ideal
  wall of the campaign on 2 workers (the sum of the tunes' in-process times / 2) and the engine
  overhead per task: (wall - ideal) x 2 / tasks.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

from cylarm_tuner import campaign

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'tests'))
from dask_processes import SeparateProcesses  # noqa: E402

VARIANTS = ('smc', 't1fsmc', 't2fsmc', 't2fsmc-surface')
WORKERS = 2


def _files(root: Path) -> dict:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob('*'))
            if p.is_file()}


def _timed_run(spec, folder: Path, scheduler=None) -> float:
    """The campaign into folder/camp, run from folder (the files name the relative path)."""
    folder.mkdir()
    here = os.getcwd()
    os.chdir(folder)
    try:
        t0 = time.perf_counter()
        campaign.run(spec, 'camp', scheduler=scheduler, workers=WORKERS, quiet=True)
        return time.perf_counter() - t0
    finally:
        os.chdir(here)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--full', action='store_true', help='10 seeds x 30 x 200 (about an hour '
                    'before the compiled core, minutes after)')
    ap.add_argument('--seeds', default='0-2')
    ap.add_argument('--population', type=int, default=10)
    ap.add_argument('--iterations', type=int, default=10)
    ap.add_argument('--duration', type=float, default=20.0)
    a = ap.parse_args(argv)
    if a.full:
        a.seeds, a.population, a.iterations = '0-9', 30, 200
    spec = campaign.CampaignSpec(variants=VARIANTS, seeds=campaign.parse_seeds(a.seeds),
                                 population=a.population, iterations=a.iterations,
                                 duration=a.duration)
    tasks = len(spec.variants) * len(spec.seeds)
    episodes = tasks * (spec.population * spec.iterations + 2)  # + the default and best sets
    print(f'machine: {os.cpu_count()} CPUs; python {sys.version.split()[0]}')
    print(f'campaign: {len(spec.variants)} variants x {len(spec.seeds)} seeds = {tasks} tunes '
          f'of {spec.population} x {spec.iterations}, {spec.duration:g} s episodes, nominal '
          f'({episodes} episodes)')

    # same-run baseline: one tune per variant, in this process
    per_variant = {}
    for v in spec.variants:
        o = spec.tune_options('unused', v, spec.seeds[0])
        t0 = time.perf_counter()
        campaign.run_tune(asdict(o), 'bench')
        per_variant[v] = time.perf_counter() - t0
    ideal = len(spec.seeds) * sum(per_variant.values()) / WORKERS
    print('in-process tune (seed %d): ' % spec.seeds[0]
          + ', '.join(f'{v} {t:.2f} s' for v, t in per_variant.items())
          + f' -> ideal campaign wall on {WORKERS} workers {ideal:.1f} s')

    os.environ['SOURCE_DATE_EPOCH'] = '1700000000'  # the same date in both campaigns' files
    with tempfile.TemporaryDirectory() as tmp:
        out_e, out_c = Path(tmp) / 'embedded', Path(tmp) / 'cluster'
        wall_e = _timed_run(spec, out_e)
        print(f'embedded (LocalCluster, {WORKERS} worker processes, start-up included): '
              f'{wall_e:.1f} s wall = {tasks / wall_e:.3f} tunes/s, {episodes / wall_e:.0f} '
              f'episodes/s; overhead per task {(wall_e - ideal) * WORKERS / tasks:+.2f} s')
        with SeparateProcesses(WORKERS) as address:
            wall_c = _timed_run(spec, out_c, scheduler=address)
        print(f'cluster (dask scheduler + {WORKERS} dask worker processes, started before the '
              f'clock): {wall_c:.1f} s wall = {tasks / wall_c:.3f} tunes/s, '
              f'{episodes / wall_c:.0f} episodes/s; overhead per task '
              f'{(wall_c - ideal) * WORKERS / tasks:+.2f} s; cluster/embedded throughput '
              f'{wall_e / wall_c:.2f}x')
        same = _files(out_e / 'camp') == _files(out_c / 'camp')
        print(f'files identical (embedded vs cluster): {same}')
        if not same:
            raise SystemExit(1)


if __name__ == '__main__':
    main()
