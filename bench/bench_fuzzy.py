"""Timing of the compiled IT2 fuzzy gain (paper Eq. 15-19) against two same-run baselines.

Prints the median time per call of it2_gain (one parameter set, 3 joints), of t1_gain, of
it2_gain for a batch of 30 parameter sets, and of km_type_reduction on one 25-rule system and on
a batch of 1000, next to the NumPy implementation the kernels replaced (tests/numpy_oracle) and
a straightforward Python implementation (loops over rules, iterative Karnik-Mendel) on the same
inputs. Informational only: nothing here asserts a speed.

    ./cylarm bench     (or: python bench/bench_fuzzy.py)
"""
import argparse
import math
import statistics
import timeit

import os
import sys

import numpy as np

from cylarm_controller_node import fuzzy as F
from cylarm_controller_node import schema

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'tests'))
from numpy_oracle import fuzzy as O  # noqa: E402


def loop_km(y_left, y_right, f_lower, f_upper):
    """Iterative Karnik-Mendel, one rule at a time (the baseline; |y' - y''| stopping rule)."""
    n = len(y_left)

    def endpoint(y, upper_first):
        order = sorted(range(n), key=lambda i: y[i])
        ys = [y[i] for i in order]
        lo = [f_lower[i] for i in order]
        up = [f_upper[i] for i in order]
        w = [(a + b) / 2 for a, b in zip(lo, up)]
        y1 = sum(wi * v for wi, v in zip(w, ys)) / sum(w)
        for _ in range(n + 5):
            k = sum(1 for v in ys if v <= y1)
            first, rest = (up, lo) if upper_first else (lo, up)
            w = [first[i] if i < k else rest[i] for i in range(n)]
            y2 = sum(wi * v for wi, v in zip(w, ys)) / sum(w)
            if abs(y1 - y2) <= 1e-15:
                return y2
            y1 = y2
        return y1

    return endpoint(y_left, True), endpoint(y_right, False)


def loop_it2_gain(p, e, e_dot):
    """Per-rule Python IT2 gain for one parameter set (Eq. 15-19), the baseline for it2_gain."""
    out = []
    for j in range(3):
        x = max(-1.0, min(1.0, e[j] / p['e_scale'][j]))
        xd = max(-1.0, min(1.0, e_dot[j] / p['de_scale'][j]))
        ce = (-1.0, -p['e_c'], 0.0, p['e_c'], 1.0)
        cd = (-1.0, -p['de_c'], 0.0, p['de_c'], 1.0)
        yl, yr, fl, fu = [], [], [], []
        for row in range(5):
            for col in range(5):
                o = F.RULE_TABLE[row][col]
                de2, dd2 = (x - ce[col]) ** 2, (xd - cd[row]) ** 2
                fl.append(math.exp(-de2 / (2 * p['e_sigma_lower'] ** 2)
                                   - dd2 / (2 * p['de_sigma_lower'] ** 2)))
                fu.append(math.exp(-de2 / (2 * p['e_sigma_upper'] ** 2)
                                   - dd2 / (2 * p['de_sigma_upper'] ** 2)))
                yl.append(p['kr_lower'][o])
                yr.append(p['kr_upper'][o])
        y_l, y_r = loop_km(yl, yr, fl, fu)
        out.append(p['kr_scale'][j] * (y_l + y_r) / 2)
    return out


def median_us(fn, number, repeat):
    times = timeit.repeat(fn, number=number, repeat=repeat)
    return statistics.median(times) / number * 1e6


def row(label, t_fast, t_oracle, t_loop=None):
    loop = f'   loop {t_loop:8.1f} us ({t_loop / t_fast:5.0f}x)' if t_loop else ''
    print(f'{label:48s} {t_fast:8.2f} us   NumPy oracle {t_oracle:7.1f} us '
          f'({t_oracle / t_fast:4.0f}x){loop}')


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeat', type=int, default=15, help='timing repeats (median is reported)')
    args, _ = ap.parse_known_args()   # ./cylarm bench passes its arguments to every bench
    rng = np.random.default_rng(0)

    params = schema.fuzzy_params(schema.defaults('t2fsmc'))  # the shipped default sets
    fields = {k: getattr(params, k) for k in params.__dataclass_fields__}
    plain = {k: v.tolist() if v.ndim else float(v) for k, v in fields.items()}
    prep = F.prepare(params)
    old = O.prepare(params)
    e, e_dot = np.array([0.05, -0.12, 0.3]), np.array([0.4, 0.1, -0.7])
    e_list, e_dot_list = e.tolist(), e_dot.tolist()
    diff = np.max(np.abs(F.it2_gain(prep, e, e_dot) - loop_it2_gain(plain, e_list, e_dot_list)))

    t_it2 = median_us(lambda: F.it2_gain(prep, e, e_dot), 2000, args.repeat)
    t_it2_loop = median_us(lambda: loop_it2_gain(plain, e_list, e_dot_list), 100, args.repeat)
    t_t1 = median_us(lambda: F.t1_gain(prep, e, e_dot), 2000, args.repeat)
    o_it2 = median_us(lambda: O.it2_gain(old, e, e_dot), 500, args.repeat)
    o_t1 = median_us(lambda: O.t1_gain(old, e, e_dot), 500, args.repeat)

    batch = F.FuzzyParams(**{k: np.broadcast_to(v, (30,) + v.shape) for k, v in fields.items()})
    prep30 = F.prepare(batch)
    e30, e_dot30 = rng.normal(0, 0.1, (30, 3)), rng.normal(0, 0.5, (30, 3))
    t_it2_30 = median_us(lambda: F.it2_gain(prep30, e30, e_dot30), 1000, args.repeat)
    old30 = O.prepare(batch)
    o_it2_30 = median_us(lambda: O.it2_gain(old30, e30, e_dot30), 200, args.repeat)
    t_prep = median_us(lambda: F.prepare(params), 200, args.repeat)
    o_prep = median_us(lambda: O.prepare(params), 200, args.repeat)

    # One 25-rule system: the first joint's firing intervals for the inputs above.
    fl, fu = (a[0] for a in F.firing_interval(prep, e, e_dot))
    rules = F.RULE_TABLE.ravel()
    yl, yr = params.kr_lower[rules], params.kr_upper[rules]
    args_list = [a.tolist() for a in (yl, yr, fl, fu)]
    km_diff = np.max(np.abs(np.array(F.km_type_reduction(yl, yr, fl, fu)) - loop_km(*args_list)))
    t_km = median_us(lambda: F.km_type_reduction(yl, yr, fl, fu), 2000, args.repeat)
    t_km_loop = median_us(lambda: loop_km(*args_list), 200, args.repeat)
    o_km = median_us(lambda: O.km_type_reduction(yl, yr, fl, fu), 500, args.repeat)

    # 1000 random 25-rule systems in one call, per system (the loop baseline runs them one by one).
    yl_b = rng.normal(size=(1000, 25))
    yr_b = yl_b + rng.exponential(0.3, yl_b.shape)
    fu_b = rng.random(yl_b.shape)
    fl_b = fu_b * rng.random(yl_b.shape)
    rows_b = [[a[i].tolist() for a in (yl_b, yr_b, fl_b, fu_b)] for i in range(1000)]
    t_kmb = median_us(lambda: F.km_type_reduction(yl_b, yr_b, fl_b, fu_b), 5, args.repeat) / 1000
    t_kmb_loop = median_us(lambda: [loop_km(*r) for r in rows_b], 1, max(3, args.repeat // 3))
    t_kmb_loop /= 1000
    o_kmb = median_us(lambda: O.km_type_reduction(yl_b, yr_b, fl_b, fu_b), 5, args.repeat) / 1000

    print(f'median time per call, {args.repeat} repeats (numpy {np.__version__})')
    row('it2_gain, 1 parameter set, 3 joints', t_it2, o_it2, t_it2_loop)
    row('t1_gain, 1 parameter set, 3 joints', t_t1, o_t1)
    row('it2_gain, 30 parameter sets x 3 joints', t_it2_30, o_it2_30)
    row('prepare, 1 parameter set', t_prep, o_prep)
    row('km_type_reduction, N = 25, one system', t_km, o_km, t_km_loop)
    row('km_type_reduction, N = 25, batch 1000, per system', t_kmb, o_kmb, t_kmb_loop)
    print(f'agreement with the loop baseline: it2_gain {diff:.1e}, km_type_reduction {km_diff:.1e}')


if __name__ == '__main__':
    main()
