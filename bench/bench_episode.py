"""A 20 s paper-scenario episode (2000 periods of 10 ms), batch 30 and batch 1, compiled, against
a same-run baseline: the NumPy implementation the kernels replaced (tests/numpy_oracle).
Informational only: nothing asserts a speed.

    ./cylarm bench     (or: python bench/bench_episode.py)

run_episode records the trajectories and computes every metric; run_costs is the tuner's
cost-only path (f and chattering, nothing recorded).
"""
import os
import sys
import time

import numpy as np

from cylarm_controller_node import schema
from cylarm_tuner.episode import Scenario, run_costs, run_episode

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'tests'))
import numpy_oracle  # noqa: E402
from numpy_oracle import episode as oracle_episode  # noqa: E402


def population(variant, n, seed=0):
    """n parameter sets: the defaults with gains scaled by up to +-20 %."""
    rng = np.random.default_rng(seed)
    values = dict(schema.defaults(variant))
    for name in ('gains.kp', 'gains.ki', 'gains.kd'):
        values[name] = np.asarray(values[name]) * rng.uniform(0.8, 1.2, (n, 3))
    return values


def best_of(fn, repeat=5):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(n=30):
    sc = Scenario()
    print(f'load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs (best of 5)')
    for variant in ('smc', 't2fsmc'):
        values = population(variant, n)
        ctrl = schema.controller_params(values)
        single = schema.controller_params(schema.defaults(variant))
        run_costs(ctrl, sc)  # kernels loaded
        full = best_of(lambda: run_episode(ctrl, sc))
        costs = best_of(lambda: run_costs(ctrl, sc))
        one = best_of(lambda: run_costs(single, sc))
        old = best_of(lambda: oracle_episode.run_episode(numpy_oracle.controller_params(values),
                                                         sc), repeat=1)
        print(f'{variant:7s} batch {n}: run_episode {1e3 * full:.1f} ms ({n / full:.0f} '
              f'episodes/s), run_costs {1e3 * costs:.1f} ms ({n / costs:.0f} episodes/s); '
              f'batch 1 run_costs {1e3 * one:.2f} ms; NumPy oracle batch {n} {1e3 * old:.0f} ms '
              f'({n / old:.0f} episodes/s, {old / costs:.0f}x slower)')


if __name__ == '__main__':
    main()
