"""Speed of the tuner's objective and of a tune (paper scale: 30 whales x 100 iterations of
20 s episodes, nominal scenario).

Run: PYTHONPATH=cylarm_sim_node:cylarm_controller_node:cylarm_tuner \\
         .venv/bin/python bench/bench_tune.py [--full] [--repeats 3] [--serial 10]

Prints
* episodes/s of the batched objective (one run_episode for the population of 30, best of
  --repeats); parallel runs are the campaign engine's (bench/bench_campaign.py),
* the same code as a serial loop of batch-1 episodes (--serial candidates, in the same run) and
  the ratio batched / serial (goal >= 20x),
* how well this machine runs two CPU-bound processes side by side (a pure-Python loop in one
  process, then in two at once): the ceiling of what two worker processes can gain,
* the wall time of shortened tunes (2 and 2 + --short-iterations iterations, default 5)
  extrapolated to 100 iterations, and with --full the wall time of the whole paper-scale tune through the CLI.
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
import tempfile
import time

import numpy as np

from cylarm_tuner import tune as tune_mod
from cylarm_tuner.objective import TuningProblem

POPULATION = 30
DURATION = 20.0


def _best(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def _spin(n=15_000_000):
    s = 0
    for i in range(n):
        s += i
    return s


def _timed_spin(_):
    t0 = time.perf_counter()
    _spin()
    return time.perf_counter() - t0


def core_check(repeats=3) -> tuple[float, float]:
    """(one process alone, two at once) seconds for the same pure-Python loop, best of repeats."""
    ctx = multiprocessing.get_context('fork')
    one = min(_timed_spin(0) for _ in range(repeats))
    with ctx.Pool(2) as pool:
        two = min(max(pool.map(_timed_spin, [0, 1])) for _ in range(repeats))
    return one, two


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--serial', type=int, default=10, help='batch-1 episodes to time serially')
    ap.add_argument('--short-iterations', type=int, default=5)
    ap.add_argument('--full', action='store_true', help='also run the whole 30 x 100 tune')
    args = ap.parse_args(argv)

    print(f'machine: {os.cpu_count()} CPUs; numpy {np.__version__}; python '
          f'{sys.version.split()[0]}')
    one, two = core_check()
    print(f'core check: a pure-Python loop takes {one:.3f} s alone, {two:.3f} s with two at '
          f'once: parallel speed-up ceiling {2 * one / two:.2f}x of 2')

    p1 = TuningProblem(duration=DURATION)
    X = np.random.default_rng(0).uniform(p1.space.lower, p1.space.upper,
                                         (POPULATION, p1.space.dim))
    p1(X)  # warm-up
    t1 = _best(lambda: p1(X), args.repeats)
    n = max(1, min(args.serial, POPULATION))
    ts = _best(lambda: [p1(X[i:i + 1]) for i in range(n)], 1) / n
    eps1, eps_s = POPULATION / t1, 1.0 / ts
    print(f'batched objective, population {POPULATION}, {DURATION:g} s episodes '
          f'(best of {args.repeats}):')
    print(f'  batched: {t1:.3f} s per population = {eps1:.1f} episodes/s')
    print(f'  serial loop of batch-1 episodes ({n} timed): {ts:.3f} s each = {eps_s:.2f} '
          f'episodes/s')
    print(f'  ratio batched / serial: {eps1 / eps_s:.1f}x; goal >= 20x')

    with tempfile.TemporaryDirectory() as tmp:
        # Two shortened tunes; the difference removes the fixed costs (start-up, the default
        # set's and the best set's evaluations) from the per-iteration figure.
        k1, k2 = 2, 2 + args.short_iterations
        walls = []
        for k in (k1, k2):
            out = os.path.join(tmp, f'short{k}.yaml')
            t0 = time.perf_counter()
            assert tune_mod.main(['--iterations', str(k), '--quiet', '--out', out]) == 0
            walls.append(time.perf_counter() - t0)
        per_it = (walls[1] - walls[0]) / (k2 - k1)
        fixed = walls[0] - k1 * per_it
        print(f'shortened tunes (CLI, population {POPULATION}): {k1} iterations '
              f'{walls[0]:.2f} s, {k2} iterations {walls[1]:.2f} s -> {per_it:.3f} s/iteration '
              f'+ {fixed:.2f} s fixed -> 30 x 100 extrapolated {fixed + 100 * per_it:.0f} s '
              f'(goal <= 60 s)')
        if args.full:
            out = os.path.join(tmp, 'full.yaml')
            t0 = time.perf_counter()
            rc = tune_mod.main(['--quiet', '--out', out])
            tf = time.perf_counter() - t0
            assert rc == 0
            import json
            with open(os.path.join(tmp, 'full.history.json')) as f:
                h = json.load(f)
            print(f'full tune (CLI, 30 x 100): {tf:.1f} s wall; best cost '
                  f"{h['final_cost']:.6g} vs default set {h['default_cost']:.6g}")


if __name__ == '__main__':
    main()
