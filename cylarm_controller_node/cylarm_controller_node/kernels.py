"""Compiled kernels of the control laws (Eq. 5-14) and the fuzzy reaching gain (Eq. 15-19).

One implementation used by everything: `laws.update` (batch 1 in the controller node, any batch
elsewhere) and the episode kernels of the tuner call `law` below for one arm at a time.

Parameters arrive packed (see fuzzy.prepare and laws.ControllerParams): a fuzzy row of
FUZZY_SIZE floats and a (CTRL_ROWS, 3) law block per parameter set, offsets named below.

The fuzzy gain of one joint costs 20 Gaussians (5 sets x 2 bounds x 2 inputs) and about 100
flops: Table 1 has the form set = ROW_PART[e_dot set] + COL_PART[e set] (tests check it), so
the merged firing of output set s, sum over rules with that consequent of f_de[row] f_e[col]
(Eq. 16), is sum over i + k = s of A_i B_k with A, B the grades summed over rows (columns) of
equal part: 9 products per bound instead of 25. Karnik-Mendel (ref. [19]) is then evaluated at
all 6 switch points of the 5 consequents through 0/1 rank masks precomputed per parameter set,
without gathers or branches on the data. km_rows is the general form (any N, sorted per call).
"""
from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from cylarm_common.dynamics_kernels import inverse
from cylarm_common.jit import kernel

# Fuzzy row layout (one parameter set).
E_SCALE, DE_SCALE, KR_HALF, KR_SCALE = 0, 3, 6, 9       # 3 each, per joint
E_CENTRES, DE_CENTRES = 12, 17                          # 5 each: -1, -c, 0, c, 1
NIS = 22          # -1 / (2 sigma^2): e lower, e upper, e_dot lower, e_dot upper
# Type reduction per endpoint (y_l from kr_lower, Eq. 18; y_r as -min of -kr_upper, Eq. 17):
# the 5 values in set order, then for switch points k = 1..5 a 0/1 mask per set (1: the set is
# among the k lowest-ranked, so it takes f_upper), then the smallest value (nothing fired).
YL, YL_MASK, YR, YR_MASK, HULL_L, HULL_R = 26, 31, 56, 61, 86, 87
T1_NIS, T1_CENTROID, T1_HULL = 88, 90, 95   # type-1 baseline: 2 widths, 5 centroids, fallback
FUZZY_SIZE = 96

# Law block rows (per joint columns).
KP, KI, KD, KR, INV_PHI, LIMIT, KP_KD, KI_KD, MODEL = range(9)
CTRL_ROWS = 9     # MODEL row: nominal [a, J13, m3] the law inverts (Eq. 8)

SMC, T1, IT2 = 0, 1, 2            # reaching gain kinds
SIGN, SAT, TANH = 0, 1, 2         # switching functions
U, E, E_DOT, S, K_R, U_EQ, U_R = range(7)   # rows of a law output (7, 3)
GRADES = 60       # Gaussians of an IT2 gain: 3 joints x (e, e_dot) x (lower, upper) x 5 sets


@kernel(inline=True)
def _merge(ge0, ge1, ge2, ge3, ge4, gd0, gd1, gd2, gd3, gd4):
    """Eq. 16 merged per output set from the grades of e (ge) and e_dot (gd) in NB..PB: the 5
    sums over rules with consequent s of f_de[row] f_e[col], as 9 products (Table 1 is additive)."""
    a0, a1, a2 = gd0 + gd4, gd1 + gd3, gd2        # e_dot rows of ROW_PART 0, 1, 2
    b0, b1, b2 = ge2, ge1 + ge3, ge0 + ge4        # e columns of COL_PART 0, 1, 2
    return (a0 * b0, a0 * b1 + a1 * b0, a0 * b2 + a1 * b1 + a2 * b0, a1 * b2 + a2 * b1,
            a2 * b2)


@kernel(inline=True)
def _merged_firing(fp, xe, xd, nis_e, nis_d):
    """Eq. 15-16 merged per output set, one bound (the type-1 baseline's call)."""
    ge0 = math.exp((xe - fp[E_CENTRES]) ** 2 * nis_e)
    ge1 = math.exp((xe - fp[E_CENTRES + 1]) ** 2 * nis_e)
    ge2 = math.exp((xe - fp[E_CENTRES + 2]) ** 2 * nis_e)
    ge3 = math.exp((xe - fp[E_CENTRES + 3]) ** 2 * nis_e)
    ge4 = math.exp((xe - fp[E_CENTRES + 4]) ** 2 * nis_e)
    gd0 = math.exp((xd - fp[DE_CENTRES]) ** 2 * nis_d)
    gd1 = math.exp((xd - fp[DE_CENTRES + 1]) ** 2 * nis_d)
    gd2 = math.exp((xd - fp[DE_CENTRES + 2]) ** 2 * nis_d)
    gd3 = math.exp((xd - fp[DE_CENTRES + 3]) ** 2 * nis_d)
    gd4 = math.exp((xd - fp[DE_CENTRES + 4]) ** 2 * nis_d)
    return _merge(ge0, ge1, ge2, ge3, ge4, gd0, gd1, gd2, gd3, gd4)


@intrinsic
def _float_from_bits(typingctx, bits):
    """The float64 whose IEEE 754 bit pattern is the int64 `bits` (a bitcast, no conversion)."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())
    return types.float64(types.int64), codegen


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


@kernel(inline=True)
def exp_nonpositive(x):
    """exp(x) for x <= 0 (or NaN) in plain arithmetic, so that a loop of them vectorises (the
    libm exp is a scalar call). x = k ln 2 + r with |r| <= ln 2 / 2, e^r by its Taylor series to
    r^13 (truncation below 1e-17 relative; Horner in fused multiply-adds), times 2^k built from
    its bits in two halves (so the subnormal range rounds once, as libm does). Within 1 ulp of
    math.exp: tests/test_fuzzy.py."""
    xc = x if x > -746.0 else -746.0          # exp(-746) rounds to 0; NaN also takes -746 here
    k = math.floor(xc * _LOG2E + 0.5)
    r = (xc - k * _LN2_HI) - k * _LN2_LO
    p = _EXP_TAYLOR[13]
    for n in range(12, -1, -1):      # Horner
        p = _fma(p, r, _EXP_TAYLOR[n])
    k1 = k >> 1
    y = p * _float_from_bits((k1 + 1023) << 52) * _float_from_bits((k - k1 + 1023) << 52)
    return y if x == x else x


@kernel
def exp_nonpositive_batch(x, out):
    """exp_nonpositive() element-wise on flat arrays (for the tests)."""
    for i in range(x.shape[0]):
        out[i] = exp_nonpositive(x[i])


@kernel(inline=True)
def fmin(a, b):
    """NumPy's fmin: the smaller, NaN only when both are NaN."""
    return b if (b < a or a != a) else a


@kernel
def min_over_switch_points(ys, ys_at, order, order_at, f_lower, f_upper, n):
    """min over k = 0..n of Eq. 18 with ys ascending: the first k rules take f_upper, rest f_lower.

    Sorted position i holds ys[ys_at + i] and rule order[order_at + i] (f_lower, f_upper are
    indexed by rule). num_k and den_k grow by one term per switch point
    (num_0 = sum f_lower ys, den_0 = sum f_lower); a candidate with den_k == 0 has all weights 0,
    so 0/0 = NaN, which fmin skips. den_n == 0 (every f_upper 0: nothing fired) gives the
    smallest ys, the lower end of the hull (km_type_reduction).
    """
    num = 0.0
    den = 0.0
    for i in range(n):
        w = f_lower[int(order[order_at + i])]
        num += w * ys[ys_at + i]
        den += w
    y = num / den
    for i in range(n):
        rule = int(order[order_at + i])
        d = f_upper[rule] - f_lower[rule]
        num += d * ys[ys_at + i]
        den += d
        y = fmin(y, num / den)
    return ys[ys_at] if den == 0.0 else y


@kernel(inline=True)
def _normalised(x, scale):
    """x / scale clipped to [-1, 1] (NaN stays NaN)."""
    v = x / scale
    return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)


@kernel(inline=True)
def _min_at_switch_points(fp, y_at, mask_at, hull, f_lower, f_upper):
    """Eq. 18 over the 5 merged sets, min over its 6 switch points, without branches or gathers.

    Switch point k gives f_upper to the k lowest-ranked sets and f_lower to the rest:
    num_k = sum_s f_lower_s y_s + sum_s mask_ks (f_upper_s - f_lower_s) y_s, likewise den_k.
    A candidate with den_k == 0 has all weights 0 (0/0 = NaN, which fmin skips); den_5 == 0
    means nothing fired, which gives `hull` (km_type_reduction).
    """
    l0, l1, l2, l3, l4 = f_lower
    u0, u1, u2, u3, u4 = f_upper
    y0, y1, y2, y3, y4 = fp[y_at], fp[y_at + 1], fp[y_at + 2], fp[y_at + 3], fp[y_at + 4]
    num0 = l0 * y0 + l1 * y1 + l2 * y2 + l3 * y3 + l4 * y4
    den0 = l0 + l1 + l2 + l3 + l4
    d0, d1, d2, d3, d4 = u0 - l0, u1 - l1, u2 - l2, u3 - l3, u4 - l4
    dy0, dy1, dy2, dy3, dy4 = d0 * y0, d1 * y1, d2 * y2, d3 * y3, d4 * y4
    y = num0 / den0
    den = den0
    for k in range(5):
        m = mask_at + 5 * k
        num = num0 + (fp[m] * dy0 + fp[m + 1] * dy1 + fp[m + 2] * dy2 + fp[m + 3] * dy3
                      + fp[m + 4] * dy4)
        den = den0 + (fp[m] * d0 + fp[m + 1] * d1 + fp[m + 2] * d2 + fp[m + 3] * d3
                      + fp[m + 4] * d4)
        y = fmin(y, num / den)
    return hull if den == 0.0 else y


@kernel(inline=True)
def _exponents(fp, j, e, e_dot, w):
    """Joint j's 20 Gaussian exponents -(x - m)^2 / (2 sigma^2) into w (GRADES layout)."""
    xe = _normalised(e, fp[E_SCALE + j])
    xd = _normalised(e_dot, fp[DE_SCALE + j])
    at = 20 * j
    for b in range(2):
        for s in range(5):
            w[at + 5 * b + s] = (xe - fp[E_CENTRES + s]) ** 2 * fp[NIS + b]
            w[at + 10 + 5 * b + s] = (xd - fp[DE_CENTRES + s]) ** 2 * fp[NIS + 2 + b]


@kernel(inline=True)
def _merged_at(w, at_e, at_d):
    return _merge(w[at_e], w[at_e + 1], w[at_e + 2], w[at_e + 3], w[at_e + 4],
                  w[at_d], w[at_d + 1], w[at_d + 2], w[at_d + 3], w[at_d + 4])


@kernel(inline=True)
def _reduced_at(fp, j, w):
    """(y_l, -y_r) of Eq. 18 and 17 for joint j from its grades in w."""
    at = 20 * j
    f_lower = _merged_at(w, at, at + 10)
    f_upper = _merged_at(w, at + 5, at + 15)
    return (_min_at_switch_points(fp, YL, YL_MASK, fp[HULL_L], f_lower, f_upper),
            _min_at_switch_points(fp, YR, YR_MASK, fp[HULL_R], f_lower, f_upper))


@kernel(inline=True)
def it2_reduced(fp, e0, e1, e2, ed0, ed1, ed2, w):
    """(y_l, -y_r) of Eq. 18 and 17 for the three joints, normalised; w: GRADES scratch floats.

    The 60 Gaussians of the three joints (GRADES layout: joint j, then e and e_dot, then the
    lower and upper width, then the 5 sets) are evaluated in one loop over w, which vectorises.
    """
    _exponents(fp, 0, e0, ed0, w)
    _exponents(fp, 1, e1, ed1, w)
    _exponents(fp, 2, e2, ed2, w)
    for i in range(GRADES):
        w[i] = exp_nonpositive(w[i])
    a0, b0 = _reduced_at(fp, 0, w)
    a1, b1 = _reduced_at(fp, 1, w)
    a2, b2 = _reduced_at(fp, 2, w)
    return a0, b0, a1, b1, a2, b2


@kernel(inline=True)
def t1_gain(fp, j, e, e_dot):
    """Type-1 gain of joint j: weighted average of the set centroids, fallback T1_HULL."""
    xe = _normalised(e, fp[E_SCALE + j])
    xd = _normalised(e_dot, fp[DE_SCALE + j])
    f0, f1, f2, f3, f4 = _merged_firing(fp, xe, xd, fp[T1_NIS], fp[T1_NIS + 1])
    c = T1_CENTROID
    num = f0 * fp[c] + f1 * fp[c + 1] + f2 * fp[c + 2] + f3 * fp[c + 3] + f4 * fp[c + 4]
    den = f0 + f1 + f2 + f3 + f4
    y = fp[T1_HULL] if den == 0.0 else num / den
    return fp[KR_SCALE + j] * y


@kernel
def t1_gains(fp, e0, e1, e2, ed0, ed1, ed2):
    """K_r of the three joints, type-1 fuzzy."""
    return t1_gain(fp, 0, e0, ed0), t1_gain(fp, 1, e1, ed1), t1_gain(fp, 2, e2, ed2)


@kernel
def it2_gains(fp, e0, e1, e2, ed0, ed1, ed2, w):
    """K_r of the three joints, IT2 fuzzy (Eq. 19)."""
    a0, b0, a1, b1, a2, b2 = it2_reduced(fp, e0, e1, e2, ed0, ed1, ed2, w)
    return (fp[KR_HALF] * (a0 - b0), fp[KR_HALF + 1] * (a1 - b1), fp[KR_HALF + 2] * (a2 - b2))


@kernel(inline=True)
def switch(S, kind, inv_phi):
    """sw(S): sign (Eq. 14), or the boundary layers sat(S/phi) and tanh(S/phi)."""
    if kind == SIGN:
        return 1.0 if S > 0.0 else (-1.0 if S < 0.0 else S)   # sign(NaN) is NaN
    v = S * inv_phi
    if kind == SAT:
        return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)
    return math.tanh(v)


@kernel(inline=True)
def equivalent(cp, g, e0, e1, e2, ed0, ed1, ed2, q, qd, r_ddot):
    """u_eq = M Kd^-1 (Kp e_dot + Ki e) + M qdd_d + C(q, qd) qd + G (Eq. 8, nominal model)."""
    v0 = cp[KP_KD, 0] * ed0 + cp[KI_KD, 0] * e0 + r_ddot[0]
    v1 = cp[KP_KD, 1] * ed1 + cp[KI_KD, 1] * e1 + r_ddot[1]
    v2 = cp[KP_KD, 2] * ed2 + cp[KI_KD, 2] * e2 + r_ddot[2]
    return inverse(v0, v1, v2, q[1], qd[0], qd[1], cp[MODEL, 0], cp[MODEL, 1], cp[MODEL, 2], g)


@kernel(inline=True)
def _sliding(cp, j, e, e_dot, k_r, z, dt, switching):
    """Joint j: advance z, then S (Eq. 5) and u_r = K_r sw(S) (Eq. 14)."""
    zj = z[j] + e * dt
    z[j] = zj
    s = cp[KP, j] * e + cp[KI, j] * zj + cp[KD, j] * e_dot
    return s, k_r * switch(s, switching, cp[INV_PHI, j])


@kernel(inline=True)
def _clip(u, lim):
    return -lim if u < -lim else (lim if u > lim else u)


@kernel(inline=True)
def law(cp, fp, kind, switching, g, z, dt, q, qd, r, r_dot, r_ddot, out, w):
    """One update of one arm (Eq. 5-14): z (3,) advances in place, out (7, 3) gets the rows
    U, E, E_DOT, S, K_R, U_EQ, U_R; w is GRADES scratch floats of the fuzzy gain."""
    e0, e1, e2 = r[0] - q[0], r[1] - q[1], r[2] - q[2]
    ed0, ed1, ed2 = r_dot[0] - qd[0], r_dot[1] - qd[1], r_dot[2] - qd[2]
    # The fuzzy gains are kept out of line, one function per kind: inlined into the law, their
    # code would slow the other kinds down as well.
    if kind == SMC:
        k0, k1, k2 = cp[KR, 0], cp[KR, 1], cp[KR, 2]
    elif kind == IT2:
        k0, k1, k2 = it2_gains(fp, e0, e1, e2, ed0, ed1, ed2, w)
    else:
        k0, k1, k2 = t1_gains(fp, e0, e1, e2, ed0, ed1, ed2)
    s0, ur0 = _sliding(cp, 0, e0, ed0, k0, z, dt, switching)
    s1, ur1 = _sliding(cp, 1, e1, ed1, k1, z, dt, switching)
    s2, ur2 = _sliding(cp, 2, e2, ed2, k2, z, dt, switching)
    ueq0, ueq1, ueq2 = equivalent(cp, g, e0, e1, e2, ed0, ed1, ed2, q, qd, r_ddot)
    out[U, 0] = _clip(ueq0 + ur0, cp[LIMIT, 0])
    out[U, 1] = _clip(ueq1 + ur1, cp[LIMIT, 1])
    out[U, 2] = _clip(ueq2 + ur2, cp[LIMIT, 2])
    out[E, 0], out[E, 1], out[E, 2] = e0, e1, e2
    out[E_DOT, 0], out[E_DOT, 1], out[E_DOT, 2] = ed0, ed1, ed2
    out[S, 0], out[S, 1], out[S, 2] = s0, s1, s2
    out[K_R, 0], out[K_R, 1], out[K_R, 2] = k0, k1, k2
    out[U_EQ, 0], out[U_EQ, 1], out[U_EQ, 2] = ueq0, ueq1, ueq2
    out[U_R, 0], out[U_R, 1], out[U_R, 2] = ur0, ur1, ur2


@kernel
def law_batch(cp, ci, fp, fi, kind, switching, g, z, dt, q, qd, r, r_dot, r_ddot, out):
    """law() for rows of (n, 3) arrays (out (n, 7, 3)); arm i uses cp[ci[i]] and fp[fi[i]]."""
    w = np.empty(GRADES)
    for i in range(z.shape[0]):
        law(cp[ci[i]], fp[fi[i]], kind, switching, g, z[i], dt, q[i], qd[i], r[i], r_dot[i],
            r_ddot[i], out[i], w)


@kernel
def sine_reference(t, c, out):
    """r, r_dot, r_ddot (rows of out (3, 3)) of r_j = c[0] + c[1] sin(c[2] t + c[3]) per joint."""
    for j in range(3):
        A, w = c[1, j], c[2, j]
        arg = w * t + c[3, j]
        s, co = math.sin(arg), math.cos(arg)
        out[0, j] = c[0, j] + A * s
        out[1, j] = A * w * co
        out[2, j] = -A * w * w * s


@kernel
def law_one(cp, fp, kind, switching, g, z, dt, q, qd, r, r_dot, r_ddot, out):
    """law() of a single arm with 1-D (3,) inputs (the controller node's call)."""
    law(cp[0], fp[0], kind, switching, g, z, dt, q, qd, r, r_dot, r_ddot, out, np.empty(GRADES))


@kernel
def equivalent_batch(cp, ci, g, e, e_dot, q, qd, r_ddot, out):
    """equivalent() for rows of (n, 3) arrays."""
    for i in range(e.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = equivalent(
            cp[ci[i]], g, e[i, 0], e[i, 1], e[i, 2], e_dot[i, 0], e_dot[i, 1], e_dot[i, 2], q[i],
            qd[i], r_ddot[i])


@kernel
def switch_batch(S, kind, inv_phi, out):
    """switch() element-wise on flat arrays (inv_phi of the same length)."""
    for i in range(S.shape[0]):
        out[i] = switch(S[i], kind, inv_phi[i])


@kernel
def it2_batch(fp, fi, e, e_dot, out):
    """Rows (n, 3) of e, e_dot -> out (n, 2, 3): y_l and -y_r per joint (Eq. 17-18)."""
    w = np.empty(GRADES)
    for i in range(e.shape[0]):
        (out[i, 0, 0], out[i, 1, 0], out[i, 0, 1], out[i, 1, 1], out[i, 0, 2],
         out[i, 1, 2]) = it2_reduced(fp[fi[i]], e[i, 0], e[i, 1], e[i, 2], e_dot[i, 0],
                                     e_dot[i, 1], e_dot[i, 2], w)


@kernel
def t1_batch(fp, fi, e, e_dot, out):
    """Rows (n, 3) of e, e_dot -> type-1 gains out (n, 3)."""
    for i in range(e.shape[0]):
        for j in range(3):
            out[i, j] = t1_gain(fp[fi[i]], j, e[i, j], e_dot[i, j])


@kernel
def km_rows(y_left, y_right, f_lower, f_upper, out):
    """km_type_reduction on rows (n, N): out (n, 2) = [y_l, y_r], each clamped to its hull."""
    n_rules = y_left.shape[1]
    ys = np.empty(n_rules)
    for i in range(y_left.shape[0]):
        for end in range(2):
            v = y_left[i] if end == 0 else -y_right[i]
            order = np.argsort(v, kind='mergesort')
            for k in range(n_rules):
                ys[k] = v[order[k]]
            y = min_over_switch_points(ys, 0, order, 0, f_lower[i], f_upper[i], n_rules)
            lo, hi = ys[0], ys[n_rules - 1]
            y = lo if y < lo else (hi if y > hi else y)
            out[i, end] = y if end == 0 else -y
