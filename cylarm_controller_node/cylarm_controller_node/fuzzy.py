"""Interval type-2 fuzzy reaching gain K_r(e, e_dot) (paper Sec. 3.2, Eq. 15-19, Table 1).

Per joint, the inputs e and e_dot are normalised by scales E and DE and clipped to [-1, 1]. Each
input has five interval type-2 Gaussian sets NB, N, ZE, P, PB with certain centres
{-1, -c, 0, c, 1} and an uncertain standard deviation in [sigma_lower, sigma_upper]. The 25
rules of Table 1 map (e_dot set, e set) to one of five output sets VS, S, M, B, VB, whose
interval centroids are [kr_lower_j, kr_upper_j] (normalised; K_r = kr_scale * output).

    firing interval  F^l = [f_lower^l, f_upper^l]                                     (Eq. 15)
    f_lower^l = mu_lower_e * mu_lower_de,  f_upper^l = mu_upper_e * mu_upper_de       (Eq. 16)
    y_r = max over f^l in F^l of sum f^l y_right^l / sum f^l                          (Eq. 17)
    y_l = min over f^l in F^l of sum f^l y_left^l / sum f^l                           (Eq. 18)
    K_r = kr_scale * (y_l + y_r) / 2                                                  (Eq. 19)

As printed, Eq. 17 and 18 have the same form (f_lower with the right endpoint over the first
rules, f_upper with the left endpoint over the rest), which is the standard formula for neither
endpoint. Implemented is the centre-of-sets type reduction they abbreviate, with the switch
points of Karnik-Mendel (ref. [19]): for y_l the L rules with the smallest y_left take f_upper
and the rest f_lower; for y_r the R rules with the smallest y_right take f_lower and the rest
f_upper.

Batch-first: a parameter batch P (possibly ()) leads every parameter array, and inputs of shape
P + (3,) (or broadcastable) give gains of that shape. `prepare` does all per-parameter-set work
once (in NumPy); the gains and the type reduction then run in the compiled kernels of
fuzzy_kernels.py, the one implementation the laws, the nodes and the tuner share.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cylarm_common import lanes
from cylarm_common.arrays import floats
from cylarm_common.lanes import batch_index

from . import fuzzy_kernels as K

INPUT_SET_NAMES = ('NB', 'N', 'ZE', 'P', 'PB')
OUTPUT_SET_NAMES = ('VS', 'S', 'M', 'B', 'VB')

#: Table 1: rows are the e_dot set (NB..PB), columns the e set (NB..PB), values the output set
#: index into OUTPUT_SET_NAMES. Rule l = 5 * row + column.
RULE_TABLE = np.array([
    [2, 1, 0, 1, 2],   # e_dot NB:  M  S VS  S  M
    [3, 2, 1, 2, 3],   # e_dot N:   B  M  S  M  B
    [4, 3, 2, 3, 4],   # e_dot ZE: VB  B  M  B VB
    [3, 2, 1, 2, 3],   # e_dot P:   B  M  S  M  B
    [2, 1, 0, 1, 2],   # e_dot PB:  M  S VS  S  M
], dtype=int)
RULE_TABLE.flags.writeable = False

N_SETS = 5
N_RULES = N_SETS * N_SETS

#: (25, 5) one-hot map from rule to output set. Rules sharing a consequent can be merged in
#: centre-of-sets type reduction (their firings add), so sums over 25 rules become sums over 5.
RULE_TO_SET = (RULE_TABLE.reshape(-1, 1) == np.arange(N_SETS)).astype(float)
RULE_TO_SET.flags.writeable = False

#: Table 1 is additive: set = ROW_PART[e_dot set] + COL_PART[e set]. The kernels merge the 25
#: firings into the 5 output sets with 9 products per bound because of it (fuzzy_kernels.py).
ROW_PART = np.array([0, 1, 2, 1, 0])
COL_PART = np.array([2, 1, 0, 1, 2])

# ----------------------------------------------------------------------------------------------
# Type reduction (Eq. 17-18)
# ----------------------------------------------------------------------------------------------

def km_type_reduction(y_left, y_right, f_lower, f_upper):
    """Centre-of-sets type reduction of an interval type-2 system (Eq. 17-18), exactly.

    Rule i has consequent interval [y_left_i, y_right_i] and firing interval
    [f_lower_i, f_upper_i] with 0 <= f_lower_i <= f_upper_i. Returns

        y_l = min over w_i in [f_lower_i, f_upper_i] of sum(w_i y_left_i) / sum(w_i)   (Eq. 18)
        y_r = max over w_i in [f_lower_i, f_upper_i] of sum(w_i y_right_i) / sum(w_i)  (Eq. 17)

    The rule axis is the last one; leading axes of the four inputs broadcast. Any signs, ties and
    endpoint orders are allowed: each endpoint set is sorted on its own, and every switch point
    of the Karnik-Mendel form is evaluated (y_r as -min of -y_right, the form of Eq. 18), so the
    result is exact to rounding (no iteration).

    Policy when nothing fired (all f_upper == 0 along the rule axis): the hull
    [min y_left, max y_right]. No firing carries no information about the weights, so the
    output is as uncertain as the consequents allow; it is also the exact result for
    f_lower = 0 and any equal f_upper > 0, hence the limit of firing that vanishes that way.
    Finite inputs never give NaN (they must be finite; not checked, for speed).
    """
    arrays = [np.asarray(a, dtype=float) for a in (y_left, y_right, f_lower, f_upper)]
    shape = arrays[0].shape
    if any(a.shape != shape for a in arrays):
        shape = np.broadcast_shapes(*(a.shape for a in arrays))
    if len(shape) == 0 or shape[-1] == 0:
        raise ValueError('km_type_reduction needs at least one rule on the last axis')
    rows = [a.reshape(-1, shape[-1]) if a.shape == shape and a.flags.c_contiguous
            else np.ascontiguousarray(np.broadcast_to(a, shape)).reshape(-1, shape[-1])
            for a in arrays]
    out = np.empty((rows[0].shape[0], 2))
    K.km_rows(*rows, out)
    y_l, y_r = out[:, 0].reshape(shape[:-1]), out[:, 1].reshape(shape[:-1])
    # Mathematically y_l <= y_r; the two sums run in different orders, so enforce it to the ulp.
    return np.minimum(y_l, y_r), np.maximum(y_l, y_r)

# ----------------------------------------------------------------------------------------------
# Membership (interval type-2 Gaussian sets with uncertain standard deviation)
# ----------------------------------------------------------------------------------------------

def set_centres(c) -> np.ndarray:
    """Centres (..., 5) of NB, N, ZE, P, PB: {-1, -c, 0, c, 1} for c in (0, 1)."""
    c = np.asarray(c, dtype=float)
    one = np.ones_like(c)
    return np.stack((-one, -c, np.zeros_like(c), c, one), axis=-1)


def it2_gaussian_grades(x, c, sigma_lower, sigma_upper):
    """Lower and upper grades (..., 5) of x in the five sets (the footprint of uncertainty).

    mu_lower = exp(-(x - m)^2 / (2 sigma_lower^2)) <= mu_upper = exp(-(x - m)^2 / (2 sigma_upper^2))
    for sigma_lower <= sigma_upper: same centre m, uncertain width.
    """
    x = np.asarray(x, dtype=float)[..., None]
    z = (x - set_centres(c)) ** 2
    s_l = np.asarray(sigma_lower, dtype=float)[..., None]
    s_u = np.asarray(sigma_upper, dtype=float)[..., None]
    return np.exp(-z / (2.0 * s_l ** 2)), np.exp(-z / (2.0 * s_u ** 2))


# ----------------------------------------------------------------------------------------------
# Parameters
# ----------------------------------------------------------------------------------------------


# eq=False: element-wise array fields make the generated __eq__/__hash__ meaningless.
@dataclass(frozen=True, eq=False)
class FuzzyParams:
    """Shape parameters of the IT2 fuzzy gain; a leading batch shape P is shared (broadcast).

    e_n = clip(e / e_scale, -1, 1), likewise e_dot with de_scale; K_r = kr_scale * output.
    The e sets have centres {-1, -e_c, 0, e_c, 1} and widths [e_sigma_lower, e_sigma_upper]
    (same for e_dot with de_*). kr_lower / kr_upper are the interval centroids of VS..VB.
    """

    e_scale: np.ndarray        # (..., 3) E per joint (rad or m)
    de_scale: np.ndarray       # (..., 3) DE per joint (rad/s or m/s)
    kr_scale: np.ndarray       # (..., 3) effort units per normalised output (N m or N)
    e_c: np.ndarray            # (...,)
    e_sigma_lower: np.ndarray  # (...,)
    e_sigma_upper: np.ndarray  # (...,)
    de_c: np.ndarray           # (...,)
    de_sigma_lower: np.ndarray  # (...,)
    de_sigma_upper: np.ndarray  # (...,)
    kr_lower: np.ndarray       # (..., 5) left endpoints, normalised, >= 0
    kr_upper: np.ndarray       # (..., 5) right endpoints

    def __post_init__(self):
        for name in self.__dataclass_fields__:
            object.__setattr__(self, name, floats(getattr(self, name)))


def _check(params: FuzzyParams) -> None:
    """Raise ValueError unless the parameters define valid IT2 sets and a gain K_r >= 0."""
    p = params
    shapes = {'e_scale': 3, 'de_scale': 3, 'kr_scale': 3, 'kr_lower': N_SETS, 'kr_upper': N_SETS}
    for name, n in shapes.items():
        a = getattr(p, name)
        if a.ndim == 0 or a.shape[-1] != n:
            raise ValueError(f'{name} must have last axis of length {n}, got shape {a.shape}')
    conditions = [
        (all(np.all(np.isfinite(getattr(p, f))) for f in p.__dataclass_fields__),
         'all parameters must be finite'),
        (np.all(p.e_scale > 0) and np.all(p.de_scale > 0) and np.all(p.kr_scale > 0),
         'e_scale, de_scale and kr_scale must be > 0'),
        (np.all((p.e_c > 0) & (p.e_c < 1)) and np.all((p.de_c > 0) & (p.de_c < 1)),
         'e_c and de_c must lie in (0, 1)'),
        (np.all((0 < p.e_sigma_lower) & (p.e_sigma_lower <= p.e_sigma_upper)),
         'need 0 < e_sigma_lower <= e_sigma_upper'),
        (np.all((0 < p.de_sigma_lower) & (p.de_sigma_lower <= p.de_sigma_upper)),
         'need 0 < de_sigma_lower <= de_sigma_upper'),
        (np.all((0 <= p.kr_lower) & (p.kr_lower <= p.kr_upper)),
         'need 0 <= kr_lower <= kr_upper (a reaching gain must be >= 0)'),
    ]
    for ok, message in conditions:
        if not ok:
            raise ValueError(message)


def params_batch_shape(p: FuzzyParams) -> tuple:
    """The parameter batch P shared (broadcast) by the fields of `p`."""
    return np.broadcast_shapes(
        p.e_scale.shape[:-1], p.de_scale.shape[:-1], p.kr_scale.shape[:-1],
        p.kr_lower.shape[:-1], p.kr_upper.shape[:-1], p.e_c.shape, p.de_c.shape,
        p.e_sigma_lower.shape, p.e_sigma_upper.shape, p.de_sigma_lower.shape,
        p.de_sigma_upper.shape)


@dataclass(frozen=True, eq=False)
class PreparedFuzzy:
    """Per-parameter-set constants of the fuzzy gain; build it with `prepare`.

    `packed` (P + (FUZZY_SIZE,)) is what the kernels read, laid out as fuzzy_kernels.py names.
    """

    params: FuzzyParams
    batch_shape: tuple
    packed: np.ndarray

    @property
    def kr_scale(self) -> np.ndarray:
        return self.packed[..., K.KR_SCALE:K.KR_SCALE + 3]


def prepare(params: FuzzyParams) -> PreparedFuzzy:
    """Validate `params` and precompute everything that does not depend on (e, e_dot).

    Per parameter set: the input scales, the set centres, -1 / (2 sigma^2) of every width, each
    endpoint set of the output centroids sorted once with the set at each sorted position (so a
    gain evaluates every Karnik-Mendel switch point directly), and the type-1 constants.
    """
    p = params
    _check(p)
    P = params_batch_shape(p)

    def b(a, tail=()):
        return np.broadcast_to(a, P + tail)

    kr_lower, kr_upper = b(p.kr_lower, (N_SETS,)), b(p.kr_upper, (N_SETS,))
    sigma = np.stack((b(p.e_sigma_lower), b(p.e_sigma_upper),
                      b(p.de_sigma_lower), b(p.de_sigma_upper)), axis=-1)
    kr_mid = 0.5 * (kr_lower + kr_upper)
    t1_sigma = np.stack(((sigma[..., 0] + sigma[..., 1]) / 2, (sigma[..., 2] + sigma[..., 3]) / 2),
                        axis=-1)
    pk = np.empty(P + (K.FUZZY_SIZE,))
    pk[..., K.E_SCALE:K.E_SCALE + 3] = b(p.e_scale, (3,))
    pk[..., K.DE_SCALE:K.DE_SCALE + 3] = b(p.de_scale, (3,))
    pk[..., K.KR_HALF:K.KR_HALF + 3] = 0.5 * b(p.kr_scale, (3,))
    pk[..., K.KR_SCALE:K.KR_SCALE + 3] = b(p.kr_scale, (3,))
    pk[..., K.E_CENTRES:K.E_CENTRES + 5] = set_centres(b(p.e_c))
    pk[..., K.DE_CENTRES:K.DE_CENTRES + 5] = set_centres(b(p.de_c))
    pk[..., K.NIS:K.NIS + 4] = -0.5 / sigma ** 2
    # Endpoint y_l from kr_lower (Eq. 18); y_r as -min of -kr_upper (Eq. 17 mirrored). Switch
    # point k gives f_upper to the k lowest-ranked sets; ranks of ties follow the set order (any
    # order of tied sets gives the same minimum).
    for ys, at, mask_at, hull_at in ((kr_lower, K.YL, K.YL_MASK, K.HULL_L),
                                     (-kr_upper, K.YR, K.YR_MASK, K.HULL_R)):
        rank = np.argsort(np.argsort(ys, axis=-1, kind='stable'), axis=-1, kind='stable')
        mask = rank[..., None, :] < np.arange(1, N_SETS + 1)[:, None]      # P + (5 k, 5 set)
        pk[..., at:at + N_SETS] = ys
        pk[..., mask_at:mask_at + N_SETS * N_SETS] = mask.reshape(P + (-1,))
        pk[..., hull_at] = ys.min(axis=-1)
    pk[..., K.T1_NIS:K.T1_NIS + 2] = -0.5 / t1_sigma ** 2
    pk[..., K.T1_CENTROID:K.T1_CENTROID + 5] = kr_mid
    pk[..., K.T1_HULL] = 0.5 * (kr_mid.min(-1) + kr_mid.max(-1))
    return PreparedFuzzy(params=p, batch_shape=P, packed=pk)


# ----------------------------------------------------------------------------------------------
# Gains
# ----------------------------------------------------------------------------------------------

def _lanes(prep: PreparedFuzzy, e, e_dot):
    """(shape, fuzzy columns (FUZZY_SIZE, n), e lanes (3n,), e_dot lanes (3n,)) of broadcast
    inputs, in the kernels' layout (cylarm_common/lanes.py)."""
    e, e_dot = np.asarray(e, dtype=float), np.asarray(e_dot, dtype=float)
    shape = np.broadcast_shapes(e.shape, e_dot.shape, prep.batch_shape + (3,))
    fp = lanes.columns(packed_rows(prep), batch_index(prep.batch_shape, shape[:-1]))
    return (shape, fp, lanes.joints(np.broadcast_to(e, shape)),
            lanes.joints(np.broadcast_to(e_dot, shape)))


def packed_rows(prep: PreparedFuzzy) -> np.ndarray:
    return prep.packed.reshape(-1, K.FUZZY_SIZE)


def _it2_reduced(prep: PreparedFuzzy, e, e_dot):
    """(y_l, -y_r, shape) of Eq. 18 and 17 for each joint (normalised output)."""
    shape, fp, e, e_dot = _lanes(prep, e, e_dot)
    out = np.empty((2, e.shape[0]))
    K.it2_reduced(fp, e, e_dot, out, np.empty(K.IT2_WORK * fp.shape[1]))
    n = fp.shape[1]
    return lanes.arms(out[0], n).reshape(shape), lanes.arms(out[1], n).reshape(shape)


def it2_gain(prep: PreparedFuzzy, e, e_dot) -> np.ndarray:
    """IT2 fuzzy reaching gain K_r (..., 3) in effort units (Eq. 15-19).

    e = q_d - q and e_dot per joint, shape P + (3,) or broadcastable. If nothing fires (only
    possible when a grade underflows), type reduction returns the hull of the output centroids
    (see km_type_reduction), i.e. K_r = kr_scale (min kr_lower + max kr_upper) / 2.
    """
    y_l, y_r_neg = _it2_reduced(prep, e, e_dot)
    return prep.packed[..., K.KR_HALF:K.KR_HALF + 3] * (y_l - y_r_neg)   # Eq. 19


def it2_gain_detail(prep: PreparedFuzzy, e, e_dot):
    """(K_r, y_l, y_r): the gain of Eq. 19 and the normalised type-reduced interval (Eq. 17-18)."""
    y_l, y_r_neg = _it2_reduced(prep, e, e_dot)
    y_r = -y_r_neg
    k_r = prep.packed[..., K.KR_HALF:K.KR_HALF + 3] * (y_l + y_r)
    return k_r, np.minimum(y_l, y_r), np.maximum(y_l, y_r)


def t1_gain(prep: PreparedFuzzy, e, e_dot) -> np.ndarray:
    """Type-1 counterpart of `it2_gain` (a baseline; the paper has none), shape (..., 3).

    Same rules and centres, Gaussian sets with sigma = (sigma_lower + sigma_upper) / 2, output
    centroids (kr_lower + kr_upper) / 2, weighted average defuzzification: km_type_reduction with
    f_lower == f_upper and y_left == y_right. Nothing fired gives the midpoint of the centroid
    range, the type-1 image of the IT2 policy.
    """
    shape, fp, e, e_dot = _lanes(prep, e, e_dot)
    out = np.empty(e.shape)
    K.t1_gains(fp, e, e_dot, out)
    return lanes.arms(out, fp.shape[1]).reshape(shape)
