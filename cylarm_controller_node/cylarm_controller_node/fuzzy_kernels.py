"""Compiled kernels of the fuzzy reaching gain (Eq. 15-19): the interval type-2 gain with its
Karnik-Mendel type reduction and the type-1 baseline, for n arms at once (as kernels.law, which
calls them, and cylarm_common/lanes.py).

Parameters arrive packed (fuzzy.prepare): a fuzzy column of FUZZY_SIZE floats per arm,
(FUZZY_SIZE, n), offsets named below.

The fuzzy gain of one joint costs 20 Gaussians (5 sets x 2 bounds x 2 inputs) and about 100
flops: Table 1 has the form set = ROW_PART[e_dot set] + COL_PART[e set] (tests check it), so
the merged firing of output set s, sum over rules with that consequent of f_de[row] f_e[col]
(Eq. 16), is sum over i + k = s of A_i B_k with A, B the grades summed over rows (columns) of
equal part: 9 products per bound instead of 25. Karnik-Mendel (ref. [19]) is then evaluated at
all 6 switch points of the 5 consequents through 0/1 rank masks precomputed per parameter set,
without gathers or branches on the data. km_rows is the general form (any N, sorted per call).

Inlining follows kernels.py (docs/design.md §11): only helpers that take arrays are inlined at
Numba's level; the scalar ones are kernels of their own that LLVM inlines.
"""
from __future__ import annotations

import math

import numpy as np

from cylarm_common.jit import kernel   # before numba: it sets up what numba imports (jit.py)
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

# Fuzzy column layout (one parameter set).
E_SCALE, DE_SCALE, KR_HALF, KR_SCALE = 0, 3, 6, 9       # 3 each, per joint
E_CENTRES, DE_CENTRES = 12, 17                          # 5 each: -1, -c, 0, c, 1
NIS = 22          # -1 / (2 sigma^2): e lower, e upper, e_dot lower, e_dot upper
# Type reduction per endpoint (y_l from kr_lower, Eq. 18; y_r as -min of -kr_upper, Eq. 17):
# the 5 values in set order, then for switch points k = 1..5 a 0/1 mask per set (1: the set is
# among the k lowest-ranked, so it takes f_upper), then the smallest value (nothing fired).
YL, YL_MASK, YR, YR_MASK, HULL_L, HULL_R = 26, 31, 56, 61, 86, 87
T1_NIS, T1_CENTROID, T1_HULL = 88, 90, 95   # type-1 baseline: 2 widths, 5 centroids, fallback
FUZZY_SIZE = 96

@intrinsic
def _pow2(typingctx, m):
    """2^m for an integer-valued float64 m in [-1022, 1023], from bits: m + 1023 + 1.5 * 2^52
    holds m + 1023 in its low mantissa bits, which shift into the exponent field. No
    float-to-integer conversion, which AVX2 does not have for 4 lanes (it would scalarise)."""
    def codegen(context, builder, signature, args):
        f64, i64 = ir.DoubleType(), ir.IntType(64)
        biased = builder.fadd(args[0], ir.Constant(f64, 1023.0 + 1.5 * 2.0 ** 52))
        bits = builder.sub(builder.bitcast(biased, i64), ir.Constant(i64, 0x4338000000000000))
        return builder.bitcast(builder.shl(bits, ir.Constant(i64, 52)), f64)
    return types.float64(types.float64), codegen


@intrinsic
def _fma(typingctx, a, b, c):
    """a * b + c rounded once (the hardware's fused multiply-add; Numba never contracts)."""
    def codegen(context, builder, signature, args):
        return builder.fma(*args)
    return types.float64(types.float64, types.float64, types.float64), codegen


_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01   # ln 2 split (fdlibm): k * _LN2_HI is exact for |k| < 2^20
_LN2_LO = 1.90821492927058770002e-10
_EXP_TAYLOR = tuple(1.0 / math.factorial(n) for n in range(14))


@kernel
def exp_nonpositive(x):
    """exp(x) for x <= 0 (or NaN) in plain arithmetic, so that a loop of them vectorises (the
    libm exp is a scalar call). x = k ln 2 + r with |r| <= ln 2 / 2, e^r by its Taylor series to
    r^13 (truncation below 1e-17 relative; Horner in fused multiply-adds), times 2^k in two
    halves (so the subnormal range rounds once, as libm does). k stays a float throughout.
    Within 1 ulp of math.exp: tests/test_fuzzy.py."""
    xc = x if x > -746.0 else -746.0          # exp(-746) rounds to 0; NaN also takes -746 here
    k = np.floor(xc * _LOG2E + 0.5)
    r = (xc - k * _LN2_HI) - k * _LN2_LO
    p = _EXP_TAYLOR[13]
    for n in range(12, -1, -1):      # Horner
        p = _fma(p, r, _EXP_TAYLOR[n])
    k1 = np.floor(0.5 * k)
    y = p * _pow2(k1) * _pow2(k - k1)
    return y if x == x else x


@kernel
def fmin(a, b):
    """NumPy's fmin: the smaller, NaN only when both are NaN (no branch: a select per lane)."""
    return b if (b < a) | (a != a) else a


@kernel
def _normalised(x, scale):
    """x / scale clipped to [-1, 1] (NaN stays NaN)."""
    v = x / scale
    return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)


@kernel
def _merge(ge0, ge1, ge2, ge3, ge4, gd0, gd1, gd2, gd3, gd4):
    """Eq. 16 merged per output set from the grades of e (ge) and e_dot (gd) in NB..PB: the 5
    sums over rules with consequent s of f_de[row] f_e[col], as 9 products (Table 1 is additive)."""
    a0, a1, a2 = gd0 + gd4, gd1 + gd3, gd2        # e_dot rows of ROW_PART 0, 1, 2
    b0, b1, b2 = ge2, ge1 + ge3, ge0 + ge4        # e columns of COL_PART 0, 1, 2
    return (a0 * b0, a0 * b1 + a1 * b0, a0 * b2 + a1 * b1 + a2 * b0, a1 * b2 + a2 * b1,
            a2 * b2)


@kernel(inline=True)
def _min_at_switch_points(fp, i, y_at, mask_at, hull, l0, l1, l2, l3, l4, u0, u1, u2, u3, u4):
    """Eq. 18 over the 5 merged sets of arm i, min over its 6 switch points, without branches
    or gathers.

    Switch point k gives f_upper (u) to the k lowest-ranked sets and f_lower (l) to the rest:
    num_k = sum_s l_s y_s + sum_s mask_ks (u_s - l_s) y_s, likewise den_k. A candidate with
    den_k == 0 has all weights 0 (0/0 = NaN, which fmin skips); den_5 == 0 means nothing fired,
    which gives `hull` (km_type_reduction).
    """
    y0, y1, y2 = fp[y_at, i], fp[y_at + 1, i], fp[y_at + 2, i]
    y3, y4 = fp[y_at + 3, i], fp[y_at + 4, i]
    num0 = l0 * y0 + l1 * y1 + l2 * y2 + l3 * y3 + l4 * y4
    den0 = l0 + l1 + l2 + l3 + l4
    d0, d1, d2, d3, d4 = u0 - l0, u1 - l1, u2 - l2, u3 - l3, u4 - l4
    dy0, dy1, dy2, dy3, dy4 = d0 * y0, d1 * y1, d2 * y2, d3 * y3, d4 * y4
    y = num0 / den0
    den = den0
    for k in range(5):
        m = mask_at + 5 * k
        m0, m1, m2, m3, m4 = fp[m, i], fp[m + 1, i], fp[m + 2, i], fp[m + 3, i], fp[m + 4, i]
        num = num0 + (m0 * dy0 + m1 * dy1 + m2 * dy2 + m3 * dy3 + m4 * dy4)
        den = den0 + (m0 * d0 + m1 * d1 + m2 * d2 + m3 * d3 + m4 * d4)
        y = fmin(y, num / den)
    return hull if den == 0.0 else y


@kernel
def _exponent(x, centre, nis):
    """-(x - m)^2 / (2 sigma^2) of a Gaussian grade, nis = -1 / (2 sigma^2)."""
    return (x - centre) ** 2 * nis


@kernel(inline=True)
def _firings(w, ge, gd, n, i):
    """Eq. 16 merged per output set for arm i, one bound: grades of e at rows ge.. and of e_dot
    at rows gd.. of w (n floats a row)."""
    return _merge(w[ge + i], w[ge + n + i], w[ge + 2 * n + i], w[ge + 3 * n + i],
                  w[ge + 4 * n + i], w[gd + i], w[gd + n + i], w[gd + 2 * n + i],
                  w[gd + 3 * n + i], w[gd + 4 * n + i])


IT2_WORK = 71   # rows of it2_reduced's work space (n floats each): x, 60 grades, 10 firings


@kernel
def it2_reduced(fp, e, e_dot, y, work):
    """y (2, 3n): y_l and -y_r of Eq. 18 and 17, normalised, for the 3n lanes of e, e_dot;
    work: IT2_WORK * n scratch floats.

    Three stages: the 60 exponents of each arm, their exps in one loop over all of them, then
    per joint the merged firings and the type reduction of each endpoint (y_l from kr_lower,
    YL; -y_r from -kr_upper, YR: the same layout 30 floats further). From 4 arms on, each stage
    is loops over the arms, which LLVM vectorises; below (batch 1: the nodes) the first and the
    last go an arm at a time, since a loop over one arm costs more than the arithmetic in it.
    """
    n = fp.shape[1]
    x = work[:n]
    w = work[n:61 * n]       # grade g of joint j (input, bound, set) at (20j + g) n
    f = work[61 * n:71 * n]  # merged firings of one joint: lower bound, then upper, 5 sets each
    lanes = n >= 4
    for j in range(3):
        for inp in range(2):             # e, then e_dot
            v = e if inp == 0 else e_dot
            scale, centre, nis = E_SCALE + 3 * inp + j, E_CENTRES + 5 * inp, NIS + 2 * inp
            at = (20 * j + 10 * inp) * n     # its 10 grades: bound b, set s at at + (5b + s) n
            for i in range(n):
                x[i] = _normalised(v[j * n + i], fp[scale, i])
            if lanes:
                for g in range(10):
                    c, b = centre + g % 5, nis + g // 5
                    for i in range(n):
                        w[at + g * n + i] = _exponent(x[i], fp[c, i], fp[b, i])
            else:
                for i in range(n):
                    for g in range(10):
                        w[at + g * n + i] = _exponent(x[i], fp[centre + g % 5, i],
                                                      fp[nis + g // 5, i])
    for k in range(60 * n):
        w[k] = exp_nonpositive(w[k])
    for j in range(3):
        ge, gd = 20 * j * n, (20 * j + 10) * n       # lower bound; the upper 5 rows further
        if lanes:
            for b in range(2):
                fb = 5 * b * n
                for i in range(n):
                    f0, f1, f2, f3, f4 = _firings(w, ge + fb, gd + fb, n, i)
                    f[fb + i], f[fb + n + i], f[fb + 2 * n + i] = f0, f1, f2
                    f[fb + 3 * n + i], f[fb + 4 * n + i] = f3, f4
            for end in range(2):
                for i in range(n):
                    y[end, j * n + i] = _min_at_switch_points(
                        fp, i, YL + 30 * end, YL_MASK + 30 * end, fp[HULL_L + end, i],
                        f[i], f[n + i], f[2 * n + i], f[3 * n + i], f[4 * n + i], f[5 * n + i],
                        f[6 * n + i], f[7 * n + i], f[8 * n + i], f[9 * n + i])
        else:
            for i in range(n):
                l0, l1, l2, l3, l4 = _firings(w, ge, gd, n, i)
                u0, u1, u2, u3, u4 = _firings(w, ge + 5 * n, gd + 5 * n, n, i)
                for end in range(2):
                    y[end, j * n + i] = _min_at_switch_points(
                        fp, i, YL + 30 * end, YL_MASK + 30 * end, fp[HULL_L + end, i],
                        l0, l1, l2, l3, l4, u0, u1, u2, u3, u4)


@kernel
def t1_gains(fp, e, e_dot, k_r):
    """K_r of the 3n lanes, type-1 fuzzy: weighted average of the set centroids, fallback
    T1_HULL (libm exp: the baseline variant, not worth a vectorised loop)."""
    n = fp.shape[1]
    for j in range(3):
        for i in range(n):
            xe = _normalised(e[j * n + i], fp[E_SCALE + j, i])
            xd = _normalised(e_dot[j * n + i], fp[DE_SCALE + j, i])
            nis_e, nis_d = fp[T1_NIS, i], fp[T1_NIS + 1, i]
            c, d = E_CENTRES, DE_CENTRES
            f0, f1, f2, f3, f4 = _merge(
                math.exp((xe - fp[c, i]) ** 2 * nis_e), math.exp((xe - fp[c + 1, i]) ** 2 * nis_e),
                math.exp((xe - fp[c + 2, i]) ** 2 * nis_e),
                math.exp((xe - fp[c + 3, i]) ** 2 * nis_e),
                math.exp((xe - fp[c + 4, i]) ** 2 * nis_e), math.exp((xd - fp[d, i]) ** 2 * nis_d),
                math.exp((xd - fp[d + 1, i]) ** 2 * nis_d),
                math.exp((xd - fp[d + 2, i]) ** 2 * nis_d),
                math.exp((xd - fp[d + 3, i]) ** 2 * nis_d),
                math.exp((xd - fp[d + 4, i]) ** 2 * nis_d))
            t = T1_CENTROID
            num = (f0 * fp[t, i] + f1 * fp[t + 1, i] + f2 * fp[t + 2, i] + f3 * fp[t + 3, i]
                   + f4 * fp[t + 4, i])
            den = f0 + f1 + f2 + f3 + f4
            y = fp[T1_HULL, i] if den == 0.0 else num / den
            k_r[j * n + i] = fp[KR_SCALE + j, i] * y

@kernel
def _before(a, b):
    """a sorts before b: ascending, NaN last (NumPy's order)."""
    return a < b or (b != b and a == a)


@kernel
def km_rows(y_left, y_right, f_lower, f_upper, out):
    """km_type_reduction on rows (n, N): out (n, 2) = [y_l, y_r], each clamped to its hull.

    Per row and endpoint: the rules sorted by their endpoint (a stable insertion sort: N is
    small), then min over the switch points k = 0..N of Eq. 18, the first k sorted rules
    taking f_upper and the rest f_lower. num_k and den_k grow by one term per switch point
    (num_0 = sum f_lower ys, den_0 = sum f_lower); a candidate with den_k == 0 has all weights
    0, so 0/0 = NaN, which fmin skips. den_N == 0 (every f_upper 0: nothing fired) gives the
    smallest endpoint, the lower end of the hull.
    """
    n_rules = y_left.shape[1]
    order = np.empty(n_rules, np.int64)
    ys = np.empty(n_rules)
    for i in range(y_left.shape[0]):
        fl, fu = f_lower[i], f_upper[i]
        for end in range(2):
            v = y_left[i] if end == 0 else -y_right[i]
            for k in range(n_rules):
                x, at = v[k], k
                while at > 0 and _before(x, ys[at - 1]):
                    ys[at], order[at] = ys[at - 1], order[at - 1]
                    at -= 1
                ys[at], order[at] = x, k
            num = 0.0
            den = 0.0
            for k in range(n_rules):
                w = fl[order[k]]
                num += w * ys[k]
                den += w
            y = num / den
            for k in range(n_rules):
                d = fu[order[k]] - fl[order[k]]
                num += d * ys[k]
                den += d
                y = fmin(y, num / den)
            y = ys[0] if den == 0.0 else y
            lo, hi = ys[0], ys[n_rules - 1]
            y = lo if y < lo else (hi if y > hi else y)
            out[i, end] = y if end == 0 else -y
