"""The simulated arm: true plant parameters, disturbance, effort limits, end-stops and the
fixed-step integration of the held-effort problem. Batch-first, no ROS.

One control period dt holds the commanded effort constant (zero-order hold, as a real effort
interface does); inside it the state is advanced by `substeps` classical Runge-Kutta 4 steps.
At the default (dt = 10 ms, one RK4 step per period) positions stay within 1e-6 of a scipy
solve_ivp (DOP853, rtol 1e-10) solution of the same held-effort problem over 5 s: measured
1.5e-7 for the saturated, chattering smc transient replayed open loop, 1.1e-11 along the paper
reference (tests/test_plant.py). Two substeps give 1e-8 at twice the cost.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .dynamics import NOMINAL, PlantParams

DEFAULT_EFFORT_LIMIT = (10.0, 10.0, 10.0)  # N m, N, N (the paper's clip)
#: Stroke of the prismatic joints (m). Joint 1 is a continuous revolute joint without stops.
#: The paper scenario starts at q = 0 and tracks l_c2 in [0.15, 0.25] and l_c3 in [0, 0.2],
#: so these stops contain it with margin for the initial transient.
DEFAULT_Q_MIN = (-np.inf, -0.1, -0.1)
DEFAULT_Q_MAX = (np.inf, 0.5, 0.5)
DEFAULT_SUBSTEPS = 1


def _arr(x) -> np.ndarray:
    return np.asarray(x, dtype=float)


@dataclass(frozen=True)
class Disturbance:
    """Additive disturbance effort per joint, d(t) = step + sine (Eq. 3), all arrays (..., 3).

    d(t) = step_magnitude * [t >= step_time] + sine_amplitude * sin(sine_omega t + sine_phase).
    All zeros (the default) is no disturbance.
    """

    sine_amplitude: np.ndarray = field(default_factory=lambda: np.zeros(3))  # N m or N
    sine_omega: np.ndarray = field(default_factory=lambda: np.zeros(3))  # rad/s
    sine_phase: np.ndarray = field(default_factory=lambda: np.zeros(3))  # rad
    step_magnitude: np.ndarray = field(default_factory=lambda: np.zeros(3))  # N m or N
    step_time: np.ndarray = field(default_factory=lambda: np.zeros(3))  # s

    def __post_init__(self):
        for name in ('sine_amplitude', 'sine_omega', 'sine_phase', 'step_magnitude', 'step_time'):
            object.__setattr__(self, name, _arr(getattr(self, name)))

    @property
    def is_zero(self) -> bool:
        return not (np.any(self.sine_amplitude) or np.any(self.step_magnitude))

    def __call__(self, t) -> np.ndarray:
        """d(t); t is a scalar or an array broadcasting against the leading axes."""
        t = _arr(t)[..., None]
        step = np.where(t >= self.step_time, self.step_magnitude, 0.0)
        return step + self.sine_amplitude * np.sin(self.sine_omega * t + self.sine_phase)


@dataclass(frozen=True)
class PlantConfig:
    """Everything about the simulated arm that is not state."""

    params: PlantParams = NOMINAL
    disturbance: Disturbance = field(default_factory=Disturbance)
    effort_limit: np.ndarray = field(default_factory=lambda: _arr(DEFAULT_EFFORT_LIMIT))
    q_min: np.ndarray = field(default_factory=lambda: _arr(DEFAULT_Q_MIN))
    q_max: np.ndarray = field(default_factory=lambda: _arr(DEFAULT_Q_MAX))
    substeps: int = DEFAULT_SUBSTEPS

    def __post_init__(self):
        for name in ('effort_limit', 'q_min', 'q_max'):
            object.__setattr__(self, name, _arr(getattr(self, name)))
        if int(self.substeps) < 1:
            raise ValueError(f'substeps must be >= 1, got {self.substeps}')
        object.__setattr__(self, 'disturbance_free', self.disturbance.is_zero)

    def with_uncertainty(self, m_scale=1.0, J_scale=1.0) -> 'PlantConfig':
        """This configuration with the plant's masses and inertias scaled (Eq. 29-30)."""
        return replace(self, params=self.params.scaled(m_scale, J_scale))


@dataclass(frozen=True)
class PlantState:
    """State of a batch of arms: q, qd (..., 3), time t (s), end-stop hit counters (..., 3)."""

    q: np.ndarray
    qd: np.ndarray
    t: float = 0.0
    endstop_hits: np.ndarray | None = None

    @staticmethod
    def initial(q0=(0.0, 0.0, 0.0), qd0=(0.0, 0.0, 0.0), batch=()) -> 'PlantState':
        shape = tuple(batch) + (3,)
        q = np.broadcast_to(_arr(q0), shape).copy()
        qd = np.broadcast_to(_arr(qd0), shape).copy()
        return PlantState(q=q, qd=qd, t=0.0, endstop_hits=np.zeros(shape, dtype=np.int64))


def saturate(tau, effort_limit) -> np.ndarray:
    """Effort as the actuators apply it: clipped to +-effort_limit per joint."""
    lim = _arr(effort_limit)
    return np.clip(_arr(tau), -lim, lim)


def _accelerations(cfg: PlantConfig, tau, shape, t_stages):
    """qdd(q, qd) closures for the RK4 stages at times t_stages, with the held effort.

    Same equations as dynamics.forward_dynamics, with the per-period constants hoisted out of
    the stages: this is the hot loop of every episode.
    """
    p = cfg.params
    a = p.a
    J13 = p.J13
    m3 = p.m[..., 2]
    two_a = 2.0 * a

    def make(rhs):
        r0 = rhs[..., 0]
        r1a = rhs[..., 1] / a
        r3 = rhs[..., 2] / m3 + p.g

        def acc(q, qd):
            q2 = q[..., 1]
            v1 = qd[..., 0]
            out = np.empty(shape)
            out[..., 0] = (r0 - two_a * q2 * v1 * qd[..., 1]) / (J13 + a * q2 * q2)
            out[..., 1] = r1a + q2 * v1 * v1
            out[..., 2] = r3
            return out
        return acc

    if cfg.disturbance_free:
        f = make(tau)
        return [f] * len(t_stages)
    return [make(tau + cfg.disturbance(tt)) for tt in t_stages]


def _rk4(q, qd, tau, t, h, cfg: PlantConfig):
    """One classical Runge-Kutta 4 step of qdd = f(q, qd) with the effort held."""
    shape = np.broadcast_shapes(q.shape, qd.shape, tau.shape)
    f1, f2, f3, f4 = _accelerations(cfg, tau, shape, (t, t + 0.5 * h, t + 0.5 * h, t + h))
    k1v = f1(q, qd)
    k2q = qd + 0.5 * h * k1v
    k2v = f2(q + 0.5 * h * qd, k2q)
    k3q = qd + 0.5 * h * k2v
    k3v = f3(q + 0.5 * h * k2q, k3q)
    k4q = qd + h * k3v
    k4v = f4(q + h * k3q, k4q)
    q_new = q + (h / 6.0) * (qd + 2.0 * (k2q + k3q) + k4q)
    qd_new = qd + (h / 6.0) * (k1v + 2.0 * (k2v + k3v) + k4v)
    return q_new, qd_new


def _end_stops(q_prev, q, qd, hits, cfg: PlantConfig):
    """Clamp positions to the stroke; motion into a stop is stopped, a fresh contact is counted.

    An inelastic stop: at or beyond a stop the velocity component into it is zeroed, motion
    away is kept. Only arrivals from strictly inside count as hits, so resting on a stop
    counts once, and landing exactly on it counts like passing it.
    """
    over = q >= cfg.q_max
    under = q <= cfg.q_min
    if not (over.any() or under.any()):
        return q, qd, hits
    hits = hits + ((over & (q_prev < cfg.q_max)) | (under & (q_prev > cfg.q_min)))
    q = np.clip(q, cfg.q_min, cfg.q_max)
    qd = np.where(over, np.minimum(qd, 0.0), np.where(under, np.maximum(qd, 0.0), qd))
    return q, qd, hits


def step(state: PlantState, tau_cmd, dt: float, cfg: PlantConfig) -> tuple[PlantState, np.ndarray]:
    """Advance a batch of arms by one control period dt with the effort held.

    Returns the new state and the effort actually applied (after saturation), shape (..., 3).
    """
    tau = saturate(tau_cmd, cfg.effort_limit)
    q, qd, t = state.q, state.qd, state.t
    hits = state.endstop_hits if state.endstop_hits is not None else np.zeros(q.shape, np.int64)
    n = int(cfg.substeps)
    h = dt / n
    for i in range(n):
        q_new, qd = _rk4(q, qd, tau, t + i * h, h, cfg)
        q, qd, hits = _end_stops(q, q_new, qd, hits, cfg)
    return PlantState(q=q, qd=qd, t=state.t + dt, endstop_hits=hits), tau
