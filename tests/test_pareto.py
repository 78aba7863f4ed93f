"""Pareto fronts and hypervolume (cylarm_tuner.pareto) against brute force."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from cylarm_tuner import pareto


def dominated_by_brute_force(p) -> np.ndarray:
    """O(n^2): point i is dominated if some j is <= on both objectives and < on one."""
    return np.array([any(np.all(q <= r) and np.any(q < r) for q in p) for r in p])


def union_area(points, ref) -> float:
    """The area of the union of the boxes [x, ref_x] x [y, ref_y], by coordinate compression:
    every cell of the grid of all coordinates is inside the union or not."""
    p = [(x, y) for x, y in points if x < ref[0] and y < ref[1]]
    xs = sorted({x for x, _ in p} | {ref[0]})
    ys = sorted({y for _, y in p} | {ref[1]})
    area = 0.0
    for (x0, x1), (y0, y1) in itertools.product(zip(xs, xs[1:]), zip(ys, ys[1:])):
        if any(x <= x0 and y <= y0 for x, y in p):
            area += (x1 - x0) * (y1 - y0)
    return area


@pytest.mark.parametrize('seed', range(30))
def test_nondominated_and_hypervolume_equal_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 40))
    # half the sets on a coarse integer grid: ties on one objective and repeated points
    p = rng.integers(0, 6, (n, 2)).astype(float) if seed % 2 else rng.random((n, 2))
    np.testing.assert_array_equal(pareto.nondominated(p), ~dominated_by_brute_force(p))
    ref = p.max(axis=0) + rng.uniform(0.0, 1.0, 2)
    assert pareto.hypervolume(p, ref) == pytest.approx(union_area(p.tolist(), ref), rel=1e-12)
    f = pareto.front(p)
    assert np.all(np.diff(f[:, 0]) > 0) and np.all(np.diff(f[:, 1]) < 0)
    assert {tuple(r) for r in f} == {tuple(r) for r in p[~dominated_by_brute_force(p)]}


def test_hypervolume_of_simple_sets():
    assert pareto.hypervolume([[1.0, 2.0]], [3.0, 5.0]) == 2.0 * 3.0
    # two boxes 2x1 and 1x2 overlapping in a 1x1 square
    assert pareto.hypervolume([[1.0, 2.0], [2.0, 1.0]], [3.0, 3.0]) == 3.0
    assert pareto.hypervolume([[4.0, 0.0], [0.0, 4.0]], [3.0, 3.0]) == 0.0  # outside the box
    assert pareto.hypervolume([[1.0, 1.0], [2.0, 2.0]], [3.0, 3.0]) == 4.0  # dominated: nothing


def test_a_dominated_point_changes_nothing_and_a_better_one_raises_it():
    rng = np.random.default_rng(40)
    p = rng.random((12, 2))
    ref = np.array([1.5, 1.5])
    base = pareto.hypervolume(p, ref)
    worse = p[pareto.nondominated(p)][0] + [0.01, 0.0]
    assert pareto.hypervolume(np.vstack([p, worse]), ref) == pytest.approx(base, rel=1e-15)
    better = p[pareto.nondominated(p)][0] - [0.01, 0.01]
    assert pareto.hypervolume(np.vstack([p, better]), ref) > base


def test_the_reference_point_lies_beyond_every_front():
    fronts = [np.array([[0.1, 3.0], [0.2, 2.0]]), np.array([[0.15, 2.5], [0.4, 1.0]])]
    ref = pareto.reference_point(fronts)
    all_points = np.vstack(fronts)
    assert np.all(ref > all_points.max(axis=0))
    np.testing.assert_allclose(ref, [0.4 + 0.1 * 0.3, 3.0 + 0.1 * 2.0])
    # every point of every front then counts: each adds area
    for f in fronts:
        for k in range(len(f)):
            assert pareto.hypervolume(f, ref) > pareto.hypervolume(np.delete(f, k, 0), ref)


@pytest.mark.parametrize('bad, match', [
    (np.ones((3, 1)), 'points of 2 objectives'),          # one objective
    (np.ones((3, 3)), 'points of 2 objectives'),
    (np.ones(4), 'points of 2 objectives'),
    ([[0.1, np.nan], [0.2, 0.3]], r'non-finite objective values in rows \[0\]'),
    ([[0.1, 0.2], [np.inf, 0.3]], r'rows \[1\]'),
])
def test_bad_points_are_refused_with_the_reason(bad, match):
    with pytest.raises(ValueError, match=match):
        pareto.nondominated(bad)
    with pytest.raises(ValueError, match=match):
        pareto.hypervolume(bad, [1.0, 1.0])


def test_a_bad_reference_point_is_refused():
    for ref in ([1.0], [1.0, np.nan], [[1.0, 2.0]]):
        with pytest.raises(ValueError, match='reference point'):
            pareto.hypervolume([[0.1, 0.2]], ref)
