"""A 20 s paper-scenario episode (2000 periods of 10 ms) for a batch of 30 parameter sets, against
30 sequential batch-1 episodes of the same code in the same run. Informational only.

    ./cylarm bench     (or: python bench/bench_episode.py)
"""
import time

import numpy as np

from cylarm_controller_node import schema
from cylarm_tuner.episode import Scenario, run_episode


def population(variant, n, seed=0):
    """n parameter sets: the defaults with gains scaled by up to +-20 %."""
    rng = np.random.default_rng(seed)
    values = dict(schema.defaults(variant))
    for name in ('gains.kp', 'gains.ki', 'gains.kd'):
        values[name] = np.asarray(values[name]) * rng.uniform(0.8, 1.2, (n, 3))
    return values


def best_of(fn, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(n=30):
    sc = Scenario()
    for variant in ('smc', 't2fsmc'):
        values = population(variant, n)
        batched = best_of(lambda: run_episode(schema.controller_params(values), sc))
        singles = [{k: (v[i] if isinstance(v, np.ndarray) and v.ndim == 2 else v)
                    for k, v in values.items()} for i in range(n)]
        serial = best_of(lambda: [run_episode(schema.controller_params(s), sc) for s in singles],
                         repeat=1)
        print(f'{variant:7s} 20 s episode, batch {n}: {batched:.3f} s '
              f'({n * sc.steps / batched / 1e3:.0f} k periods/s); {n} sequential batch-1 '
              f'episodes: {serial:.2f} s; ratio {serial / batched:.1f}x')


if __name__ == '__main__':
    main()
