"""One controller update (laws.update, batch 1, 3 joints, type reduction included) per variant.

Prints the median time per update, and the fuzzy gain alone, against a same-process baseline:
the same t2fsmc update with the fuzzy gain computed rule by rule in plain Python (the shape of
a straightforward per-rule IT2 implementation). Informational: nothing asserts a speed.

    ./cylarm bench     (or: python bench/bench_controller.py)
"""
import math
import statistics
import timeit

import numpy as np

from cylarm_controller_node import fuzzy, laws, schema


def median_us(fn, number=500, repeat=21):
    return 1e6 * statistics.median(timeit.repeat(fn, number=number, repeat=repeat)) / number


def python_it2_gain(values, e, e_dot):
    """Per-rule IT2 gain in plain Python (baseline): Gaussian grades, product firing, KM."""
    out = []
    for j in range(3):
        x = [max(-1.0, min(1.0, e[j] / values['fuzzy.e_scale'][j])),
             max(-1.0, min(1.0, e_dot[j] / values['fuzzy.de_scale'][j]))]
        grades = []
        for i, key in enumerate(('fuzzy.e_sets', 'fuzzy.de_sets')):
            c = values[f'{key}.c']
            centres = (-1.0, -c, 0.0, c, 1.0)
            lo = [math.exp(-(x[i] - m) ** 2 / (2 * values[f'{key}.sigma_lower'] ** 2)) for m in centres]
            up = [math.exp(-(x[i] - m) ** 2 / (2 * values[f'{key}.sigma_upper'] ** 2)) for m in centres]
            grades.append((lo, up))
        fl, fu, yl, yr = [], [], [], []
        for row in range(5):
            for col in range(5):
                k = fuzzy.RULE_TABLE[row, col]
                fl.append(grades[1][0][row] * grades[0][0][col])
                fu.append(grades[1][1][row] * grades[0][1][col])
                yl.append(values['fuzzy.kr_sets.lower'][k])
                yr.append(values['fuzzy.kr_sets.upper'][k])

        def end(y, low_first):
            order = sorted(range(25), key=lambda i: y[i])
            best = None
            for s in range(26):
                w = [(fu if (i < s) == low_first else fl)[order[i]] for i in range(25)]
                den = sum(w)
                if den > 0:
                    v = sum(wi * y[order[i]] for i, wi in enumerate(w)) / den
                    best = v if best is None else (min(best, v) if low_first else max(best, v))
            return best
        out.append(values['fuzzy.kr_scale'][j] * 0.5 * (end(yl, True) + end(yr, False)))
    return np.array(out)


def main():
    rng = np.random.default_rng(0)
    q, qd = np.array([0.1, 0.2, 0.05]), np.array([0.05, -0.02, 0.01])
    r, rd, rdd = q + rng.normal(0, 0.01, 3), qd + rng.normal(0, 0.05, 3), np.zeros(3)
    state = laws.ControllerState(z=np.zeros(3), u_prev=np.zeros(3), t_prev=0.0)
    print('controller update, batch 1, 3 joints (median per call):')
    for v in laws.VARIANTS[:3]:
        p = schema.controller_params(schema.defaults(v))
        us = median_us(lambda: laws.update(p, state, 0.01, q, qd, r, rd, rdd))
        print(f'  {v:8s} {us:7.1f} us')
    values = schema.defaults('t2fsmc')
    p = schema.controller_params(values)
    e, e_dot = r - q, rd - qd
    fast = median_us(lambda: fuzzy.it2_gain(p.fuzzy, e, e_dot))
    slow = median_us(lambda: python_it2_gain(values, e, e_dot), number=20, repeat=7)
    assert np.allclose(fuzzy.it2_gain(p.fuzzy, e, e_dot), python_it2_gain(values, e, e_dot))
    print(f'  IT2 fuzzy gain alone: {fast:.1f} us; per-rule Python baseline {slow:.0f} us '
          f'({slow / fast:.0f}x)')


if __name__ == '__main__':
    main()
