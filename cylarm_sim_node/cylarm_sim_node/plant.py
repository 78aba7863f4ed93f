"""The simulated arm: true plant parameters, disturbance, effort limits, end-stops and the
fixed-step integration of the held-effort problem. Batch-first, no ROS.

One control period dt holds the commanded effort constant (zero-order hold, as a real effort
interface does); inside it the state is advanced by `substeps` classical Runge-Kutta 4 steps.
tests/test_plant.py holds the default (dt = 10 ms, one RK4 step per period) within 1e-6 of a
high-accuracy ODE solution of the same held-effort problem (docs/design.md §1).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from . import plant_kernels as K
from cylarm_common import lanes
from cylarm_common.arrays import floats
from cylarm_common.dynamics import NOMINAL, PlantParams
from cylarm_common.lanes import batch_index

DEFAULT_EFFORT_LIMIT = (10.0, 10.0, 10.0)  # N m, N, N (the paper's clip)
#: Stroke of the prismatic joints (m). Joint 1 is a continuous revolute joint without stops.
#: The paper scenario starts at q = 0 and tracks l_c2 in [0.15, 0.25] and l_c3 in [0, 0.2],
#: so these stops contain it with margin for the initial transient.
DEFAULT_Q_MIN = (-np.inf, -0.1, -0.1)
DEFAULT_Q_MAX = (np.inf, 0.5, 0.5)
DEFAULT_SUBSTEPS = 1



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
            object.__setattr__(self, name, floats(getattr(self, name)))

    @property
    def is_zero(self) -> bool:
        return not (np.any(self.sine_amplitude) or np.any(self.step_magnitude))

    def __call__(self, t) -> np.ndarray:
        """d(t); t is a scalar or an array broadcasting against the leading axes."""
        t = floats(t)[..., None]
        step = np.where(t >= self.step_time, self.step_magnitude, 0.0)
        return step + self.sine_amplitude * np.sin(self.sine_omega * t + self.sine_phase)


@dataclass(frozen=True)
class PlantConfig:
    """Everything about the simulated arm that is not state."""

    params: PlantParams = NOMINAL
    disturbance: Disturbance = field(default_factory=Disturbance)
    effort_limit: np.ndarray = field(default_factory=lambda: floats(DEFAULT_EFFORT_LIMIT))
    q_min: np.ndarray = field(default_factory=lambda: floats(DEFAULT_Q_MIN))
    q_max: np.ndarray = field(default_factory=lambda: floats(DEFAULT_Q_MAX))
    substeps: int = DEFAULT_SUBSTEPS

    def __post_init__(self):
        for name in ('effort_limit', 'q_min', 'q_max'):
            object.__setattr__(self, name, floats(getattr(self, name)))
        if int(self.substeps) < 1:
            raise ValueError(f'substeps must be >= 1, got {self.substeps}')
        object.__setattr__(self, 'disturbance_free', self.disturbance.is_zero)
        # The (CONFIG_ROWS, 3) block per arm that plant_kernels reads (row order of its names).
        p, d = self.params, self.disturbance
        rows = [np.stack(np.broadcast_arrays(p.a, p.J13, p.m[..., 2]), axis=-1), self.effort_limit,
                self.q_min, self.q_max, d.sine_amplitude, d.sine_omega, d.sine_phase,
                d.step_magnitude, d.step_time]
        batch = np.broadcast_shapes(*(r.shape for r in rows))[:-1]
        packed = np.stack([np.broadcast_to(r, batch + (3,)) for r in rows], axis=-2)
        object.__setattr__(self, 'batch_shape', batch)
        object.__setattr__(self, 'packed', packed)
        object.__setattr__(self, '_rows', packed.reshape(-1, K.CONFIG_ROWS, 3))
        object.__setattr__(self, '_lane1', self._rows[0])   # batch 1: the arm's own block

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
        q = np.broadcast_to(floats(q0), shape).copy()
        qd = np.broadcast_to(floats(qd0), shape).copy()
        return PlantState(q=q, qd=qd, t=0.0, endstop_hits=np.zeros(shape, dtype=np.int64))


def saturate(tau, effort_limit) -> np.ndarray:
    """Effort as the actuators apply it: clipped to +-effort_limit per joint."""
    lim = floats(effort_limit)
    return np.clip(floats(tau), -lim, lim)


def step(state: PlantState, tau_cmd, dt: float, cfg: PlantConfig) -> tuple[PlantState, np.ndarray]:
    """Advance a batch of arms by one control period dt with the effort held.

    Returns the new state and the effort actually applied (after saturation), shape (..., 3).
    The one implementation of the held-effort RK4 and the end-stops is plant_kernels.advance;
    the episode kernels run the same function.
    """
    q, qd = floats(state.q), floats(state.qd)
    tau_cmd = floats(tau_cmd)
    hits = state.endstop_hits
    args = (float(state.t), float(dt), int(cfg.substeps), float(cfg.params.g),
            not cfg.disturbance_free)
    if q.shape == qd.shape == tau_cmd.shape == (3,) and cfg.batch_shape == ():   # one arm
        q, qd = q.copy(), qd.copy()    # new arrays: states are immutable
        hits = np.zeros(3, np.int64) if hits is None else np.array(hits, dtype=np.int64)
        tau = np.empty(3)
        K.advance(q, qd, hits, cfg._lane1, np.array(tau_cmd, order='C'), tau, *args)
        return PlantState(q=q, qd=qd, t=state.t + dt, endstop_hits=hits), tau
    shape = np.broadcast_shapes(q.shape, qd.shape, tau_cmd.shape, cfg.batch_shape + (3,))
    # new arrays in the kernels' lane layout (states are immutable)
    q, qd, tau_cmd = (lanes.joints(np.broadcast_to(a, shape)) for a in (q, qd, tau_cmd))
    hits = lanes.joints(np.zeros(shape, np.int64) if hits is None
                        else np.broadcast_to(np.asarray(hits, dtype=np.int64), shape))
    tau = np.empty(q.shape)
    config = lanes.blocks(cfg._rows, batch_index(cfg.batch_shape, shape[:-1]))
    K.advance(q, qd, hits, config, tau_cmd, tau, *args)
    n = q.shape[0] // 3
    q, qd, hits, tau = (lanes.arms(a, n).reshape(shape) for a in (q, qd, hits, tau))
    return PlantState(q=q, qd=qd, t=state.t + dt, endstop_hits=hits), tau
