"""Pareto fronts of two objectives, both minimised (steady-state tracking error and chattering),
and the hypervolume that compares them.

A front is the set of points no other point beats on both objectives. Its hypervolume against a
reference point R is the area of the objective plane that the front dominates and R bounds: the
larger, the better the trade-off, and any point that improves the front raises it. Fronts are
comparable by hypervolume only against the same R, so the report fixes one R per scenario for
all variants (``reference_point``).
"""
from __future__ import annotations

import numpy as np

#: How far the reference point lies beyond the worst point of all fronts of a scenario, as a
#: fraction of each objective's range (so that the extreme points of every front count).
REFERENCE_MARGIN = 0.1


def _points(points) -> np.ndarray:
    """(n, 2) finite floats, or ValueError naming what is wrong."""
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f'a Pareto front needs points of 2 objectives, got shape {p.shape}')
    if not np.all(np.isfinite(p)):
        raise ValueError(f'non-finite objective values in rows '
                         f'{np.flatnonzero(~np.isfinite(p).all(axis=1)).tolist()}')
    return p


def nondominated(points) -> np.ndarray:
    """Mask of the points that no other point dominates (<= on both objectives, < on one).

    Equal points do not dominate each other: both are kept."""
    p = _points(points)
    order = np.lexsort((p[:, 1], p[:, 0]))      # by the first objective, then the second
    keep = np.zeros(len(p), dtype=bool)
    best_y, best_x = np.inf, np.nan
    for i in order:
        x, y = p[i]
        # Everything seen before has x' <= x; it dominates p[i] if y' < y, or y' == y with
        # x' < x. The best y so far, and the x where it was reached, decide both.
        if y < best_y or (y == best_y and x == best_x):
            keep[i] = True
            best_y, best_x = y, x
    return keep


def front(points) -> np.ndarray:
    """The nondominated points, sorted by the first objective (the second then descends)."""
    p = _points(points)
    f = np.unique(p[nondominated(p)], axis=0)
    return f[np.argsort(f[:, 0], kind='stable')]


def hypervolume(points, reference) -> float:
    """The area that `points` dominate within the box below `reference` (both minimised).

    Points not strictly below the reference on both objectives add nothing."""
    ref = np.asarray(reference, dtype=float)
    if ref.shape != (2,) or not np.all(np.isfinite(ref)):
        raise ValueError(f'the reference point must be 2 finite numbers, got {reference!r}')
    p = _points(points)
    p = p[(p[:, 0] < ref[0]) & (p[:, 1] < ref[1])]
    if not len(p):
        return 0.0
    f = front(p)
    right = np.append(f[1:, 0], ref[0])         # each point's slab ends where the next begins
    return float(np.sum((right - f[:, 0]) * (ref[1] - f[:, 1])))


def reference_point(fronts, margin: float = REFERENCE_MARGIN) -> np.ndarray:
    """One reference point for a set of fronts (all variants and seeds of one scenario): the
    worst value of each objective over all their points, plus `margin` of its range."""
    p = np.concatenate([_points(f) for f in fronts])
    lo, hi = p.min(axis=0), p.max(axis=0)
    span = np.where(hi > lo, hi - lo, np.maximum(np.abs(hi), 1.0))
    return hi + margin * span
