"""Compiled kernels of the control laws (Eq. 5-14) and the fuzzy reaching gain (Eq. 15-19).

One implementation used by everything: `laws.update` (batch 1 in the controller node, any batch
elsewhere) and the episode kernels of the tuner call `law` below for one arm at a time.

Parameters arrive packed (see fuzzy.prepare and laws.ControllerParams): a fuzzy row of
FUZZY_SIZE floats and a (CTRL_ROWS, 3) law block per parameter set, offsets named below.

The fuzzy gain of one joint costs 20 Gaussians (5 sets x 2 bounds x 2 inputs) and about 100
flops: Table 1 has the form set = ROW_PART[e_dot set] + COL_PART[e set] (fuzzy.py checks it), so
the merged firing of output set s, sum over rules with that consequent of f_de[row] f_e[col]
(Eq. 16), is sum over i + k = s of A_i B_k with A, B the grades summed over rows (columns) of
equal part: 9 products per bound instead of 25. Karnik-Mendel (ref. [19]) is then evaluated at
all 6 switch points of the 5 sorted consequents, without branches on the data.
"""
from __future__ import annotations

import math

import numpy as np

from cylarm_sim_node.dynamics_kernels import inverse
from cylarm_sim_node.jit import kernel

# Fuzzy row layout (one parameter set).
E_SCALE, DE_SCALE, KR_HALF, KR_SCALE = 0, 3, 6, 9       # 3 each, per joint
E_CENTRES, DE_CENTRES = 12, 17                          # 5 each: -1, -c, 0, c, 1
NIS = 22          # -1 / (2 sigma^2): e lower, e upper, e_dot lower, e_dot upper
YL_SORTED, YL_ORDER = 26, 31    # kr_lower ascending and the set of each position (Eq. 18)
YR_SORTED, YR_ORDER = 36, 41    # -kr_upper ascending and its sets (Eq. 17 mirrored)
T1_NIS, T1_CENTROID, T1_HULL = 46, 48, 53   # type-1 baseline: 2 widths, 5 centroids, fallback
FUZZY_SIZE = 54

# Law block rows (per joint columns).
KP, KI, KD, KR, INV_PHI, LIMIT, KP_KD, KI_KD, MODEL = range(9)
CTRL_ROWS = 9     # MODEL row: nominal [a, J13, m3] the law inverts (Eq. 8)

SMC, T1, IT2 = 0, 1, 2            # reaching gain kinds
SIGN, SAT, TANH = 0, 1, 2         # switching functions
U, E, E_DOT, S, K_R, U_EQ, U_R = range(7)   # rows of a law output (7, 3)


@kernel(inline=True)
def _merged_firing(fp, xe, xd, nis_e, nis_d):
    """Eq. 15-16 merged per output set: the 5 sums over rules with consequent s of the firing."""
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
    a0, a1, a2 = gd0 + gd4, gd1 + gd3, gd2        # e_dot rows of ROW_PART 0, 1, 2
    b0, b1, b2 = ge2, ge1 + ge3, ge0 + ge4        # e columns of COL_PART 0, 1, 2
    return (a0 * b0, a0 * b1 + a1 * b0, a0 * b2 + a1 * b1 + a2 * b0, a1 * b2 + a2 * b1,
            a2 * b2)


@kernel(inline=True)
def fmin(a, b):
    """NumPy's fmin: the smaller, NaN only when both are NaN."""
    return b if (b < a or a != a) else a


@kernel(inline=True)
def min_over_switch_points(ys, ys_at, order, order_at, f_lower, f_upper, n):
    """min over k = 0..n of Eq. 18 with ys ascending: the first k rules take f_upper, rest f_lower.

    Sorted position i holds ys[ys_at + i] and rule order[order_at + i] (f_lower, f_upper are
    indexed by rule; arrays or tuples). num_k and den_k grow by one term per switch point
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
def it2_reduced(fp, j, e, e_dot):
    """(y_l, -y_r) of Eq. 18 and 17 for joint j, normalised."""
    xe = _normalised(e, fp[E_SCALE + j])
    xd = _normalised(e_dot, fp[DE_SCALE + j])
    f_lower = _merged_firing(fp, xe, xd, fp[NIS], fp[NIS + 2])
    f_upper = _merged_firing(fp, xe, xd, fp[NIS + 1], fp[NIS + 3])
    y_l = min_over_switch_points(fp, YL_SORTED, fp, YL_ORDER, f_lower, f_upper, 5)
    y_r_neg = min_over_switch_points(fp, YR_SORTED, fp, YR_ORDER, f_lower, f_upper, 5)
    return y_l, y_r_neg


@kernel(inline=True)
def t1_gain(fp, j, e, e_dot):
    """Type-1 gain of joint j: weighted average of the set centroids, fallback T1_HULL."""
    xe = _normalised(e, fp[E_SCALE + j])
    xd = _normalised(e_dot, fp[DE_SCALE + j])
    f = _merged_firing(fp, xe, xd, fp[T1_NIS], fp[T1_NIS + 1])
    num = 0.0
    den = 0.0
    for s in range(5):
        num += f[s] * fp[T1_CENTROID + s]
        den += f[s]
    y = fp[T1_HULL] if den == 0.0 else num / den
    return fp[KR_SCALE + j] * y


@kernel(inline=True)
def reaching_gain(fp, kind, j, kr, e, e_dot):
    """K_r of joint j: constant (smc), type-1 fuzzy, or IT2 fuzzy (Eq. 19)."""
    if kind == SMC:
        return kr
    if kind == T1:
        return t1_gain(fp, j, e, e_dot)
    y_l, y_r_neg = it2_reduced(fp, j, e, e_dot)
    return fp[KR_HALF + j] * (y_l - y_r_neg)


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
def law(cp, fp, kind, switching, g, z, dt, q, qd, r, r_dot, r_ddot, out):
    """One update of one arm (Eq. 5-14): z (3,) advances in place, out (7, 3) gets the rows
    U, E, E_DOT, S, K_R, U_EQ, U_R."""
    for j in range(3):
        e = r[j] - q[j]
        e_dot = r_dot[j] - qd[j]
        zj = z[j] + e * dt
        z[j] = zj
        s = cp[KP, j] * e + cp[KI, j] * zj + cp[KD, j] * e_dot           # Eq. 5
        k_r = reaching_gain(fp, kind, j, cp[KR, j], e, e_dot)
        out[E, j] = e
        out[E_DOT, j] = e_dot
        out[S, j] = s
        out[K_R, j] = k_r
        out[U_R, j] = k_r * switch(s, switching, cp[INV_PHI, j])            # Eq. 14
    u_eq = equivalent(cp, g, out[E, 0], out[E, 1], out[E, 2], out[E_DOT, 0], out[E_DOT, 1],
                      out[E_DOT, 2], q, qd, r_ddot)
    for j in range(3):
        lim = cp[LIMIT, j]
        out[U_EQ, j] = u_eq[j]
        u = u_eq[j] + out[U_R, j]
        out[U, j] = -lim if u < -lim else (lim if u > lim else u)


@kernel
def law_batch(cp, ci, fp, fi, kind, switching, g, z, dt, q, qd, r, r_dot, r_ddot, out):
    """law() for rows of (n, 3) arrays (out (n, 7, 3)); arm i uses cp[ci[i]] and fp[fi[i]]."""
    for i in range(z.shape[0]):
        law(cp[ci[i]], fp[fi[i]], kind, switching, g, z[i], dt, q[i], qd[i], r[i], r_dot[i],
            r_ddot[i], out[i])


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
    law(cp[0], fp[0], kind, switching, g, z, dt, q, qd, r, r_dot, r_ddot, out)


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
    for i in range(e.shape[0]):
        for j in range(3):
            out[i, 0, j], out[i, 1, j] = it2_reduced(fp[fi[i]], j, e[i, j], e_dot[i, j])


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
