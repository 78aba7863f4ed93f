"""Compile (or load) every kernel the nodes, tunes, campaigns and reports run, so that they start
on a warm cache.

    python -m cylarm_tuner.warmup [--jobs N] [--steps law,plant,...]

`./cylarm setup` runs it after installing the packages (with --jobs 2). Numba caches one
machine-code version per argument types; the kernels take every array in one layout
(cylarm_common/lanes.py), so one call of each entry point compiles what any later call uses.
The entry points and what calls them:

* law: kernels.law and its callees (the controller node, laws.update at any batch, fuzzy's
  gains, laws.switch, laws.equivalent_control);
* reference: kernels.sine_reference (the controller node's reference);
* plant: plant_kernels.advance (the simulator node, plant.step at any batch);
* episode: episode_kernels.episode (run_costs and run_episode: tunes, campaigns, reports).

The general type reduction (fuzzy.km_type_reduction), dynamics.forward_dynamics and the
threaded episodes (run_costs(threads=True)) serve tests and benchmarks only: they compile on
first use, with one line saying so (cylarm_common/jit.py).

With --jobs 2 the law and the plant compile in two processes at once; the episodes, which
link both, compile after them and load them from the cache.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np


def _law():
    from cylarm_controller_node import laws, schema
    q = np.zeros(3)
    for variant in laws.VARIANTS:
        p = schema.controller_params(schema.defaults(variant))
        laws.Controller(p).step(0.0, q, q, q, q, q)


def _reference():
    from cylarm_controller_node import reference
    reference.paper().at(0.0)


def _plant():
    from cylarm_sim_node import plant
    plant.step(plant.PlantState.initial(), np.zeros(3), 0.01, plant.PlantConfig())


def _episode():
    from cylarm_controller_node import schema
    from .episode import Scenario, run_costs, run_episode
    p = schema.controller_params(schema.defaults('t2fsmc'))
    sc = Scenario(duration=0.02)
    run_episode(p, sc)
    run_costs(p, sc)


STEPS = {'law': _law, 'reference': _reference, 'plant': _plant, 'episode': _episode}
#: --jobs 2: each inner tuple runs in a process of its own, the phases one after the other.
PHASES = ((('law',), ('plant', 'reference')), (('episode',),))


def load(steps=tuple(STEPS)) -> None:
    """Load the kernels of `steps` now (compiling what the cache lacks, with the first-use line):
    for a tool about to enter exits.NotedStop.raising(). Numba takes each loaded or compiled
    module's machine code from LLVM through a ctypes callback, and a signal that arrives while
    LLVM works is handled in that callback: the KeyboardInterrupt raised there is printed
    ('Exception ignored on calling ctypes callback function') and lost, and the run goes on to
    its end. Loaded before, a stop noted meanwhile raises as raising() is entered."""
    for name in steps:
        STEPS[name]()


def warm(steps=tuple(STEPS)) -> dict:
    """Run each step's entry points once on tiny inputs; {step: seconds} (load or compile)."""
    from cylarm_common import jit
    jit.NOTICE.ahead = True
    times = {}
    for name in steps:
        t0 = time.perf_counter()
        STEPS[name]()
        times[name] = time.perf_counter() - t0
    return times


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
        print(f'[cylarm] compiled kernels ready ({time.perf_counter() - t0:.1f} s)', file=sys.stderr)


if __name__ == '__main__':
    main()
