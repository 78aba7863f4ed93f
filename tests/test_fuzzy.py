"""Tests of the IT2 fuzzy gain (paper Sec. 3.2, Eq. 15-19, Table 1).

Every reference here is written independently of the module, in plain Python: a switch-point
brute force, full vertex enumeration and classic iterative Karnik-Mendel for type reduction, and
a rule-by-rule evaluation of Table 1 for the gains.
"""
import itertools
import math

import numpy as np
import pytest

from cylarm_common.jit import kernel
from cylarm_controller_node import fuzzy as F
from cylarm_controller_node import fuzzy_kernels as kernels
from numpy_oracle import fuzzy as oracle_fuzzy

# ----------------------------------------------------------------------------------------------
# Independent references
# ----------------------------------------------------------------------------------------------


def brute_km(yl, yr, fl, fu):
    """Exact type reduction: sort each endpoint set on its own, try every switch point."""
    n = len(yl)
    if all(u == 0 for u in fu):
        return min(yl), max(yr)       # the module's documented nothing-fired policy

    def best(y, first, rest, pick):
        order = sorted(range(n), key=lambda i: y[i])
        out = None
        for k in range(n + 1):
            num = den = 0.0
            for pos, i in enumerate(order):
                w = first[i] if pos < k else rest[i]
                num += w * y[i]
                den += w
            if den > 0:
                out = num / den if out is None else pick(out, num / den)
        return out

    return best(yl, fu, fl, min), best(yr, fl, fu, max)


def vertex_km(yl, yr, fl, fu):
    """Min and max of the weighted averages over all 2^N vertices of the firing box."""
    lo, hi = math.inf, -math.inf
    for w in itertools.product(*zip(fl, fu)):
        s = sum(w)
        if s > 0:
            lo = min(lo, sum(wi * y for wi, y in zip(w, yl)) / s)
            hi = max(hi, sum(wi * y for wi, y in zip(w, yr)) / s)
    return lo, hi


def classic_km(yl, yr, fl, fu, bad_stop=False, shared_order=False):
    """Iterative Karnik-Mendel. The two flags reproduce bugs found in public implementations:
    stopping on |y'| - |y''| instead of |y' - y''|, and sorting y_right in y_left's order."""
    n = len(yl)
    tol = 1e-14 * (1.0 + max(abs(v) for v in list(yl) + list(yr)))

    def run(y, order, upper_first):
        ys = [y[i] for i in order]
        a, b = [fl[i] for i in order], [fu[i] for i in order]
        w = [(p + q) / 2 for p, q in zip(a, b)]
        y1 = sum(wi * v for wi, v in zip(w, ys)) / sum(w)
        for _ in range(n + 5):
            k = sum(1 for v in ys if v <= y1)
            if upper_first:   # y_l: rules left of the switch point take f_upper
                w = [b[i] if i < k else a[i] for i in range(n)]
            else:             # y_r: rules left of the switch point take f_lower
                w = [a[i] if i < k else b[i] for i in range(n)]
            y2 = sum(wi * v for wi, v in zip(w, ys)) / sum(w)
            done = (abs(y1) - abs(y2) <= tol) if bad_stop else (abs(y1 - y2) <= tol)
            y1 = y2
            if done:
                return y2
        if bad_stop or shared_order:
            return y2     # a buggy variant may cycle: whatever it returns is its answer
        raise AssertionError('KM did not converge')

    order_l = sorted(range(n), key=lambda i: yl[i])
    order_r = order_l if shared_order else sorted(range(n), key=lambda i: yr[i])
    return run(yl, order_l, True), run(yr, order_r, False)


TABLE_1 = """
        NB  N   ZE  P   PB
    NB  M   S   VS  S   M
    N   B   M   S   M   B
    ZE  VB  B   M   B   VB
    P   B   M   S   M   B
    PB  M   S   VS  S   M
"""
SETS_IN = ['NB', 'N', 'ZE', 'P', 'PB']
SETS_OUT = ['VS', 'S', 'M', 'B', 'VB']


def table_1_rules():
    """[(e_dot set, e set, output set)] parsed from the text of Table 1."""
    lines = [ln.split() for ln in TABLE_1.strip().splitlines()]
    cols = lines[0]
    return [(SETS_IN.index(row[0]), SETS_IN.index(col), SETS_OUT.index(out))
            for row in lines[1:] for col, out in zip(cols, row[1:])]


def ref_grade(x, centre, sigma):
    return math.exp(-(x - centre) ** 2 / (2.0 * sigma ** 2))


def ref_centres(c):
    return [-1.0, -c, 0.0, c, 1.0]


def ref_gain(p, e, e_dot, type1=False):
    """Rule-by-rule gain for one parameter set (fields without batch axis), e and e_dot (3,)."""
    out = []
    for j in range(3):
        x = max(-1.0, min(1.0, e[j] / p['e_scale'][j]))
        xd = max(-1.0, min(1.0, e_dot[j] / p['de_scale'][j]))
        yl, yr, fl, fu = [], [], [], []
        for row, col, o in table_1_rules():
            me, md = ref_centres(p['e_c'])[col], ref_centres(p['de_c'])[row]
            if type1:
                se = (p['e_sigma_lower'] + p['e_sigma_upper']) / 2
                sd = (p['de_sigma_lower'] + p['de_sigma_upper']) / 2
                fl.append(ref_grade(x, me, se) * ref_grade(xd, md, sd))
                yl.append((p['kr_lower'][o] + p['kr_upper'][o]) / 2)
            else:   # Eq. 16
                fl.append(ref_grade(x, me, p['e_sigma_lower'])
                          * ref_grade(xd, md, p['de_sigma_lower']))
                fu.append(ref_grade(x, me, p['e_sigma_upper'])
                          * ref_grade(xd, md, p['de_sigma_upper']))
                yl.append(p['kr_lower'][o])
                yr.append(p['kr_upper'][o])
        if type1:
            y = sum(f * v for f, v in zip(fl, yl)) / sum(fl)
        else:
            lo, hi = brute_km(yl, yr, fl, fu)
            y = (lo + hi) / 2   # Eq. 19
        out.append(p['kr_scale'][j] * y)
    return np.array(out)


EXAMPLE = dict(e_scale=[0.2, 0.2, 0.2], de_scale=[1.0, 1.0, 1.0], kr_scale=[2.0, 2.0, 2.0],
               e_c=0.5, e_sigma_lower=0.2, e_sigma_upper=0.35,
               de_c=0.5, de_sigma_lower=0.2, de_sigma_upper=0.35,
               kr_lower=[0.0, 0.2, 0.45, 0.7, 0.9], kr_upper=[0.1, 0.3, 0.55, 0.8, 1.0])



def firing_interval(d, e, e_dot):
    """Eq. 15-16: (f_lower, f_upper) of the 25 rules for parameter dict `d`, each (..., 3, 25),
    from the NumPy oracle (the kernels only form their sums per output set)."""
    return oracle_fuzzy.firing_interval(oracle_fuzzy.prepare(F.FuzzyParams(**d)), e, e_dot)


@kernel
def _exp_batch(x, out):
    """fuzzy_kernels.exp_nonpositive element-wise, compiled as the kernels that call it are."""
    for i in range(x.shape[0]):
        out[i] = kernels.exp_nonpositive(x[i])

def random_param_dict(rng, ordered=True):
    kr_lower = rng.uniform(0.0, 1.0, 5)
    if ordered:
        kr_lower = np.sort(kr_lower)
    e_sl, de_sl = rng.uniform(0.08, 0.4, 2)
    return dict(e_scale=rng.uniform(0.05, 0.5, 3), de_scale=rng.uniform(0.2, 2.0, 3),
                kr_scale=rng.uniform(0.5, 5.0, 3),
                e_c=rng.uniform(0.1, 0.9), e_sigma_lower=e_sl,
                e_sigma_upper=e_sl * rng.uniform(1.05, 2),
                de_c=rng.uniform(0.1, 0.9), de_sigma_lower=de_sl,
                de_sigma_upper=de_sl * rng.uniform(1.05, 2),
                kr_lower=kr_lower, kr_upper=kr_lower + rng.uniform(0.0, 0.2, 5))


def random_systems(rng, batch, n):
    """(yl, yr, fl, fu), each (batch, n): each row draws a consequent mode and a firing mode."""
    shape = (batch, n)
    y_mode = rng.integers(0, 4, (batch, 1))
    base = rng.normal(size=shape)
    base = np.select([y_mode == 0, y_mode == 1, y_mode == 2], [np.abs(base), -np.abs(base), base],
                     np.round(2 * base) / 2)                               # 3: many ties
    width = rng.exponential(0.5, shape)          # varying widths: the two orders differ
    width = np.where(y_mode == 3, np.round(4 * width) / 4, width)
    width = np.where(rng.random((batch, 1)) < 0.1, 0.0, width)             # yl == yr
    scale = 10.0 ** rng.uniform(-2, 2, (batch, 1))
    yl = scale * base
    yr = scale * (base + width)

    f_mode = rng.integers(0, 5, (batch, 1))
    fu = rng.random(shape)
    fl = fu * rng.random(shape)
    tied = rng.integers(0, 3, shape) / 2
    fu = np.where(f_mode == 3, tied, fu)
    fl = np.select([f_mode == 1, f_mode == 2, f_mode == 3],
                   [0.0, fu, fu * rng.integers(0, 3, shape) / 2], fl)
    unfired = (f_mode == 4) & (rng.random(shape) < 0.5)
    fu, fl = np.where(unfired, 0.0, fu), np.where(unfired, 0.0, fl)
    return yl, yr, fl, fu


def assert_close_rows(got, want, yl, yr, rtol=1e-12):
    scale = np.maximum(np.abs(yl).max(-1), np.abs(yr).max(-1))
    err = np.abs(np.asarray(got) - np.asarray(want))
    assert np.all(err <= rtol * scale), f'max error {np.max(err / scale):.3g} (relative)'


# ----------------------------------------------------------------------------------------------
# Type reduction
# ----------------------------------------------------------------------------------------------


def test_km_equals_brute_force_on_10000_random_systems():
    rng = np.random.default_rng(1)
    count = 0
    for n in range(1, 31):
        yl, yr, fl, fu = random_systems(rng, 340, n)
        got_l, got_r = F.km_type_reduction(yl, yr, fl, fu)
        assert got_l.shape == got_r.shape == (340,)
        assert np.all(np.isfinite(got_l)) and np.all(np.isfinite(got_r))
        assert np.all(got_l <= got_r)
        want = np.array([brute_km(*(a[b].tolist() for a in (yl, yr, fl, fu))) for b in range(340)])
        assert_close_rows(got_l, want[:, 0], yl, yr)
        assert_close_rows(got_r, want[:, 1], yl, yr)
        count += 340
    assert count >= 10_000


def test_km_equals_vertex_enumeration():
    rng = np.random.default_rng(2)
    for n in range(1, 11):
        yl, yr, fl, fu = random_systems(rng, 40 if n <= 8 else 15, n)
        got_l, got_r = F.km_type_reduction(yl, yr, fl, fu)
        for b in range(len(yl)):
            if not np.any(fu[b] > 0):
                continue    # vertex enumeration has nothing to say; the policy is tested below
            want = vertex_km(yl[b], yr[b], fl[b], fu[b])
            assert_close_rows(got_l[b], want[0], yl[b], yr[b])
            assert_close_rows(got_r[b], want[1], yl[b], yr[b])


def test_km_equals_classic_karnik_mendel():
    rng = np.random.default_rng(3)
    for n in range(1, 31):
        yl, yr, _, fu = random_systems(rng, 20, n)
        fu = rng.uniform(0.05, 1.0, fu.shape)
        fl = fu * rng.uniform(0.05, 1.0, fu.shape)   # strictly positive: KM is well defined
        got_l, got_r = F.km_type_reduction(yl, yr, fl, fu)
        for b in range(len(yl)):
            want = classic_km(yl[b].tolist(), yr[b].tolist(), fl[b].tolist(), fu[b].tolist())
            assert_close_rows(got_l[b], want[0], yl[b], yr[b], rtol=1e-11)
            assert_close_rows(got_r[b], want[1], yl[b], yr[b], rtol=1e-11)


def test_random_systems_exercise_the_known_km_bugs():
    """The random systems must be able to catch the bugs named in docs/design.md §4."""
    rng = np.random.default_rng(4)
    wrong_stop = wrong_order = 0
    for n in (3, 8, 15, 25):
        yl, yr, _, fu = random_systems(rng, 50, n)
        fu = rng.uniform(0.05, 1.0, fu.shape)
        fl = fu * rng.uniform(0.05, 1.0, fu.shape)
        for b in range(len(yl)):
            args = (yl[b].tolist(), yr[b].tolist(), fl[b].tolist(), fu[b].tolist())
            good = brute_km(*args)
            scale = 1e-9 * max(np.abs(yl[b]).max(), np.abs(yr[b]).max())
            wrong_stop += abs(classic_km(*args, bad_stop=True)[0] - good[0]) > scale
            wrong_order += abs(classic_km(*args, shared_order=True)[1] - good[1]) > scale
    assert wrong_stop > 10 and wrong_order > 10


def test_km_single_rule():
    y_l, y_r = F.km_type_reduction([-0.3], [0.7], [0.1], [0.4])
    assert (y_l, y_r) == (-0.3, 0.7)
    y_l, y_r = F.km_type_reduction([[2.0], [-5.0]], [[3.0], [-1.0]], [[0.0], [1.0]], [[1.0], [1.0]])
    np.testing.assert_array_equal(y_l, [2.0, -5.0])
    np.testing.assert_array_equal(y_r, [3.0, -1.0])


def test_km_type1_limit_is_weighted_average():
    rng = np.random.default_rng(5)
    y = rng.normal(size=(200, 12))
    f = rng.random((200, 12))
    y_l, y_r = F.km_type_reduction(y, y, f, f)
    avg = (f * y).sum(-1) / f.sum(-1)
    np.testing.assert_allclose(y_l, avg, rtol=0, atol=1e-13)
    np.testing.assert_allclose(y_r, avg, rtol=0, atol=1e-13)
    assert np.all(y_l <= y_r)


def test_km_zero_lower_firing_gives_extremes_of_fired_rules():
    rng = np.random.default_rng(6)
    yl = rng.normal(size=(300, 9))
    yr = yl + rng.exponential(1.0, yl.shape)
    fu = np.where(rng.random(yl.shape) < 0.4, 0.0, rng.random(yl.shape))
    fu[:, 0] = 0.5   # something fires in every row
    y_l, y_r = F.km_type_reduction(yl, yr, np.zeros_like(fu), fu)
    fired = fu > 0
    np.testing.assert_allclose(y_l, np.where(fired, yl, np.inf).min(-1), rtol=0, atol=1e-14)
    np.testing.assert_allclose(y_r, np.where(fired, yr, -np.inf).max(-1), rtol=0, atol=1e-14)


def test_km_nothing_fired_gives_documented_hull():
    yl = np.array([[0.4, -2.0, 1.0], [3.0, 3.0, 3.0]])
    yr = yl + np.array([[0.1, 5.0, 0.2], [0.0, 0.0, 1.0]])
    zero = np.zeros_like(yl)
    y_l, y_r = F.km_type_reduction(yl, yr, zero, zero)
    np.testing.assert_array_equal(y_l, [-2.0, 3.0])
    np.testing.assert_array_equal(y_r, [3.0, 4.0])


def test_km_sign_symmetry_and_order():
    rng = np.random.default_rng(7)
    for n in (1, 2, 5, 17, 30):
        yl, yr, fl, fu = random_systems(rng, 200, n)
        y_l, y_r = F.km_type_reduction(yl, yr, fl, fu)
        m_l, m_r = F.km_type_reduction(-yr, -yl, fl, fu)
        np.testing.assert_array_equal(m_l, -y_r)
        np.testing.assert_array_equal(m_r, -y_l)
        assert np.all(y_l <= y_r)


def test_km_batch_broadcasting_equals_single_calls():
    rng = np.random.default_rng(8)
    yl = rng.normal(size=(7,))
    yr = yl + rng.random(7)
    fu = rng.random((4, 5, 7))
    fl = fu.min(axis=1, keepdims=True) * rng.random((4, 1, 7))
    y_l, y_r = F.km_type_reduction(yl, yr, fl, fu)
    assert y_l.shape == (4, 5)
    for i, j in itertools.product(range(4), range(5)):
        one = F.km_type_reduction(yl, yr, fl[i, 0], fu[i, j])
        assert (y_l[i, j], y_r[i, j]) == (one[0], one[1])


def test_km_rejects_empty_rule_axis():
    with pytest.raises(ValueError):
        F.km_type_reduction(np.zeros((3, 0)), np.zeros((3, 0)), np.zeros((3, 0)), np.zeros((3, 0)))


# ----------------------------------------------------------------------------------------------
# Rules, membership, gains
# ----------------------------------------------------------------------------------------------


def test_rule_table_is_table_1():
    assert F.INPUT_SET_NAMES == tuple(SETS_IN)
    assert F.OUTPUT_SET_NAMES == tuple(SETS_OUT)
    assert F.RULE_TABLE.shape == (5, 5) and F.RULE_TABLE.dtype.kind == 'i'
    for row, col, out in table_1_rules():
        assert F.RULE_TABLE[row, col] == out, (SETS_IN[row], SETS_IN[col])


def test_grades_lower_below_upper_and_peak_at_centres():
    x = np.linspace(-1, 1, 401)
    lo, up = F.it2_gaussian_grades(x, 0.4, 0.15, 0.3)
    assert lo.shape == up.shape == (401, 5)
    assert np.all(lo <= up) and np.all(lo > 0) and np.all(up <= 1)
    lo_c, up_c = F.it2_gaussian_grades(np.array([-1, -0.4, 0, 0.4, 1]), 0.4, 0.15, 0.3)
    np.testing.assert_array_equal(np.diag(lo_c), 1.0)
    np.testing.assert_array_equal(np.diag(up_c), 1.0)
    assert math.isclose(lo[300, 3], ref_grade(x[300], 0.4, 0.15), rel_tol=1e-14)


def test_firing_interval_matches_eq_16():
    """The oracle's 25 firings (the reference of the type-reduction tests below), rule by rule."""
    rng = np.random.default_rng(9)
    pd = random_param_dict(rng)
    e, e_dot = rng.normal(0, 0.2, 3), rng.normal(0, 1.0, 3)
    fl, fu = firing_interval(pd, e, e_dot)
    assert fl.shape == fu.shape == (3, 25) and np.all(fl <= fu)
    for j in range(3):
        x = np.clip(e[j] / pd['e_scale'][j], -1, 1)
        xd = np.clip(e_dot[j] / pd['de_scale'][j], -1, 1)
        for row, col, _ in table_1_rules():
            want = (ref_grade(x, ref_centres(pd['e_c'])[col], pd['e_sigma_upper'])
                    * ref_grade(xd, ref_centres(pd['de_c'])[row], pd['de_sigma_upper']))
            assert math.isclose(fu[j, 5 * row + col], want, rel_tol=1e-12)


def test_it2_gain_equals_rule_by_rule_reference():
    rng = np.random.default_rng(10)
    for trial in range(40):
        pd = EXAMPLE if trial == 0 else random_param_dict(rng, ordered=trial % 2 == 0)
        prep = F.prepare(F.FuzzyParams(**pd))
        for _ in range(5):
            e = rng.normal(0, 0.6, 3) * np.asarray(pd['e_scale'])
            e_dot = rng.normal(0, 0.6, 3) * np.asarray(pd['de_scale'])
            np.testing.assert_allclose(F.it2_gain(prep, e, e_dot), ref_gain(pd, e, e_dot),
                                       rtol=1e-12, atol=1e-14)


def test_it2_gain_detail_agrees_with_km_over_25_rules():
    rng = np.random.default_rng(11)
    pd = random_param_dict(rng, ordered=False)
    prep = F.prepare(F.FuzzyParams(**pd))
    e, e_dot = rng.normal(0, 0.1, (50, 3)), rng.normal(0, 0.5, (50, 3))
    k_r, y_l, y_r = F.it2_gain_detail(prep, e, e_dot)
    fl, fu = firing_interval(pd, e, e_dot)
    rules = F.RULE_TABLE.ravel()
    want_l, want_r = F.km_type_reduction(pd['kr_lower'][rules], pd['kr_upper'][rules], fl, fu)
    np.testing.assert_allclose(y_l, want_l, rtol=0, atol=1e-14)
    np.testing.assert_allclose(y_r, want_r, rtol=0, atol=1e-14)
    np.testing.assert_allclose(k_r, pd['kr_scale'] * (want_l + want_r) / 2, rtol=1e-13)
    np.testing.assert_array_equal(k_r, F.it2_gain(prep, e, e_dot))
    assert np.all(y_l <= y_r)


def test_gain_non_negative_on_dense_grid():
    rng = np.random.default_rng(12)
    u = np.linspace(-1.2, 1.2, 61)
    ge, gd = np.meshgrid(u, u, indexing='ij')
    for trial in range(20):
        pd = random_param_dict(rng, ordered=trial % 2 == 0)
        if trial == 1:
            pd['kr_lower'] = np.zeros(5)
        prep = F.prepare(F.FuzzyParams(**pd))
        e = ge[..., None] * pd['e_scale']
        e_dot = gd[..., None] * pd['de_scale']
        k_it2, k_t1 = F.it2_gain(prep, e, e_dot), F.t1_gain(prep, e, e_dot)
        assert k_it2.shape == k_t1.shape == (61, 61, 3)
        assert np.all(k_it2 >= 0) and np.all(k_t1 >= 0)
        # Bounded by the extreme centroids (a weighted average of them).
        assert np.all(k_it2 <= pd['kr_scale'] * np.max(pd['kr_upper']) * (1 + 1e-12))


def test_symmetric_defaults_give_even_gain():
    prep = F.prepare(F.FuzzyParams(**EXAMPLE))
    rng = np.random.default_rng(13)
    e, e_dot = rng.normal(0, 0.15, (500, 3)), rng.normal(0, 0.8, (500, 3))
    k = F.it2_gain(prep, e, e_dot)
    np.testing.assert_allclose(F.it2_gain(prep, -e, -e_dot), k, rtol=1e-12)
    np.testing.assert_allclose(F.t1_gain(prep, -e, -e_dot), F.t1_gain(prep, e, e_dot), rtol=1e-12)
    # Table 1 is also even in e and in e_dot separately.
    np.testing.assert_allclose(F.it2_gain(prep, -e, e_dot), k, rtol=1e-12)
    # Largest gain for large e with small e_dot (VB), small gain near the origin (M).
    k_far = F.it2_gain(prep, [0.2, 0.2, 0.2], [0, 0, 0])
    k_mid = F.it2_gain(prep, [0, 0, 0], [0, 0, 0])
    assert np.all(k_far > k_mid)


def _stack_params(dicts):
    return F.FuzzyParams(**{k: np.stack([np.asarray(d[k], float) for d in dicts])
                            for k in dicts[0]})


def test_batch_of_30_parameter_sets_equals_separate_calls():
    rng = np.random.default_rng(14)
    dicts = [random_param_dict(rng, ordered=i % 3 != 0) for i in range(30)]
    prep = F.prepare(_stack_params(dicts))
    assert prep.batch_shape == (30,)
    e, e_dot = rng.normal(0, 0.2, (30, 3)), rng.normal(0, 1.0, (30, 3))
    k_it2, k_t1 = F.it2_gain(prep, e, e_dot), F.t1_gain(prep, e, e_dot)
    assert k_it2.shape == k_t1.shape == (30, 3)
    for i, d in enumerate(dicts):
        one = F.prepare(F.FuzzyParams(**d))
        np.testing.assert_allclose(k_it2[i], F.it2_gain(one, e[i], e_dot[i]), rtol=0, atol=1e-12)
        np.testing.assert_allclose(k_t1[i], F.t1_gain(one, e[i], e_dot[i]), rtol=0, atol=1e-12)
    # Extra leading input axes broadcast over the parameter batch.
    e4 = rng.normal(0, 0.2, (4, 30, 3))
    k4 = F.it2_gain(prep, e4, 0.0)
    assert k4.shape == (4, 30, 3)
    np.testing.assert_allclose(k4[2], F.it2_gain(prep, e4[2], np.zeros((30, 3))), atol=1e-15)


def test_broadcast_parameter_fields():
    """Scalar-per-batch fields and per-joint fields may have different batch shapes."""
    d = dict(EXAMPLE, e_c=np.array([0.3, 0.5, 0.7]))
    prep = F.prepare(F.FuzzyParams(**d))
    assert prep.batch_shape == (3,)
    e = np.full((3, 3), 0.05)
    k = F.it2_gain(prep, e, 0.1)
    for i, c in enumerate([0.3, 0.5, 0.7]):
        one = F.prepare(F.FuzzyParams(**dict(EXAMPLE, e_c=c)))
        np.testing.assert_allclose(k[i], F.it2_gain(one, e[i], [0.1] * 3), atol=1e-14)


def test_t1_gain_equals_hand_written_weighted_average():
    rng = np.random.default_rng(15)
    for trial in range(20):
        pd = EXAMPLE if trial == 0 else random_param_dict(rng, ordered=trial % 2 == 0)
        prep = F.prepare(F.FuzzyParams(**pd))
        e = rng.normal(0, 0.6, 3) * np.asarray(pd['e_scale'])
        e_dot = rng.normal(0, 0.6, 3) * np.asarray(pd['de_scale'])
        np.testing.assert_allclose(F.t1_gain(prep, e, e_dot), ref_gain(pd, e, e_dot, type1=True),
                                   rtol=1e-12)


def test_inputs_beyond_scale_are_clipped():
    pd = EXAMPLE
    prep = F.prepare(F.FuzzyParams(**pd))
    E, DE = np.asarray(pd['e_scale']), np.asarray(pd['de_scale'])
    for se, sd in itertools.product((-1, 1), repeat=2):
        for gain in (F.it2_gain, F.t1_gain):
            np.testing.assert_array_equal(gain(prep, 10 * se * E, 10 * sd * DE),
                                          gain(prep, se * E, sd * DE))
            np.testing.assert_array_equal(gain(prep, 3 * se * E, [0.3, -0.2, 0.1]),
                                          gain(prep, se * E, [0.3, -0.2, 0.1]))


def test_nothing_fired_policy_for_gains():
    # Widths so narrow that every grade underflows between the centres: no rule fires.
    d = dict(EXAMPLE, e_sigma_lower=0.003, e_sigma_upper=0.004,
             de_sigma_lower=0.003, de_sigma_upper=0.004)
    prep = F.prepare(F.FuzzyParams(**d))
    e, e_dot = np.full(3, 0.25 * 0.2), np.full(3, 0.25)
    fl, fu = firing_interval(d, e, e_dot)
    assert not np.any(fu > 0)
    k, y_l, y_r = F.it2_gain_detail(prep, e, e_dot)
    np.testing.assert_array_equal(y_l, 0.0)     # min kr_lower
    np.testing.assert_array_equal(y_r, 1.0)     # max kr_upper
    np.testing.assert_allclose(k, 2.0 * 0.5)
    np.testing.assert_allclose(F.t1_gain(prep, e, e_dot), 2.0 * (0.05 + 0.95) / 2)
    # At a centre the same narrow sets fire normally.
    k0 = F.it2_gain(prep, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(k0, 2.0 * 0.5 * (0.45 + 0.55))


def test_nan_input_is_not_hidden():
    prep = F.prepare(F.FuzzyParams(**EXAMPLE))
    k = F.it2_gain(prep, [np.nan, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert np.isnan(k[0]) and np.all(np.isfinite(k[1:]))
    assert np.isnan(F.t1_gain(prep, [np.nan, 0.0, 0.0], 0.0)[0])


@pytest.mark.parametrize('change', [
    dict(e_sigma_lower=0.4),                        # lower wider than upper
    dict(de_sigma_lower=0.0),
    dict(e_c=0.0), dict(de_c=1.0),
    dict(kr_lower=[0.0, 0.2, 0.6, 0.7, 0.9]),       # left endpoint above the right one
    dict(kr_lower=[-0.1, 0.2, 0.45, 0.7, 0.9]),     # a negative gain
    dict(e_scale=[0.2, 0.0, 0.2]), dict(kr_scale=[2.0, 2.0, -2.0]),
    dict(de_scale=[1.0, 1.0]), dict(kr_upper=[0.1, 0.3, 0.55, np.nan, 1.0]),
])
def test_prepare_rejects_invalid_parameters(change):
    with pytest.raises(ValueError):
        F.prepare(F.FuzzyParams(**dict(EXAMPLE, **change)))


def test_vectorisable_exp_within_one_ulp_of_libm():
    """fuzzy_kernels.exp_nonpositive (the Gaussians' exp) against math.exp over the whole domain the
    grades use: normal results within 1 ulp, subnormals within one unit of the last place, 0
    below the underflow threshold, exact at 0, NaN kept."""
    rng = np.random.default_rng(11)
    x = -np.concatenate([rng.uniform(0, 1, 20000), rng.uniform(0, 50, 20000),
                         rng.uniform(0, 760, 20000), 10.0 ** rng.uniform(-20, 0, 2000),
                         [0.0, 708.0, 708.5, 745.0, 745.2, 746.0, 1e5, np.inf]])
    got = np.empty_like(x)
    _exp_batch(x, got)
    want = np.array([math.exp(v) for v in x])
    normal = want >= np.finfo(float).tiny
    assert np.all(np.abs(got[normal] - want[normal]) <= np.spacing(want[normal]))
    assert np.all(np.abs(got[~normal] - want[~normal]) <= 5e-324)
    assert got[x == 0.0][0] == 1.0 and np.all(got[x <= -746.0] == 0.0)
    nan = np.empty(1)
    _exp_batch(np.array([np.nan]), nan)
    assert np.isnan(nan[0])
