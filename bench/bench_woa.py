"""Optimiser overhead of cylarm_tuner.woa per iteration (population 30, dim 25, trivial
objective). Run: PYTHONPATH=cylarm_tuner .venv/bin/python bench/bench_woa.py"""
import time

import numpy as np

from cylarm_tuner.woa import woa


def trivial(X):
    return X[:, 0].copy()


def main(population=30, dim=25, iterations=2000, repeats=3):
    lower, upper = -np.ones(dim), np.ones(dim)
    best = np.inf
    for r in range(repeats):
        t0 = time.perf_counter()
        woa(trivial, lower, upper, population, iterations, seed=r)
        best = min(best, time.perf_counter() - t0)
    print(f"woa overhead: population {population}, dim {dim}: "
          f"{1e6 * best / iterations:.1f} us/iteration (best of {repeats} x {iterations} it)")


if __name__ == "__main__":
    main()
