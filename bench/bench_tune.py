"""Speed of the tuner's objective and of a paper-scale tune (30 whales x 100 iterations of 20 s
t2fsmc-law episodes, variant ot2fsmc, nominal scenario).

    ./cylarm bench     (or: python bench/bench_tune.py [--repeats 3] [--no-full])

Prints
* episodes/s of the batched objective (TuningProblem, population 30, cost-only compiled path)
  against a same-run baseline: the NumPy implementation the kernels replaced
  (tests/numpy_oracle) on the same population,
* the wall time of the whole paper-scale tune run as a fresh process through the CLI
  (python -m cylarm_tuner.tune), start-up, imports and kernel cache load included.
Informational: nothing asserts a speed.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from cylarm_tuner.objective import TuningProblem

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'tests'))
import numpy_oracle  # noqa: E402
from numpy_oracle import episode as oracle_episode  # noqa: E402

POPULATION = 30
DURATION = 20.0


def _best(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeats', type=int, default=5)
    ap.add_argument('--no-full', action='store_true', help='skip the 30 x 100 tune')
    args = ap.parse_args(argv)
    print(f'machine: {os.cpu_count()} CPUs; numpy {np.__version__}; python '
          f'{sys.version.split()[0]}; load average {os.getloadavg()[0]:.1f}')

    problem = TuningProblem(duration=DURATION)
    X = np.random.default_rng(0).uniform(problem.space.lower, problem.space.upper,
                                         (POPULATION, problem.space.dim))
    problem(X)  # kernels loaded
    t_obj = _best(lambda: problem(X), args.repeats)
    values = problem.values(X)
    for name in problem.space.param_names:
        v = np.asarray(values[name])
        values[name] = v[:, None] if v.ndim == 1 else v[:, None, :]
    old = numpy_oracle.controller_params(values)
    t_old = _best(lambda: oracle_episode.run_episode(old, problem.scenario), 1)
    print(f'objective, population {POPULATION}, {DURATION:g} s episodes (best of {args.repeats}):'
          f' compiled {1e3 * t_obj:.1f} ms = {POPULATION / t_obj:.0f} episodes/s; NumPy oracle '
          f'{t_old:.3f} s = {POPULATION / t_old:.0f} episodes/s ({t_old / t_obj:.0f}x)')

    if not args.no_full:
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [sys.executable, '-m', 'cylarm_tuner.tune', '--quiet',
                   '--out', os.path.join(tmp, 'tuned.yaml')]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True)
            wall = time.perf_counter() - t0
        print(f'paper-scale tune (30 x 100, ot2fsmc, nominal), fresh process through the CLI: '
              f'{wall:.2f} s wall, start-up included')


if __name__ == '__main__':
    main()
