"""Whale Optimization Algorithm (WOA), paper Eq. 20-27.

A faithful port of the behaviour of the author's released WOA (Mirjalili & Lewis, 2016), written
in plain NumPy, with a batch objective, search in coordinates centred on the bounds, initial
positions, and exact checkpoint/resume.

Per iteration t = 0 .. T-1 (T = ``iterations``):

1. clamp every agent to the bounds (in place; the clamped positions are what moves next);
2. evaluate the whole population in ONE call ``objective(X)``, X of shape (population, dim) in
   the original coordinates;
3. keep the leader X* on STRICT improvement only (ties keep the old leader; among equal best
   agents of one iteration the first wins, as in the sequential loop);
4. a = 2 - 2t/T (decreases linearly 2 -> 0, Eq. 22), a2 = -1 - t/T (-1 -> -2, range of l);
   for every agent i draw r1, r2, a number for l, and p, once (scalars per agent):
   A = 2 a r1 - a (Eq. 22), C = 2 r2 (Eq. 23), b = 1, l = (a2 - 1) rand + 1, then per dim j:

   * p < 0.5 and |A| >= 1 (search for prey, Eq. 26-27): a random whale k is drawn for EACH j,
     X_ij = X_kj - A |C X_kj - X_ij|;
   * p < 0.5 and |A| < 1 (encircling prey, Eq. 20-21): X_ij = X*_j - A |C X*_j - X_ij|;
   * p >= 0.5 (bubble-net spiral, Eq. 24-25): X_ij = |X*_j - X_ij| e^{b l} cos(2 pi l) + X*_j.

   Updates are in place, agents in index order, so the random whale k of agent i is the already
   moved agent if k < i and the not yet moved one if k >= i. Every move is accepted (no greedy
   selection).

The paper's typesetting has slips that the released code does not: Eq. 20 is
D = |C X* - X| (not |C - X* - X|), Eq. 26 is D = |C X_rand - X| (with the absolute value), and
l lies in [a2, 1] with a2 going from -1 to -2, not in [-1, 1].

The final iteration: as in the released code the evaluation is at the START of each iteration,
so the positions produced by the last iteration's moves are never evaluated. ``objective`` is
called exactly ``iterations`` times; those final positions are kept (unclamped) in the state.

Random-draw order (deterministic for a seed; ``np.random.default_rng(seed)``):

* initialisation: ``rng.random((population, dim))`` -> u, x = lower + u (upper - lower), then
  the rows of ``init`` (if any) replace the first agents;
* each iteration, after the evaluation: ``rng.random((population, 4))``, row i = (r1, r2, rand
  for l, p) of agent i; then ``rng.integers(0, population, size=(n_explore, dim))``, one row of
  random-whale indices per exploring agent (p < 0.5 and |A| >= 1) in ascending agent order.
  Nothing is drawn when no agent explores.

Coordinates (``coordinates``): WOA is drawn toward the origin of the coordinates it searches
in (Eq. 20 and 26 use D = |C X - X_i| with C in [0, 2], which does not vanish as X_i -> X unless
X = 0). ``'centred'`` (default) searches z in [-1, 1]^dim with x = c + z h, c the centre and h
the half-width of the box, so that pull points at the middle of every range and every dimension
has the same scale; ``'unit'`` searches u in [0, 1]^dim (x = lower + u (upper - lower)), which
puts the origin on the lower corner of the box; ``'raw'`` searches x itself (as the released
code and the standard benchmark tables do), which favours x = 0. README "Tuning" gives the
measured effect. All three start from the same positions in original coordinates for a seed.

Initial positions (``init``): an array (k, dim) of points in original coordinates, k <=
population, that replace the first k agents after the draw above (clipped into the box); the
random stream is the same as without ``init``.

Costs: non-finite costs (nan, +inf, -inf) are treated as +inf, so they never become the
leader. If no finite cost is ever seen, ``best_cost`` is inf and ``best_x`` is the
placeholder leader (the search-coordinate origin, mapped and clipped into the box).

Checkpoint/resume: the loop keeps an immutable snapshot (``WOAState``) of the last completed
iteration boundary. The iteration works on copies, so a KeyboardInterrupt arriving anywhere
(including in the middle of the objective evaluation or the moves) leaves that snapshot
consistent; ``woa`` then raises ``WOAInterrupted(state)``. ``woa(..., state=s)`` continues from
s and reproduces bit for bit an uninterrupted run with the same seed.
"""
from __future__ import annotations

import copy
import math
from typing import Any, Callable, Optional

import numpy as np

from .woa_state import (WOAInterrupted, WOAResult, WOAState, check_bounds, check_coordinates,
                        from_unit, result_from_state, search_box, to_x, to_z)

__all__ = ["woa"]


# Logarithmic spiral shape constant b of Eq. 24 (the released code uses 1).
SPIRAL_B = 1.0


# --------------------------------------------------------------------------------------------
# the move (paper Eq. 20-27)


def _move(Z, leader, t, T, rng):
    """Move all agents in place for iteration t of T (Z: search coords, already clamped).

    Equivalent, bit for bit, to the sequential loop over agents i and dimensions j of the
    released code; vectorised as follows. Encircling and spiral agents depend only on their own
    old row and the leader, so they are updated together. Exploring agents are then updated in
    ascending order; for each j the random whale k_j is read from the moved rows if k_j < i and
    from the old rows if k_j >= i (k_j == i: agent i's own not yet moved coordinate), which is
    exactly what the in-place sequential loop sees.
    """
    n, dim = Z.shape
    a = 2.0 - t * (2.0 / T)  # Eq. 22: a decreases linearly from 2 to 0
    a2 = -1.0 + t * (-1.0 / T)  # lower end of l, from -1 to -2

    draws = rng.random((n, 4))  # per agent, once: r1, r2, rand for l, p
    r1, r2, rl, p = draws[:, 0], draws[:, 1], draws[:, 2], draws[:, 3]
    A = 2.0 * a * r1 - a  # Eq. 22
    C = 2.0 * r2  # Eq. 23
    l = (a2 - 1.0) * rl + 1.0  # noqa: E741 (the paper's l, Eq. 24); l in [a2, 1]

    shrink = p < 0.5
    explore = shrink & (np.abs(A) >= 1.0)  # Eq. 26-27
    encircle = shrink & ~explore  # Eq. 20-21
    spiral = ~shrink  # Eq. 24-25

    old = Z.copy()
    Xs = leader

    if encircle.any():
        # Eq. 20: D = |C X* - X|;  Eq. 21: X(t+1) = X* - A D
        Ae = A[encircle, None]
        Ce = C[encircle, None]
        Z[encircle] = Xs - Ae * np.abs(Ce * Xs - old[encircle])

    if spiral.any():
        # Eq. 25: D' = |X* - X|;  Eq. 24: X(t+1) = D' e^{b l} cos(2 pi l) + X*
        ls = l[spiral]
        e = np.array([math.exp(SPIRAL_B * v) for v in ls])[:, None]
        c = np.array([math.cos(2.0 * math.pi * v) for v in ls])[:, None]
        Z[spiral] = np.abs(Xs - old[spiral]) * e * c + Xs

    idx = np.flatnonzero(explore)
    if idx.size:
        K = rng.integers(0, n, size=(idx.size, dim))  # a random whale for EACH dimension
        cols = np.arange(dim)
        for row, i in enumerate(idx):
            k = K[row]
            xr = np.where(k < i, Z[k, cols], old[k, cols])  # X_rand as the in-place loop sees it
            # Eq. 26: D = |C X_rand - X|;  Eq. 27: X(t+1) = X_rand - A D
            Z[i] = xr - A[i] * np.abs(C[i] * xr - old[i])


# --------------------------------------------------------------------------------------------
# the optimiser


def _rng_from_state(rng_state):
    name = rng_state.get("bit_generator", "PCG64")
    bitgen_cls = getattr(np.random, name, None)
    if bitgen_cls is None:
        raise ValueError(f"unknown bit generator {name!r}")
    bg = bitgen_cls()
    bg.state = copy.deepcopy(rng_state)
    return np.random.Generator(bg)


def _evaluate(objective, X):
    f = np.asarray(objective(X.copy()), dtype=float)
    if f.size != X.shape[0]:
        raise ValueError(f"objective must return {X.shape[0]} costs for X of shape {X.shape}, "
                         f"got shape {f.shape}")
    f = f.reshape(-1)
    # Non-finite costs (nan, +-inf) count as +inf: they can never become the leader.
    return np.where(np.isfinite(f), f, np.inf)


def woa(objective: Callable[[np.ndarray], Any], lower, upper, population: int = 30,
        iterations: int = 500, seed=0, *, coordinates: str = 'centred', init=None,
        callback: Optional[Callable[[WOAState], Any]] = None,
        state: Optional[WOAState] = None) -> WOAResult:
    """Minimise ``objective`` over the box [lower, upper] with WOA (paper Eq. 20-27).

    ``objective(X)``: X (population, dim) in original coordinates -> costs (population,);
    called once per iteration, exactly ``iterations`` times in a full run.

    ``callback(state)`` is called after every iteration (leader update and moves done) with the
    new boundary state; a truthy return stops the run (the result then carries the partial
    history and a resumable state). A KeyboardInterrupt anywhere in the loop (objective,
    moves, callback) is re-raised as ``WOAInterrupted(state)`` with the last completed
    boundary.

    ``state``: resume from this boundary. Population, iterations and the random stream come
    from the state (the ``population``, ``iterations`` and ``seed`` arguments are ignored);
    ``lower``, ``upper`` and ``coordinates`` must match the state's (``init`` is ignored).

    ``coordinates``: 'centred' (default), 'unit' or 'raw' (module docstring); ``init``: initial
    positions (k, dim) in original coordinates for the first k agents.
    """
    lower, upper = check_bounds(lower, upper)
    coordinates = check_coordinates(coordinates)
    dim = lower.size

    if state is None:
        population = int(population)
        iterations = int(iterations)
        if population < 1:
            raise ValueError("population must be >= 1")
        if iterations < 0:
            raise ValueError("iterations must be >= 0")
        rng = np.random.default_rng(seed)
        Z = from_unit(rng.random((population, dim)), lower, upper, coordinates)
        if init is not None:
            init = np.atleast_2d(np.asarray(init, dtype=float))
            if init.ndim != 2 or init.shape[1] != dim or init.shape[0] > population:
                raise ValueError(f'init must have shape (k <= {population}, {dim}), '
                                 f'got {init.shape}')
            if not np.all(np.isfinite(init)):
                raise ValueError('init must be finite')
            Z[:init.shape[0]] = to_z(init, lower, upper, coordinates)
        # Placeholder leader as in the released code: origin of the search coords, cost inf.
        leader = np.zeros(dim)
        leader_cost = np.inf
        history = np.zeros(0)
        t0 = 0
        evaluations = 0
        seed_info = int(seed) if isinstance(seed, (int, np.integer)) else None
        state = WOAState(t=0, iterations=iterations, positions=Z.copy(), leader=leader.copy(),
                         leader_cost=float(leader_cost), history=np.zeros(0),
                         rng_state=rng.bit_generator.state, evaluations=0,
                         lower=lower.copy(), upper=upper.copy(), coordinates=coordinates,
                         seed=seed_info)
    else:
        if state.coordinates != coordinates:
            raise ValueError(f"coordinates {coordinates!r} do not match the state being resumed "
                             f"({state.coordinates!r})")
        if state.lower.shape != lower.shape or not (np.array_equal(state.lower, lower)
                                                    and np.array_equal(state.upper, upper)):
            raise ValueError("lower/upper do not match the state being resumed")
        if state.positions.ndim != 2 or state.positions.shape[1] != dim:
            raise ValueError("state positions do not match the bounds' dimension")
        if not 0 <= state.t <= state.iterations or len(state.history) != state.t:
            raise ValueError("inconsistent state (t, iterations, history)")
        population = state.population
        iterations = int(state.iterations)
        rng = _rng_from_state(state.rng_state)
        Z = np.array(state.positions, dtype=float)
        leader = np.array(state.leader, dtype=float)
        leader_cost = float(state.leader_cost)
        history = np.array(state.history, dtype=float)
        t0 = int(state.t)
        evaluations = int(state.evaluations)
        seed_info = state.seed

    lo_s, hi_s = search_box(lower, upper, coordinates)
    hist = np.empty(iterations)  # working buffer; snapshots copy hist[:t + 1]
    hist[:t0] = history
    last = state  # last completed iteration boundary; never mutated after creation
    try:
        for t in range(t0, iterations):
            np.clip(Z, lo_s, hi_s, out=Z)  # clamp every agent to the bounds
            X = to_x(Z, lower, upper, coordinates)
            f = _evaluate(objective, X)  # ONE batch call per iteration
            evaluations += population
            i = int(np.argmin(f))  # first of the equal best, as the sequential loop
            if f[i] < leader_cost:  # strict improvement only
                leader_cost = float(f[i])
                leader = Z[i].copy()
            hist[t] = leader_cost
            # Eq. 20-27. As in the released code the moves of the LAST iteration are never
            # evaluated (evaluation happens at the start of an iteration); they are kept in the
            # state's positions only.
            _move(Z, leader, t, iterations, rng)
            new = WOAState(t=t + 1, iterations=iterations, positions=Z.copy(),
                           leader=leader.copy(), leader_cost=leader_cost,
                           history=hist[:t + 1].copy(),
                           rng_state=rng.bit_generator.state, evaluations=evaluations,
                           lower=lower.copy(), upper=upper.copy(), coordinates=coordinates,
                           seed=seed_info)
            last = new
            if callback is not None and callback(new):
                break
    except KeyboardInterrupt as exc:
        raise WOAInterrupted(last) from exc
    return result_from_state(last)
