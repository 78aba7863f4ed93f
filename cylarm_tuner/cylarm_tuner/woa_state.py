"""What a WOA run is at an iteration boundary (WOAState), its result, the interruption that
carries it, the three search coordinates and the state's JSON form (the checkpoints of tune).

woa.py (the optimiser) moves the agents; this module is what it starts from and leaves behind.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .jsonio import encode, number, numbers

STATE_FORMAT = "cylarm_tuner.woa.state"


STATE_VERSION = 2  # 1 (a bool `normalise` for the coordinates) is no longer read


COORDINATES = ('centred', 'unit', 'raw')


@dataclass
class WOAState:
    """Everything needed to continue a run exactly, at an iteration boundary.

    ``t`` iterations are complete (0 <= t <= iterations). ``positions`` are the agents in search
    coordinates (``coordinates``: centred z, unit u or raw x) as left by the moves of iteration
    t - 1, i.e. NOT yet clamped. ``leader`` (search coordinates) and ``leader_cost`` are the best
    evaluated agent so far (the origin and inf before any evaluation). ``history[s]`` is the
    leader cost after iteration s's evaluation. ``rng_state`` is
    ``rng.bit_generator.state`` at the boundary. ``evaluations`` counts evaluated candidates
    (rows), i.e. population * t.
    """

    t: int
    iterations: int
    positions: np.ndarray
    leader: np.ndarray
    leader_cost: float
    history: np.ndarray
    rng_state: dict
    evaluations: int
    lower: np.ndarray
    upper: np.ndarray
    coordinates: str
    seed: Optional[int] = None  # informational only; the rng_state is what matters

    @property
    def population(self) -> int:
        return int(self.positions.shape[0])

    @property
    def dim(self) -> int:
        return int(self.positions.shape[1])

    @property
    def done(self) -> bool:
        return self.t >= self.iterations


@dataclass
class WOAResult:
    """Result of ``woa``.

    ``best_x`` (dim,) original coordinates, ``best_cost`` its cost, ``history`` the best cost
    after each completed iteration's evaluation (length ``iterations``, shorter if a callback
    stopped the run), ``evaluations`` the number of evaluated candidates (rows), ``state`` the
    final ``WOAState`` (resumable if the run stopped early).
    """

    best_x: np.ndarray
    best_cost: float
    history: np.ndarray
    evaluations: int
    state: WOAState


class WOAInterrupted(KeyboardInterrupt):
    """Raised by ``woa`` on KeyboardInterrupt; ``.state`` is the last completed boundary."""

    def __init__(self, state: WOAState):
        super().__init__(f"WOA interrupted after {state.t}/{state.iterations} iterations")
        self.state = state

    @property
    def result(self) -> WOAResult:
        return result_from_state(self.state)


# --------------------------------------------------------------------------------------------
# coordinates

def check_bounds(lower, upper):
    lower = np.array(lower, dtype=float).reshape(-1)
    upper = np.array(upper, dtype=float).reshape(-1)
    if lower.shape != upper.shape or lower.size == 0:
        raise ValueError(f"lower/upper must be non-empty 1-D arrays of the same shape, got "
                         f"{lower.shape} and {upper.shape}")
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
        raise ValueError("lower/upper must be finite")
    if np.any(lower > upper):
        raise ValueError("lower must be <= upper")
    return lower, upper


def check_coordinates(coordinates):
    if coordinates not in COORDINATES:
        raise ValueError(f"coordinates must be one of {', '.join(COORDINATES)}, "
                         f"got {coordinates!r}")
    return coordinates


def search_box(lower, upper, coordinates):
    if coordinates == 'unit':
        return np.zeros_like(lower), np.ones_like(upper)
    if coordinates == 'centred':
        return -np.ones_like(lower), np.ones_like(upper)
    return lower, upper


def to_x(z, lower, upper, coordinates):
    """Search coordinates -> original coordinates (clipped, so rounding never leaves the box)."""
    if coordinates == 'unit':
        x = lower + z * (upper - lower)
    elif coordinates == 'centred':
        x = 0.5 * (lower + upper) + z * (0.5 * (upper - lower))
    else:
        x = z
    return np.clip(x, lower, upper)


def from_unit(u, lower, upper, coordinates):
    """The initial draw u in [0, 1) -> search coordinates (x = lower + u (upper - lower))."""
    if coordinates == 'unit':
        return u
    if coordinates == 'centred':
        return 2.0 * u - 1.0
    return lower + u * (upper - lower)


def to_z(x, lower, upper, coordinates):
    """Original coordinates (clipped into the box) -> search coordinates; a flat dimension
    (lower == upper) maps to the origin of unit and centred coordinates."""
    x = np.clip(np.asarray(x, dtype=float), lower, upper)
    if coordinates == 'raw':
        return x
    width = upper - lower
    safe = np.where(width > 0, width, 1.0)
    u = np.where(width > 0, (x - lower) / safe, 0.0 if coordinates == 'unit' else 0.5)
    return u if coordinates == 'unit' else 2.0 * u - 1.0


def result_from_state(state: WOAState) -> WOAResult:
    """The result (best so far) that a state represents."""
    best_x = to_x(state.leader, state.lower, state.upper, state.coordinates)
    return WOAResult(best_x=best_x, best_cost=float(state.leader_cost),
                     history=state.history.copy(), evaluations=int(state.evaluations),
                     state=state)


# --------------------------------------------------------------------------------------------
# JSON-serialisable checkpoints

def _enc_json(obj):
    """Make a bit_generator state JSON-safe (numpy ints -> int, arrays tagged)."""
    if isinstance(obj, dict):
        return {str(k): _enc_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_enc_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return {"__ndarray__": obj.tolist(), "dtype": str(obj.dtype)}
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    return obj  # str, int (arbitrary size), float, bool, None


def _dec_json(obj):
    if isinstance(obj, dict):
        if set(obj) == {"__ndarray__", "dtype"}:
            return np.array(obj["__ndarray__"], dtype=obj["dtype"])
        return {k: _dec_json(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_dec_json(v) for v in obj]
    return obj


def state_to_dict(state: WOAState) -> dict:
    """A JSON-serialisable dict (lists, floats, ints, strings; non-finite floats as strings;
    the PCG64 state's 128-bit integers stay Python ints, which JSON handles)."""
    return {
        "format": STATE_FORMAT,
        "version": STATE_VERSION,
        "t": int(state.t),
        "iterations": int(state.iterations),
        "positions": encode(np.asarray(state.positions, dtype=float)),
        "leader": encode(np.asarray(state.leader, dtype=float)),
        "leader_cost": encode(float(state.leader_cost)),
        "history": encode(np.asarray(state.history, dtype=float)),
        "rng_state": _enc_json(state.rng_state),
        "evaluations": int(state.evaluations),
        "lower": encode(np.asarray(state.lower, dtype=float)),
        "upper": encode(np.asarray(state.upper, dtype=float)),
        "coordinates": state.coordinates,
        "seed": None if state.seed is None else int(state.seed),
    }


def state_from_dict(d: dict) -> WOAState:
    """Inverse of ``state_to_dict`` (exact: floats round-trip through JSON losslessly)."""
    fmt = d.get("format") if isinstance(d, dict) else None
    if fmt != STATE_FORMAT:
        raise ValueError(f"not a WOA state (format {fmt!r})")
    version = d.get("version")
    if version != STATE_VERSION:
        raise ValueError(f"unsupported WOA state version {version!r} (this tuner reads version "
                         f"{STATE_VERSION}; start the tune again)")
    coordinates = check_coordinates(d.get("coordinates"))
    positions = numbers(d["positions"])
    lower = numbers(d["lower"])
    if positions.ndim != 2 or positions.shape[1] != lower.size:
        raise ValueError("state positions do not match the bounds")
    return WOAState(
        t=int(d["t"]),
        iterations=int(d["iterations"]),
        positions=positions,
        leader=numbers(d["leader"]).reshape(-1),
        leader_cost=number(d["leader_cost"]),
        history=numbers(d["history"]).reshape(-1),
        rng_state=_dec_json(d["rng_state"]),
        evaluations=int(d["evaluations"]),
        lower=lower,
        upper=numbers(d["upper"]),
        coordinates=coordinates,
        seed=None if d.get("seed") is None else int(d["seed"]),
    )
