"""Tests for cylarm_tuner.woa: faithfulness to the released WOA (docs/design.md §5),
seeded statistical bands, bounds/evaluation contract, non-finite costs, checkpoint/resume.

Statistical bands were measured with this implementation (seeds 0..6 unless noted) and agree
with what a faithful port of the released code reaches on these benchmarks (sphere ~1e-77,
Rosenbrock ~27.9, sphere shifted to 25 in raw coordinates ~60).
"""
import json
import math

import numpy as np
import pytest

from cylarm_tuner.woa import woa
from cylarm_tuner.woa_state import (
    WOAInterrupted,
    WOAResult,
    WOAState,
    result_from_state,
    state_from_dict,
    state_to_dict,
)

SEEDS = range(7)


def sphere(X):
    return np.sum(X * X, axis=1)


def shifted_sphere(X):
    return np.sum((X - 25.0) ** 2, axis=1)


def rosenbrock(X):
    return np.sum(100.0 * (X[:, 1:] - X[:, :-1] ** 2) ** 2 + (X[:, :-1] - 1.0) ** 2, axis=1)


def box(d, half):
    return -half * np.ones(d), half * np.ones(d)


def json_round_trip(state):
    return state_from_dict(json.loads(json.dumps(state_to_dict(state), allow_nan=False)))


def assert_same_result(r, ref):
    assert np.array_equal(r.best_x, ref.best_x)
    assert r.best_cost == ref.best_cost
    assert np.array_equal(r.history, ref.history)
    assert r.evaluations == ref.evaluations
    assert np.array_equal(r.state.positions, ref.state.positions)
    assert r.state.rng_state == ref.state.rng_state


# ------------------------------------------------------------------------------------------
# faithfulness: a literal port of the sequential loop (scalar, per agent, per dimension, in
# place), with the documented random-draw order, must agree bit for bit with the vectorised one


def reference_woa(objective, lower, upper, population, iterations, seed, coordinates):
    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    dim = lower.size
    rng = np.random.default_rng(seed)
    u = rng.random((population, dim))
    centre, half = 0.5 * (lower + upper), 0.5 * (upper - lower)
    Z = {'unit': u.copy(), 'centred': 2.0 * u - 1.0,
         'raw': lower + u * (upper - lower)}[coordinates]
    lo, hi = {'unit': (np.zeros(dim), np.ones(dim)), 'centred': (-np.ones(dim), np.ones(dim)),
              'raw': (lower, upper)}[coordinates]
    to_x = {'unit': lambda z: np.clip(lower + z * (upper - lower), lower, upper),
            'centred': lambda z: np.clip(centre + z * half, lower, upper),
            'raw': lambda z: z.copy()}[coordinates]
    leader = [0.0] * dim
    leader_cost = math.inf
    history = []
    T = iterations
    for t in range(T):
        for i in range(population):
            for j in range(dim):
                Z[i, j] = min(max(Z[i, j], lo[j]), hi[j])
        X = to_x(Z)
        f = np.asarray(objective(X), float)
        for i in range(population):
            fi = f[i] if math.isfinite(f[i]) else math.inf
            if fi < leader_cost:
                leader_cost = float(fi)
                leader = [float(v) for v in Z[i]]
        history.append(leader_cost)
        a = 2.0 - t * (2.0 / T)
        a2 = -1.0 + t * (-1.0 / T)
        draws = rng.random((population, 4))
        A = [2.0 * a * float(draws[i, 0]) - a for i in range(population)]
        n_explore = sum(1 for i in range(population) if draws[i, 3] < 0.5 and abs(A[i]) >= 1.0)
        K = rng.integers(0, population, size=(n_explore, dim)) if n_explore else None
        row = 0
        for i in range(population):
            r2, rl, p = (float(v) for v in draws[i, 1:])
            C = 2.0 * r2
            b = 1.0
            l = (a2 - 1.0) * rl + 1.0  # noqa: E741 (the paper's l, Eq. 24)
            explore = p < 0.5 and abs(A[i]) >= 1.0
            for j in range(dim):
                if p < 0.5:
                    if abs(A[i]) >= 1.0:
                        k = int(K[row, j])
                        xr = float(Z[k, j])  # the current (in place) population
                        Z[i, j] = xr - A[i] * abs(C * xr - float(Z[i, j]))
                    else:
                        Z[i, j] = leader[j] - A[i] * abs(C * leader[j] - float(Z[i, j]))
                else:
                    d = abs(leader[j] - float(Z[i, j]))
                    Z[i, j] = d * math.exp(b * l) * math.cos(2.0 * math.pi * l) + leader[j]
            row += explore
    return np.array(leader), leader_cost, np.array(history), Z


@pytest.mark.parametrize("coordinates", ["centred", "unit", "raw"])
@pytest.mark.parametrize("population,dim", [(5, 3), (12, 6)])
def test_matches_literal_sequential_loop(coordinates, population, dim):
    lower = np.linspace(-3.0, 1.0, dim)
    upper = lower + np.linspace(0.5, 7.0, dim)
    target = lower + 0.3 * (upper - lower)

    def obj(X):
        return np.sum((X - target) ** 2, axis=1) + 0.1 * np.sum(np.cos(5 * X), axis=1)

    T = 60
    lead, cost, hist, Z = reference_woa(obj, lower, upper, population, T, 7, coordinates)
    r = woa(obj, lower, upper, population, T, seed=7, coordinates=coordinates)
    assert np.array_equal(r.state.leader, lead)
    assert r.best_cost == cost
    assert np.array_equal(r.history, hist)
    assert np.array_equal(r.state.positions, Z)


# ------------------------------------------------------------------------------------------
# seeded statistical behaviour (30 agents, 500 iterations, 30-D)


def test_sphere_raw_coordinates_band():
    lo, hi = box(30, 100.0)
    costs = [woa(sphere, lo, hi, 30, 500, s, coordinates='raw').best_cost for s in SEEDS]
    med = float(np.median(costs))
    # measured: median 3.3e-78 (5.2e-86 .. 3.2e-73); a faithful port: ~1e-77
    assert med < 1e-60
    assert max(costs) < 1e-50


def test_shifted_sphere_origin_bias():
    """WOA is biased toward the origin of its search coordinates: the encircling and search
    moves use D = |C X* - X| (Eq. 20, 26), which does not vanish as X -> X* unless X* = 0, so
    only the decay of a shrinks the steps. Measured medians over seeds 0..6:
      optimum 25 in [-100, 100]:  unit 28.1 (6.3 .. 65.3),
                                  raw = centred (symmetric box) 58.8 (28.0 .. 100.3).
    Neither coordinate system makes an off-origin optimum reachable to 1e-10; they only change
    where the bias points."""
    lo, hi = box(30, 100.0)
    unit = [woa(shifted_sphere, lo, hi, 30, 500, s, coordinates='unit').best_cost for s in SEEDS]
    raw = [woa(shifted_sphere, lo, hi, 30, 500, s, coordinates='raw').best_cost for s in SEEDS]
    med_unit, med_raw = float(np.median(unit)), float(np.median(raw))
    assert 1.0 < med_unit < 100.0
    assert 20.0 < med_raw < 120.0
    # best is still vastly better than the initial population (~ 30 * 3400 per agent)
    assert max(unit) < 1e3 and max(raw) < 1e3


def test_sphere_unit_coordinates_lose_origin_advantage():
    """The same sphere (optimum at the box centre) searched in [0, 1] coordinates: the
    optimum is no longer at the search origin, and the 1e-77 collapses to O(100)
    (measured seeds 0..2: 200, 321, 1.6)."""
    lo, hi = box(30, 100.0)
    costs = [woa(sphere, lo, hi, 30, 500, s, coordinates='unit').best_cost for s in range(3)]
    assert float(np.median(costs)) > 1.0


def test_centred_coordinates_find_the_box_centre():
    """Centred coordinates put the search origin at the centre of the box: on a symmetric box
    they are the raw coordinates, so the sphere band of raw holds (default coordinates)."""
    lo, hi = box(30, 100.0)
    costs = [woa(sphere, lo, hi, 30, 500, s).best_cost for s in range(3)]
    assert float(np.median(costs)) < 1e-60


def test_optimum_off_the_lower_corner_centred_beats_unit():
    """A 30-D sphere with its optimum at 10 on [0, 100]: raw and unit coordinates both have
    their origin on the lower corner (0), centred coordinates at 50. Measured medians over seeds
    0..6: unit 41.8, raw 41.8, centred 0.417."""
    lo, hi = np.zeros(30), np.full(30, 100.0)

    def shifted10(X):
        return np.sum((X - 10.0) ** 2, axis=1)

    centred = [woa(shifted10, lo, hi, 30, 500, s).best_cost for s in SEEDS]
    unit = [woa(shifted10, lo, hi, 30, 500, s, coordinates='unit').best_cost for s in SEEDS]
    assert float(np.median(centred)) < 5.0
    assert float(np.median(unit)) > 10.0
    assert float(np.median(centred)) < 0.1 * float(np.median(unit))


def test_rosenbrock_raw_band():
    lo, hi = box(30, 30.0)
    costs = [woa(rosenbrock, lo, hi, 30, 500, s, coordinates='raw').best_cost for s in range(5)]
    med = float(np.median(costs))
    # measured: median 27.50 (27.32 .. 27.87); a faithful port: ~27.9
    assert 1.0 < med < 29.5


# ------------------------------------------------------------------------------------------
# contract


def test_deterministic_and_seed_dependent():
    lo, hi = box(5, 40.0)
    r1 = woa(shifted_sphere, lo, hi, 10, 50, seed=3)
    r2 = woa(shifted_sphere, lo, hi, 10, 50, seed=3)
    r3 = woa(shifted_sphere, lo, hi, 10, 50, seed=4)
    assert_same_result(r1, r2)
    assert not np.array_equal(r1.best_x, r3.best_x)
    assert not np.array_equal(r1.history, r3.history)


def test_result_fields_history_and_best():
    lo, hi = np.array([-5.0, 0.0, 2.0, -1.0]), np.array([5.0, 3.0, 9.0, 4.0])
    T, N = 80, 12
    r = woa(rosenbrock, lo, hi, N, T, seed=1)
    assert isinstance(r, WOAResult) and isinstance(r.state, WOAState)
    assert r.best_x.shape == (4,)
    assert isinstance(r.best_cost, float)
    assert r.history.shape == (T,)
    assert np.all(np.diff(r.history) <= 0.0)
    assert r.history[-1] == r.best_cost
    assert r.best_cost == rosenbrock(r.best_x[None, :])[0]
    assert r.evaluations == N * T
    assert r.state.done and r.state.t == T


@pytest.mark.parametrize("coordinates", ["centred", "unit", "raw"])
def test_evaluations_inside_bounds_one_batch_call_per_iteration(coordinates):
    lo = np.array([-0.1, 3.0, -7.0, 1e-3, 0.0])
    hi = np.array([0.3, 5.0, -2.0, 2e-3, 0.0 + 1e-9])
    calls = []

    def obj(X):
        calls.append(X.copy())
        # optimum outside the box pushes agents onto the bounds
        return np.sum((X - 2.0 * hi) ** 2, axis=1)

    T, N = 70, 9
    r = woa(obj, lo, hi, N, T, seed=2, coordinates=coordinates)
    assert len(calls) == T  # the final moves are never evaluated
    for X in calls:
        assert X.shape == (N, lo.size)
        assert np.all(X >= lo) and np.all(X <= hi)
    assert np.all(r.best_x >= lo) and np.all(r.best_x <= hi)
    assert any(np.array_equal(r.best_x, row) for X in calls for row in X)


def test_strict_improvement_keeps_first_leader_on_ties():
    first = []

    def const(X):
        if not first:
            first.append(X[0].copy())
        return np.ones(X.shape[0])

    lo, hi = box(3, 1.0)
    r = woa(const, lo, hi, 6, 20, seed=0)
    assert np.array_equal(r.best_x, first[0])
    assert r.best_cost == 1.0


def test_non_finite_costs_never_win():
    lo, hi = box(4, 2.0)

    def obj(X):
        f = np.sum(X * X, axis=1)
        bad = X[:, 0] > 0.0
        f[bad] = np.where(X[bad, 1] > 0.0, -np.inf, np.nan)
        return f

    r = woa(obj, lo, hi, 10, 60, seed=5)
    assert math.isfinite(r.best_cost)
    assert r.best_x[0] <= 0.0
    assert r.best_cost == np.sum(r.best_x ** 2)

    everything_bad = woa(lambda X: np.full(X.shape[0], np.nan), lo, hi, 5, 10, seed=0)
    assert everything_bad.best_cost == math.inf
    assert np.all(np.isinf(everything_bad.history))
    assert np.all(everything_bad.best_x >= lo) and np.all(everything_bad.best_x <= hi)


def test_objective_wrong_shape_rejected():
    lo, hi = box(3, 1.0)
    with pytest.raises(ValueError):
        woa(lambda X: np.zeros(X.shape[0] + 1), lo, hi, 4, 3)


# ------------------------------------------------------------------------------------------
# checkpoint / resume

LO, HI = np.array([-4.0, 0.5, -1.0, 2.0]), np.array([6.0, 3.0, 1.0, 10.0])
N_R, T_R, SEED_R = 8, 60, 11


def resume_objective(X):
    return rosenbrock(X) + np.sum(np.sin(3 * X), axis=1)


@pytest.fixture(scope="module")
def uninterrupted():
    return {c: woa(resume_objective, LO, HI, N_R, T_R, SEED_R, coordinates=c)
            for c in ('centred', 'unit', 'raw')}


@pytest.mark.parametrize("coordinates", ["centred", "unit", "raw"])
@pytest.mark.parametrize("k", [1, 7, 30, 59])
def test_resume_after_callback_stop(uninterrupted, coordinates, k):
    seen = []

    def cb(state):
        seen.append(state.t)
        return state.t == k

    part = woa(resume_objective, LO, HI, N_R, T_R, SEED_R, coordinates=coordinates, callback=cb)
    assert seen == list(range(1, k + 1))
    assert part.state.t == k and not part.state.done
    assert part.history.shape == (k,)
    assert np.array_equal(part.history, uninterrupted[coordinates].history[:k])
    s = json_round_trip(part.state)
    r = woa(resume_objective, LO, HI, seed=999, coordinates=coordinates, state=s)
    assert_same_result(r, uninterrupted[coordinates])


def test_keyboard_interrupt_inside_objective(uninterrupted):
    calls = {"n": 0}

    def flaky(X):
        calls["n"] += 1
        if calls["n"] == 25:
            raise KeyboardInterrupt
        return resume_objective(X)

    with pytest.raises(WOAInterrupted) as info:
        woa(flaky, LO, HI, N_R, T_R, SEED_R)
    exc = info.value
    assert isinstance(exc, KeyboardInterrupt)
    assert exc.state.t == 24  # the 25th evaluation (iteration 24) did not complete
    assert exc.result.best_cost == uninterrupted['centred'].history[23]
    r = woa(resume_objective, LO, HI, state=json_round_trip(exc.state))
    assert_same_result(r, uninterrupted['centred'])


def test_keyboard_interrupt_in_callback_and_repeated_interrupts(uninterrupted):
    ref = uninterrupted['raw']

    def cb_at(k):
        def cb(state):
            if state.t == k:
                raise KeyboardInterrupt
        return cb

    state = None
    for k in (3, 20, 41):
        with pytest.raises(WOAInterrupted) as info:
            woa(resume_objective, LO, HI, N_R, T_R, SEED_R, coordinates='raw', callback=cb_at(k),
                state=state)
        state = json_round_trip(info.value.state)
        assert state.t == k  # iteration k was complete when the callback ran
        assert np.array_equal(state.history, ref.history[:k])
    r = woa(resume_objective, LO, HI, coordinates='raw', state=state)
    assert_same_result(r, ref)


def test_state_json_round_trip_exact():
    part = woa(resume_objective, LO, HI, N_R, T_R, SEED_R, callback=lambda s: s.t == 5)
    d = state_to_dict(part.state)
    text = json.dumps(d, allow_nan=False)
    s = state_from_dict(json.loads(text))
    assert s.t == part.state.t and s.iterations == T_R
    assert np.array_equal(s.positions, part.state.positions)
    assert np.array_equal(s.leader, part.state.leader)
    assert s.rng_state == part.state.rng_state
    assert isinstance(d["rng_state"]["state"]["state"], int)  # 128-bit PCG64 state as int
    # the t = 0 state has an inf leader cost; still strict JSON
    s0 = woa(resume_objective, LO, HI, N_R, 0, SEED_R).state
    s0b = json_round_trip(s0)
    assert s0b.leader_cost == math.inf and s0b.t == 0
    assert result_from_state(s0b).best_cost == math.inf


def test_resume_rejects_other_bounds():
    part = woa(resume_objective, LO, HI, N_R, T_R, SEED_R, callback=lambda s: s.t == 2)
    with pytest.raises(ValueError):
        woa(resume_objective, LO, HI * 2, state=part.state)
    with pytest.raises(ValueError):
        woa(resume_objective, LO, HI, coordinates='raw', state=part.state)


def test_resume_completed_state_does_not_evaluate(uninterrupted):
    def never(X):
        raise AssertionError("must not be called")

    r = woa(never, LO, HI, state=json_round_trip(uninterrupted['centred'].state))
    assert_same_result(r, uninterrupted['centred'])


def test_a_state_of_another_version_or_format_is_refused():
    """Version 1 (a bool `normalise`), an unknown version, and what is not a state."""
    d = state_to_dict(woa(resume_objective, LO, HI, N_R, 3, SEED_R).state)
    del d["coordinates"]
    d.update(version=1, normalise=True)
    with pytest.raises(ValueError, match="WOA state version 1 "):
        state_from_dict(json.loads(json.dumps(d)))
    for bad in ({"format": "cylarm_tuner.woa.state", "version": 9}, None, [1]):
        with pytest.raises(ValueError):
            state_from_dict(bad)


@pytest.mark.parametrize("coordinates", ["centred", "unit", "raw"])
def test_init_replaces_the_first_agents_and_keeps_the_stream(coordinates):
    lo, hi = np.array([-4.0, 0.5, -1.0, 2.0]), np.array([6.0, 3.0, 1.0, 10.0])
    start = np.array([[1.0, 2.0, 0.25, 3.0], [99.0, -99.0, 0.0, 5.0]])  # row 1 gets clipped
    seen = []

    def obj(X):
        seen.append(X.copy())
        return resume_objective(X)

    with_init = woa(obj, lo, hi, 6, 3, seed=4, coordinates=coordinates, init=start)
    first = seen[0]
    np.testing.assert_allclose(first[:2], np.clip(start, lo, hi), rtol=1e-15, atol=1e-15)
    seen.clear()
    woa(obj, lo, hi, 6, 1, seed=4, coordinates=coordinates)
    assert np.array_equal(seen[0][2:], first[2:])  # the other agents: the same draws
    assert with_init.state.t == 3
    for bad in (np.zeros((7, 4)), np.zeros((1, 3)), np.full((1, 4), np.nan)):
        with pytest.raises(ValueError):
            woa(obj, lo, hi, 6, 1, init=bad)
    with pytest.raises(ValueError):
        woa(obj, lo, hi, 6, 1, coordinates='normalised')
