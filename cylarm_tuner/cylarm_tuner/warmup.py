"""Compile (or load) every kernel the nodes, tunes, campaigns and reports run, so that they start
on a warm cache.

    python -m cylarm_tuner.warmup [--jobs N] [--steps law,plant,...]

`./cylarm setup` runs it after installing the packages (with --jobs 2). Numba caches one
machine-code version per argument types; the kernels take every array in one layout
(cylarm_common/lanes.py), so one call of each entry point compiles what any later call uses.
The entry points and what calls them:

* law: kernels.law, law_one and law_one_sine and their callees (the controller node,
  laws.update at any batch, fuzzy's gains, laws.switch, laws.equivalent_control);
* reference: kernels.sine_reference (the controller node's reference);
* plant: plant_kernels.advance, delayed and measure (the simulator node, plant.step at any
  batch, plant.measure);
* episode: episode_kernels.episode (run_costs and run_episode: tunes, campaigns, reports).

The general type reduction (fuzzy.km_type_reduction) and dynamics.forward_dynamics serve tests
and benchmarks only: they compile on first use, with one line saying so (cylarm_common/jit.py).

With --jobs 2 the law and the plant compile in two processes at once; the episodes, which
link both, compile after them and load them from the cache.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time

from .entry_points import PHASES, STEPS, warm


def warm_parallel() -> None:
    """PHASES: the first group of each phase here, the others in processes of their own."""
    for phase in PHASES:
        others = [subprocess.Popen([sys.executable, '-m', 'cylarm_tuner.warmup', '--steps',
                                    ','.join(group)]) for group in phase[1:]]
        warm(phase[0])
        for proc in others:
            if proc.wait(timeout=1800) != 0:
                raise SystemExit(f'[cylarm] warm-up step {",".join(proc.args[-1:])} failed')


def main(argv=None):
    ap = argparse.ArgumentParser(prog='python -m cylarm_tuner.warmup', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--jobs', type=int, default=1, choices=(1, 2),
                    help='processes compiling at once (default 1)')
    ap.add_argument('--steps', default=','.join(STEPS),
                    help=f'comma-separated, of {", ".join(STEPS)} (default all; with --jobs 1)')
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.jobs == 2:
        warm_parallel()
    else:
        steps = args.steps.split(',')
        unknown = sorted(set(steps) - set(STEPS))
        if unknown:
            ap.error(f'unknown step {", ".join(unknown)}')
        warm(steps)
    if args.jobs == 2 or args.steps == ','.join(STEPS):
        print(f'[cylarm] compiled kernels ready ({time.perf_counter() - t0:.1f} s)',
              file=sys.stderr)


if __name__ == '__main__':
    main()
