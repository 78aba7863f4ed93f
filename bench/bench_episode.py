"""A 20 s paper-scenario episode (2000 periods of 10 ms), batch 30 and batch 1, compiled, against
same-run baselines: the NumPy implementation the kernels replaced (tests/numpy_oracle) and,
with --baseline DIR, another revision of the code. Informational only: nothing asserts a speed.

    ./cylarm bench     (or: python bench/bench_episode.py [--baseline DIR] [--repeats 3])

run_episode records the trajectories and computes every metric; run_costs is the tuner's
cost-only path (f and chattering, nothing recorded). Each figure is the best of 5 runs in a
process (the least disturbed on a machine shared with other work).

--baseline DIR: a checkout of another revision (for example `git worktree add /tmp/base main`):
each tree is measured in processes of its own, with its packages first on PYTHONPATH, in turn,
--repeats times; the figures are the medians over the processes. The costs the two compute are
compared too (they should be equal).
"""
from __future__ import annotations

import os
import sys
import time

import trees

N = 30


def population(variant, n, seed=0):
    """n parameter sets: the defaults with gains scaled by up to +-20 %."""
    import numpy as np
    from cylarm_controller_node import schema
    rng = np.random.default_rng(seed)
    values = dict(schema.defaults(variant))
    for name in ('gains.kp', 'gains.ki', 'gains.kd'):
        values[name] = np.asarray(values[name]) * rng.uniform(0.8, 1.2, (n, 3))
    return values


def best_of(fn, repeat=5):
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def measure() -> dict:
    """{name: seconds} of the code first on the path, and the costs it computed."""
    from cylarm_controller_node import schema
    from cylarm_tuner.episode import Scenario, run_costs, run_episode
    sc = Scenario()
    out = {}
    for variant in ('smc', 't2fsmc'):
        ctrl = schema.controller_params(population(variant, N))
        single = schema.controller_params(schema.defaults(variant))
        out[f'{variant} costs'] = run_costs(ctrl, sc).cost.tolist()  # kernels loaded
        run_episode(ctrl, sc)
        out[f'{variant} run_costs batch {N}'] = best_of(lambda: run_costs(ctrl, sc))
        out[f'{variant} run_episode batch {N}'] = best_of(lambda: run_episode(ctrl, sc))
        out[f'{variant} run_costs batch 1'] = best_of(lambda: run_costs(single, sc))
    return out


def oracle() -> dict:
    sys.path.insert(0, os.path.join(trees.HERE, 'tests'))
    import numpy_oracle
    from numpy_oracle import episode as oracle_episode
    from cylarm_tuner.episode import Scenario
    return {f'{v} run_episode batch {N}': best_of(lambda: oracle_episode.run_episode(
        numpy_oracle.controller_params(population(v, N)), Scenario()), repeat=1)
        for v in ('smc', 't2fsmc')}


def main():
    args, med, numpy_figures = trees.against_oracle(
        __file__, __doc__, measure, oracle,
        'best of 5 runs per process, median over the processes per tree')
    runs = med.pop('runs')
    for name, seconds in med['this tree'].items():
        n = N if f'batch {N}' in name else 1
        line = f'  {name:26s} {1e3 * seconds:8.2f} ms ({n / seconds:6.0f} episodes/s)'
        if args.baseline:
            before = med['baseline'][name]
            line += (f'   baseline {1e3 * before:8.2f} ms ({n / before:6.0f}/s, '
                     f'{before / seconds:.2f}x)')
        if name in numpy_figures:
            ref = numpy_figures[name]
            line += f'   NumPy oracle {1e3 * ref:.0f} ms ({n / ref:.0f}/s)'
        print(line)
    if args.baseline:
        for variant in ('smc', 't2fsmc'):
            same = all(r[f'{variant} costs'] == runs['baseline'][0][f'{variant} costs']
                       for rs in runs.values() for r in rs)
            print(f'  {variant} costs of both trees {"identical" if same else "DIFFER"}')
    print(f'load average {os.getloadavg()[0]:.1f} at the end')


if __name__ == '__main__':
    main()
