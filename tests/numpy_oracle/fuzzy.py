"""REFERENCE ORACLE, used only by the tests (tests/test_equality.py): the plain NumPy IT2 fuzzy
gain (Eq. 15-19), as the package ran it before its compiled kernels. The kernels must reproduce
it to 1e-12; data classes and validation are the package's own.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cylarm_controller_node.fuzzy import (N_RULES, N_SETS, RULE_TO_SET, FuzzyParams, _check,
                                          params_batch_shape, set_centres)


def _best_switch(num: np.ndarray, den: np.ndarray, hull: np.ndarray) -> np.ndarray:
    """Min over switch points (last axis) of num/den; `hull` where nothing fired.

    A candidate with den == 0 has all its weights 0, hence num == 0 exactly: 0/0 = NaN, which
    fmin skips. The last switch point weighs every rule by f_upper, so den[..., -1] == 0 means
    nothing fired at all. A NaN that reaches every candidate (a NaN e or e_dot in it2_gain) still
    gives NaN: fmin over all-NaN is NaN, and the nothing-fired test is False for NaN.
    """
    with np.errstate(invalid='ignore', divide='ignore'):
        y = np.fmin.reduce(num / den, axis=-1)
    return np.where(den[..., -1] == 0.0, hull, y)


def _min_over_switch_points(ys, f_lower, f_upper):
    """y = min_k of Eq. 18 with ys sorted ascending: the first k rules take f_upper, rest f_lower.

    All N + 1 switch points k = 0..N at once: with d = f_upper - f_lower >= 0,
    num_k = sum(f_lower ys) + sum_{i<k} d_i ys_i and den_k = sum(f_lower) + sum_{i<k} d_i, one
    cumulative sum each (the k = 0 term leads). Every weight is non-negative, so den_k == 0
    exactly when all weights of candidate k are 0.
    """
    d = f_upper - f_lower
    num = np.concatenate((np.sum(f_lower * ys, axis=-1, keepdims=True), d * ys), axis=-1)
    den = np.concatenate((np.sum(f_lower, axis=-1, keepdims=True), d), axis=-1)
    y = _best_switch(np.cumsum(num, axis=-1), np.cumsum(den, axis=-1), ys[..., 0])
    # A weighted average lies within [min ys, max ys]; clamping removes the rounding at the ends
    # (N = 1 returns the consequent exactly).
    return np.minimum(np.maximum(y, ys[..., 0]), ys[..., -1])


def km_type_reduction(y_left, y_right, f_lower, f_upper):
    """Eq. 17-18 at every Karnik-Mendel switch point (fuzzy.km_type_reduction documents it)."""
    arrays = [np.asarray(a, dtype=float) for a in (y_left, y_right, f_lower, f_upper)]
    if any(a.shape != arrays[0].shape for a in arrays):
        arrays = np.broadcast_arrays(*arrays)
    y_left, y_right, f_lower, f_upper = arrays
    if y_left.ndim == 0 or y_left.shape[-1] == 0:
        raise ValueError('km_type_reduction needs at least one rule on the last axis')
    # y_r = -min(-y_right) (Eq. 17 mirrored into the form of Eq. 18), so both endpoints share one
    # sort and one cumulative sum. Each endpoint set gets its own order.
    ys = np.concatenate((y_left[None], -y_right[None]))
    order = ys.argsort(axis=-1)
    ys.sort(axis=-1)   # equals the gather by `order` (tied values are equal)
    # One gather for both firing bounds, each in both endpoint orders: (2 bound, 2, ..., N).
    f = np.concatenate((f_lower[None, None], f_upper[None, None]))
    fl, fu = np.take_along_axis(f, order[None], axis=-1)
    y = _min_over_switch_points(ys, fl, fu)
    y_l, y_r = y[0], -y[1]
    # Mathematically y_l <= y_r; the two sums run in different orders, so enforce it to the ulp.
    return np.minimum(y_l, y_r), np.maximum(y_l, y_r)


# ----------------------------------------------------------------------------------------------
# Membership (interval type-2 Gaussian sets with uncertain standard deviation)
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class PreparedFuzzy:
    """Per-parameter-set constants for `it2_gain` / `t1_gain`; build it with `prepare`.

    Shapes use the parameter batch P. Rows of `switch_matrix` index (bound, rule) =
    (lower | upper firing) x 25 rules; columns index (endpoint, num | den, switch point k):
    endpoint 0 is y_l, endpoint 1 is -y_r (Eq. 17 mirrored), k = 0..5 over the sorted sets.
    """

    params: FuzzyParams
    batch_shape: tuple
    scale: np.ndarray           # P + (2, 3): E and DE
    centres: np.ndarray         # P + (2, 1, 1, 5): input, joint, bound, set
    neg_inv_2s2: np.ndarray     # P + (2, 1, 2, 1): -1 / (2 sigma^2), lower and upper
    switch_matrix: np.ndarray   # P + (50, 24)
    hull: np.ndarray            # P + (1, 2): min kr_lower, -max kr_upper (nothing fired)
    kr_half: np.ndarray         # P + (3,): kr_scale / 2 (Eq. 19)
    kr_scale: np.ndarray        # P + (3,)
    t1_neg_inv_2s2: np.ndarray  # P + (2, 1, 1): type-1 sets, sigma = mean of the two
    t1_matrix: np.ndarray       # P + (25, 2): rule centroid and 1 (numerator, denominator)
    t1_hull: np.ndarray         # P + (1,): midpoint of the centroid range (nothing fired)


def _switch_columns(v: np.ndarray) -> np.ndarray:
    """(num | den) weights per set and switch point: P + (2 bound, 5 set, 2, 6 k).

    With the sets ranked by v ascending, switch point k gives the k lowest-ranked sets f_upper
    and the rest f_lower (the form of Eq. 18). Rank ties break by index: any order is valid.
    """
    rank = np.argsort(np.argsort(v, axis=-1), axis=-1)
    upper = (rank[..., :, None] < np.arange(N_SETS + 1)).astype(float)   # P + (5, 6)
    lower = 1.0 - upper
    v = v[..., :, None]
    return np.stack((np.stack((lower * v, lower), axis=-2),
                     np.stack((upper * v, upper), axis=-2)), axis=-4)


def prepare(params: FuzzyParams) -> PreparedFuzzy:
    """Validate `params` and precompute everything that does not depend on (e, e_dot).

    The output sets take five distinct centroid intervals, so the 25 rule firings enter type
    reduction only through RULE_TO_SET (exact). Each endpoint set is ranked once here, and the
    ranking, the merge and every switch point's numerator and denominator are folded into one
    (50, 24) matrix: a call then needs one exp, one outer product and one matmul.
    """
    p = params
    _check(p)
    P = params_batch_shape(p)

    def b(a, tail=()):
        return np.broadcast_to(a, P + tail)

    scale = np.stack((b(p.e_scale, (3,)), b(p.de_scale, (3,))), axis=-2)
    centres = np.stack((set_centres(b(p.e_c)), set_centres(b(p.de_c))), axis=-2)
    sigma = np.stack((np.stack((b(p.e_sigma_lower), b(p.e_sigma_upper)), axis=-1),
                      np.stack((b(p.de_sigma_lower), b(p.de_sigma_upper)), axis=-1)), axis=-2)
    kr_lower, kr_upper = b(p.kr_lower, (N_SETS,)), b(p.kr_upper, (N_SETS,))

    # Endpoint 0: y_l from kr_lower (Eq. 18); endpoint 1: -y_r from -kr_upper (Eq. 17 mirrored).
    cols = np.stack((_switch_columns(kr_lower), _switch_columns(-kr_upper)), axis=-5)
    per_rule = np.einsum('rj,...ebjnk->...brenk', RULE_TO_SET, cols)   # P + (2, 25, 2, 2, 6)
    switch_matrix = per_rule.reshape(P + (2 * N_RULES, 4 * (N_SETS + 1)))
    hull = np.stack((kr_lower.min(-1), -kr_upper.max(-1)), axis=-1)[..., None, :]

    kr_mid = 0.5 * (kr_lower + kr_upper)
    t1_matrix = RULE_TO_SET @ np.stack((kr_mid, np.ones_like(kr_mid)), axis=-1)
    t1_sigma = sigma.mean(axis=-1)
    kr_scale = b(p.kr_scale, (3,))
    return PreparedFuzzy(
        params=p, batch_shape=P, scale=scale,
        centres=centres[..., :, None, None, :],
        neg_inv_2s2=(-0.5 / sigma ** 2)[..., :, None, :, None],
        switch_matrix=switch_matrix, hull=hull,
        kr_half=0.5 * kr_scale, kr_scale=kr_scale,
        t1_neg_inv_2s2=(-0.5 / t1_sigma ** 2)[..., :, None, None],
        t1_matrix=t1_matrix,
        t1_hull=(0.5 * (kr_mid.min(-1) + kr_mid.max(-1)))[..., None])


# ----------------------------------------------------------------------------------------------
# Gains
# ----------------------------------------------------------------------------------------------

def _normalised(prep: PreparedFuzzy, e, e_dot) -> np.ndarray:
    """(..., 2, 3): [e / E, e_dot / DE] clipped to [-1, 1] (inputs beyond the scale saturate).

    Division rather than a reciprocal product so that e == E maps to exactly 1.
    """
    e, e_dot = np.asarray(e, dtype=float), np.asarray(e_dot, dtype=float)
    if e.shape != e_dot.shape:
        e, e_dot = np.broadcast_arrays(e, e_dot)
    x = np.concatenate((e[..., None, :], e_dot[..., None, :]), axis=-2) / prep.scale
    return np.minimum(np.maximum(x, -1.0, out=x), 1.0, out=x)


def _outer_firing(grades: np.ndarray, rule_axes: int = 1) -> np.ndarray:
    """Eq. 16: product of the e_dot grade (rule row) and the e grade (rule column).

    grades is (..., input, joint, bound, set); the result merges the last `rule_axes` + 1 axes of
    (..., joint, bound, e_dot set, e set), so rule l = 5 * e_dot set + e set.
    """
    f = grades[..., 1, :, :, :, None] * grades[..., 0, :, :, None, :]
    return f.reshape(f.shape[:-1 - rule_axes] + (math.prod(f.shape[-1 - rule_axes:]),))


def firing_interval(prep: PreparedFuzzy, e, e_dot):
    """Eq. 15-16: (f_lower, f_upper), each (..., 3, 25), rule l = 5 * e_dot set + e set."""
    x = _normalised(prep, e, e_dot)
    grades = np.exp((x[..., None, None] - prep.centres) ** 2 * prep.neg_inv_2s2)
    f = _outer_firing(grades, 1)                                # (..., 3, 2, 25)
    return f[..., 0, :], f[..., 1, :]


def _it2_reduced(prep: PreparedFuzzy, e, e_dot) -> np.ndarray:
    """(..., 3, 2): [y_l, -y_r] of Eq. 18 and 17 for each joint (normalised output)."""
    x = _normalised(prep, e, e_dot)
    # One exp for every grade: (..., input, joint, bound, set).
    grades = np.exp((x[..., None, None] - prep.centres) ** 2 * prep.neg_inv_2s2)
    f = _outer_firing(grades, 2)                                # (..., 3, 2 bound x 25)
    # Merge into the 5 output sets and form every switch point's num and den in one matmul.
    nd = f @ prep.switch_matrix
    nd = nd.reshape(nd.shape[:-1] + (2, 2, N_SETS + 1))
    return _best_switch(nd[..., 0, :], nd[..., 1, :], prep.hull)


def it2_gain(prep: PreparedFuzzy, e, e_dot) -> np.ndarray:
    """IT2 fuzzy reaching gain K_r (..., 3) in effort units (Eq. 15-19).

    e = q_d - q and e_dot per joint, shape P + (3,) or broadcastable. If nothing fires (only
    possible when a grade underflows), type reduction returns the hull of the output centroids
    (see km_type_reduction), i.e. K_r = kr_scale (min kr_lower + max kr_upper) / 2.
    """
    y = _it2_reduced(prep, e, e_dot)
    return prep.kr_half * (y[..., 0] - y[..., 1])   # Eq. 19: (y_l + y_r) / 2


def it2_gain_detail(prep: PreparedFuzzy, e, e_dot):
    """(K_r, y_l, y_r): the gain of Eq. 19 and the normalised type-reduced interval (Eq. 17-18)."""
    y = _it2_reduced(prep, e, e_dot)
    y_l, y_r = y[..., 0], -y[..., 1]
    return prep.kr_half * (y_l + y_r), np.minimum(y_l, y_r), np.maximum(y_l, y_r)


def t1_gain(prep: PreparedFuzzy, e, e_dot) -> np.ndarray:
    """Type-1 counterpart of `it2_gain` (a baseline; the paper has none), shape (..., 3).

    Same rules and centres, Gaussian sets with sigma = (sigma_lower + sigma_upper) / 2, output
    centroids (kr_lower + kr_upper) / 2, weighted average defuzzification: km_type_reduction with
    f_lower == f_upper and y_left == y_right. Nothing fired gives the midpoint of the centroid
    range, the type-1 image of the IT2 policy.
    """
    x = _normalised(prep, e, e_dot)
    grades = np.exp((x[..., None] - prep.centres[..., 0, :]) ** 2 * prep.t1_neg_inv_2s2)
    f = grades[..., 1, :, :, None] * grades[..., 0, :, None, :]
    nd = f.reshape(f.shape[:-2] + (N_RULES,)) @ prep.t1_matrix       # (..., 3, 2)
    num, den = nd[..., 0], nd[..., 1]
    with np.errstate(invalid='ignore', divide='ignore'):
        y = np.where(den == 0.0, prep.t1_hull, num / den)
    return prep.kr_scale * y
