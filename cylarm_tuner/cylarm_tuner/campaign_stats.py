"""Statistics over the seeds of a campaign: summaries, rank tests with effect sizes, verdicts.

Paired by seed (the variants of one seed share the WOA seed and the random scenarios): the
Wilcoxon signed-rank test (``scipy.stats.wilcoxon``, two-sided, zero differences dropped) with
the matched-pairs rank-biserial correlation r = (W+ - W-) / (W+ + W-) of the differences
d = a - b (ranks of |d|, ties averaged). Unpaired (seed sets that differ): the Mann-Whitney U
test (``scipy.stats.mannwhitneyu``, two-sided) with r = 2 U_a / (n_a n_b) - 1. In both r lies in
[-1, 1] and r < 0 means a tends to be LOWER than b (lower cost is better): r = -1 when every
paired difference (every cross pair) is negative.

Where a paired test cannot decide, ``seeds_to_decide`` says how many seeds would: the smallest n
at which the same test on n differences drawn from the observed ones (a bootstrap) rejects at
alpha with 80 % probability.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

ALPHA = 0.05
POWER = 0.8       # the chance of a decision that ``seeds_to_decide`` asks for
MAX_SEEDS = 1000  # beyond this many seeds a campaign is out of reach: "no sample we could run"


def _sps():
    """scipy.stats, imported by the first test that needs it: its import is half of the
    report's, whose --help, refusals and early stops need none of it."""
    from scipy import stats
    return stats


def describe(x) -> dict:
    """n, median, mean, std (sample, ddof = 1; 0 for one value), worst (max), best (min)."""
    x = np.asarray(x, dtype=float)
    return {'n': int(x.size), 'median': float(np.median(x)), 'mean': float(np.mean(x)),
            'std': float(np.std(x, ddof=1)) if x.size > 1 else 0.0,
            'worst': float(np.max(x)), 'best': float(np.min(x))}


def rank_biserial_paired(a, b) -> float:
    """Matched-pairs rank-biserial correlation of d = a - b (zero differences dropped)."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    d = d[d != 0]
    if d.size == 0:
        return 0.0
    ranks = _sps().rankdata(np.abs(d))
    w_plus, w_minus = ranks[d > 0].sum(), ranks[d < 0].sum()
    return float((w_plus - w_minus) / (w_plus + w_minus))


def rank_biserial_unpaired(a, b) -> float:
    """2 U_a / (n_a n_b) - 1, U_a = #(a_i > b_j) + #(a_i = b_j) / 2."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    u = np.sum(a[:, None] > b[None, :]) + 0.5 * np.sum(a[:, None] == b[None, :])
    return float(2.0 * u / (a.size * b.size) - 1.0)


@dataclass(frozen=True)
class Comparison:
    """a against b: the test, its p value, the effect size r and the median difference."""

    a: str
    b: str
    n: int  # pairs (paired) or n_a + n_b (unpaired)
    test: str
    statistic: float
    p: float
    r: float  # rank-biserial; < 0: a lower than b
    median_difference: float  # median of a - b (paired) or median(a) - median(b)

    def as_dict(self) -> dict:
        return asdict(self)


def paired(a_name: str, a, b_name: str, b) -> Comparison:
    """Wilcoxon signed-rank on the pairs (a_i, b_i)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 1 or a.size < 1:
        raise ValueError(f'paired samples of equal length needed, got {a.shape} and {b.shape}')
    d = a - b
    if np.all(d == 0):  # scipy refuses; nothing to tell apart
        stat, p = 0.0, 1.0
    else:
        res = _sps().wilcoxon(a, b, zero_method='wilcox', alternative='two-sided')
        stat, p = float(res.statistic), float(res.pvalue)
    return Comparison(a_name, b_name, int(a.size), 'Wilcoxon signed-rank, paired by seed',
                      stat, p, rank_biserial_paired(a, b), float(np.median(d)))


def unpaired(a_name: str, a, b_name: str, b) -> Comparison:
    """Mann-Whitney U of two independent samples."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    res = _sps().mannwhitneyu(a, b, alternative='two-sided')
    return Comparison(a_name, b_name, int(a.size + b.size), 'Mann-Whitney U, unpaired',
                      float(res.statistic), float(res.pvalue), rank_biserial_unpaired(a, b),
                      float(np.median(a) - np.median(b)))


def compare(a_name: str, a_by_seed: dict, b_name: str, b_by_seed: dict) -> Comparison:
    """Paired on the seeds both have when they have the same seeds, else unpaired."""
    if set(a_by_seed) == set(b_by_seed):
        seeds = sorted(a_by_seed)
        return paired(a_name, [a_by_seed[s] for s in seeds], b_name, [b_by_seed[s] for s in seeds])
    return unpaired(a_name, list(a_by_seed.values()), b_name, list(b_by_seed.values()))


def verdict(c: Comparison, alpha: float = ALPHA) -> str:
    """'yes' (a significantly lower), 'no: ... higher' (significantly higher) or 'no: not
    significant at n = ...', with the numbers."""
    nums = (f'{c.test}, n = {c.n}, median difference {c.median_difference:+.4g}, '
            f'p = {c.p:.3g}, r = {c.r:+.2f}')
    if c.p < alpha and c.r < 0:
        return f'yes: {c.a} is lower than {c.b} ({nums})'
    if c.p < alpha and c.r > 0:
        return f'no: {c.a} is higher than {c.b}, significantly ({nums})'
    return f'no: the difference is not significant at n = {c.n}, alpha = {alpha:g} ({nums})'


def _wilcoxon_p_normal(d: np.ndarray) -> np.ndarray:
    """Two-sided p of the signed-rank test for each row of d (draws, n), zero differences
    dropped, by the normal approximation with the tie correction (what scipy.stats.wilcoxon
    uses for samples with ties, and a bootstrap sample always has them); vectorised because
    the power search below runs it on thousands of samples."""
    nz = d != 0
    n = nz.sum(axis=1).astype(float)
    a = np.where(nz, np.abs(d), np.inf)          # zeros rank last and are left out of W+
    ranks = _sps().rankdata(a, axis=1)
    w_plus = np.where(nz & (d > 0), ranks, 0.0).sum(axis=1)
    mean = n * (n + 1) / 4
    # tie correction: sum over tie groups of (t^3 - t) / 48, zeros excluded
    srt = np.sort(a, axis=1)
    var = n * (n + 1) * (2 * n + 1) / 24
    for row in range(d.shape[0]):
        _, t = np.unique(srt[row, :int(n[row])], return_counts=True)
        var[row] -= np.sum(t ** 3 - t) / 48
    with np.errstate(divide='ignore', invalid='ignore'):
        z = (w_plus - mean) / np.sqrt(var)
    p = 2 * _sps().norm.sf(np.abs(z))
    return np.where(var > 0, p, 1.0)


def power(d, n: int, alpha: float = ALPHA, draws: int = 400, seed: int = 0) -> float:
    """The share of `draws` samples of n differences drawn with replacement from d (seeded)
    on which the paired two-sided test rejects at alpha."""
    d = np.asarray(d, dtype=float)
    sample = d[np.random.default_rng(seed).integers(0, d.size, size=(draws, n))]
    return float(np.mean(_wilcoxon_p_normal(sample) < alpha))


def seeds_to_decide(a, b, alpha: float = ALPHA, want: float = POWER,
                    n_max: int = MAX_SEEDS, draws: int = 400, seed: int = 0) -> int | None:
    """How many seeds a paired comparison of a and b needs to be decided: the smallest n (a
    doubling search from len(a), then bisection) at which `power` of the observed differences
    reaches `want`; None when n_max seeds do not (differences centred on zero, or all zero).
    The same draws (one seed) serve every n, so that the search sees a smooth power curve."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    if d.size < 2 or np.all(d == 0):
        return None
    lo, hi = 1, max(d.size, 2)
    while power(d, hi, alpha, draws, seed) < want:
        if hi >= n_max:
            return None
        lo, hi = hi, min(2 * hi, n_max)
    while hi - lo > 1:                            # power(lo) < want <= power(hi)
        mid = (lo + hi) // 2
        if power(d, mid, alpha, draws, seed) >= want:
            hi = mid
        else:
            lo = mid
    return hi


def _sample_clause(n: int | None, pairs: int) -> str:
    if n is None:
        return (f'no sample up to {MAX_SEEDS} seeds would decide it at {POWER:.0%} power: the '
                'differences are centred on zero')
    return (f'about {n} seeds would decide it at {POWER:.0%} power (a bootstrap of these '
            f'{pairs} differences)')


def undecided(c: Comparison, a, b, alpha: float = ALPHA) -> str:
    """For a paired comparison that is not significant: what sample would decide it, one
    clause; '' for a decided or an unpaired one."""
    if c.p < alpha or not c.test.startswith('Wilcoxon'):
        return ''
    return _sample_clause(seeds_to_decide(a, b, alpha), len(a))


def judge(a_name: str, a_by_seed: dict, b_name: str, b_by_seed: dict) -> dict:
    """compare() and its verdict, with what sample would decide it when it is not decided:
    {'comparison': Comparison.as_dict(), 'verdict': str, 'seeds_to_decide': int | None}."""
    c = compare(a_name, a_by_seed, b_name, b_by_seed)
    out = {'comparison': c.as_dict(), 'verdict': verdict(c), 'seeds_to_decide': None}
    if c.test.startswith('Wilcoxon') and c.p >= ALPHA:
        seeds = sorted(a_by_seed)
        a, b = [a_by_seed[s] for s in seeds], [b_by_seed[s] for s in seeds]
        out['seeds_to_decide'] = n = seeds_to_decide(a, b)
        out['verdict'] += '; ' + _sample_clause(n, len(a))   # one power search, not two
    return out
