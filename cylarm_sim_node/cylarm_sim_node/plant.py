"""The simulated arm: true plant parameters, disturbance, joint friction, effort limits, an
actuator delay, end-stops, encoder noise and the fixed-step integration of the held-effort
problem. Batch-first, no ROS.

One control period dt holds the commanded effort constant (zero-order hold, as a real effort
interface does); inside it the state is advanced by `substeps` classical Runge-Kutta 4 steps.
tests/test_plant.py holds the default (dt = 10 ms, one RK4 step per period) within 1e-6 of a
high-accuracy ODE solution of the same held-effort problem (docs/design.md §1).

Friction, the delay and the noise are not in the paper (it has none of them); all zero, the
default, is the paper's plant. `step` runs the actuator and the arm, `measure` the sensors.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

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
MAX_DELAY_STEPS = 10   # periods: the delay line's length bound (100 ms at the paper's 10 ms)


class _Terms:
    """A frozen dataclass of float arrays, all zeros (the default) when the term is absent:
    its fields become float arrays, and `is_zero` looks at the fields named in ZERO_IF."""

    ZERO_IF: tuple = ()

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, floats(getattr(self, f.name)))

    @property
    def is_zero(self) -> bool:
        return not any(np.any(getattr(self, name)) for name in self.ZERO_IF)


@dataclass(frozen=True)
class Disturbance(_Terms):
    """Additive disturbance effort per joint, d(t) = step + sine (Eq. 3), all arrays (..., 3).

    d(t) = step_magnitude * [t >= step_time] + sine_amplitude * sin(sine_omega t + sine_phase).
    All zeros (the default) is no disturbance.
    """

    sine_amplitude: np.ndarray = field(default_factory=lambda: np.zeros(3))  # N m or N
    sine_omega: np.ndarray = field(default_factory=lambda: np.zeros(3))  # rad/s
    sine_phase: np.ndarray = field(default_factory=lambda: np.zeros(3))  # rad
    step_magnitude: np.ndarray = field(default_factory=lambda: np.zeros(3))  # N m or N
    step_time: np.ndarray = field(default_factory=lambda: np.zeros(3))  # s
    ZERO_IF = ('sine_amplitude', 'step_magnitude')

    def __call__(self, t) -> np.ndarray:
        """d(t); t is a scalar or an array broadcasting against the leading axes."""
        t = floats(t)[..., None]
        step = np.where(t >= self.step_time, self.step_magnitude, 0.0)
        return step + self.sine_amplitude * np.sin(self.sine_omega * t + self.sine_phase)


@dataclass(frozen=True)
class Friction(_Terms):
    """Joint friction, unmodelled by the controller, arrays (..., 3): the force on joint j is
    -viscous_j qd_j - coulomb_j sgn(qd_j), added to tau + d in Eq. 1.

    sgn is exact in sliding and set-valued at rest (stiction: the joint stays at rest while the
    other forces on it stay within +-coulomb). RK4 assumes a smooth right-hand side, and a
    discontinuous sign makes it chatter around qd = 0 instead of stopping; a smooth tanh(qd/v)
    lets a held joint creep at v atanh(F/coulomb) and stiffens the ODE as v shrinks. So the
    kernel uses velocity stepping (plant_kernels.rough): the Coulomb force is what stops the
    joint within one RK4 step, bounded by +-coulomb. Zeros (the default) is no friction.
    """

    coulomb: np.ndarray = field(default_factory=lambda: np.zeros(3))   # N m, N, N
    viscous: np.ndarray = field(default_factory=lambda: np.zeros(3))   # N m s/rad, N s/m, N s/m
    ZERO_IF = ('coulomb', 'viscous')


@dataclass(frozen=True)
class Noise(_Terms):
    """What the encoders add to q, qd as the controller sees them (`measure`), arrays (..., 3)
    but `seed` (...): q rounded to a multiple of q_step (rad, m, m; 0 exact), qd plus Gaussian
    noise of standard deviation qd_sigma (rad/s, m/s, m/s), the sample of period k and joint j
    a function of (seed, k, j) only (plant_kernels.gaussian). Zeros (the default) is exact."""

    q_step: np.ndarray = field(default_factory=lambda: np.zeros(3))
    qd_sigma: np.ndarray = field(default_factory=lambda: np.zeros(3))
    seed: np.ndarray = field(default_factory=lambda: np.zeros(()))
    ZERO_IF = ('q_step', 'qd_sigma')


@dataclass(frozen=True)
class PlantConfig:
    """Everything about the simulated arm that is not state. `delay` (...) is the actuator's
    delay in control periods (0 to MAX_DELAY_STEPS): the effort commanded in period k is
    applied in period k + delay, zero before the first command arrives."""

    params: PlantParams = NOMINAL
    disturbance: Disturbance = field(default_factory=Disturbance)
    effort_limit: np.ndarray = field(default_factory=lambda: floats(DEFAULT_EFFORT_LIMIT))
    q_min: np.ndarray = field(default_factory=lambda: floats(DEFAULT_Q_MIN))
    q_max: np.ndarray = field(default_factory=lambda: floats(DEFAULT_Q_MAX))
    substeps: int = DEFAULT_SUBSTEPS
    friction: Friction = field(default_factory=Friction)
    noise: Noise = field(default_factory=Noise)
    delay: np.ndarray = field(default_factory=lambda: np.zeros(()))

    def __post_init__(self):
        for name in ('effort_limit', 'q_min', 'q_max', 'delay'):
            object.__setattr__(self, name, floats(getattr(self, name)))
        if int(self.substeps) < 1:
            raise ValueError(f'substeps must be >= 1, got {self.substeps}')
        delay = self.delay
        if not (np.all(delay == np.round(delay)) and np.all((delay >= 0)
                                                            & (delay <= MAX_DELAY_STEPS))):
            raise ValueError(f'delay must be whole periods in [0, {MAX_DELAY_STEPS}], got '
                             f'{delay.tolist()}')
        object.__setattr__(self, 'disturbance_free', self.disturbance.is_zero)
        object.__setattr__(self, 'friction_free', self.friction.is_zero)
        object.__setattr__(self, 'noise_free', self.noise.is_zero)
        object.__setattr__(self, 'max_delay', int(delay.max(initial=0)))
        # The (CONFIG_ROWS, 3) block per arm that plant_kernels reads (row order of its names).
        p, d, fr, nz = self.params, self.disturbance, self.friction, self.noise
        rows = [np.stack(np.broadcast_arrays(p.a, p.J13, p.m[..., 2]), axis=-1), self.effort_limit,
                self.q_min, self.q_max, d.sine_amplitude, d.sine_omega, d.sine_phase,
                d.step_magnitude, d.step_time, fr.coulomb, fr.viscous, nz.q_step, nz.qd_sigma,
                nz.seed[..., None], delay[..., None]]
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
    """State of a batch of arms: q, qd (..., 3), time t (s), end-stop hit counters (..., 3),
    the periods stepped k, and the delay line of the commands not yet applied (None: empty;
    else (D + 1, 3n) as plant_kernels.delayed keeps it)."""

    q: np.ndarray
    qd: np.ndarray
    t: float = 0.0
    endstop_hits: np.ndarray | None = None
    k: int = 0
    line: np.ndarray | None = None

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
            not cfg.disturbance_free, not cfg.friction_free)
    if q.shape == qd.shape == tau_cmd.shape == (3,) and cfg.batch_shape == ():   # one arm
        q, qd = q.copy(), qd.copy()    # new arrays: states are immutable
        hits = np.zeros(3, np.int64) if hits is None else np.array(hits, dtype=np.int64)
        tau = np.empty(3)
        tau_cmd, line = _actuator(state, np.array(tau_cmd, order='C'), cfg, cfg._lane1)
        K.advance(q, qd, hits, cfg._lane1, tau_cmd, tau, *args)
        return PlantState(q=q, qd=qd, t=state.t + dt, endstop_hits=hits, k=state.k + 1,
                          line=line), tau
    shape = np.broadcast_shapes(q.shape, qd.shape, tau_cmd.shape, cfg.batch_shape + (3,))
    # new arrays in the kernels' lane layout (states are immutable)
    q, qd, tau_cmd = (lanes.joints(np.broadcast_to(a, shape)) for a in (q, qd, tau_cmd))
    hits = lanes.joints(np.zeros(shape, np.int64) if hits is None
                        else np.broadcast_to(np.asarray(hits, dtype=np.int64), shape))
    tau = np.empty(q.shape)
    config = lanes.blocks(cfg._rows, batch_index(cfg.batch_shape, shape[:-1]))
    tau_cmd, line = _actuator(state, tau_cmd, cfg, config)
    K.advance(q, qd, hits, config, tau_cmd, tau, *args)
    n = q.shape[0] // 3
    q, qd, hits, tau = (lanes.arms(a, n).reshape(shape) for a in (q, qd, hits, tau))
    return PlantState(q=q, qd=qd, t=state.t + dt, endstop_hits=hits, k=state.k + 1,
                      line=line), tau


def _actuator(state: PlantState, tau_cmd, cfg: PlantConfig, config) -> tuple:
    """(the lanes of the efforts the actuators apply this period, the new delay line):
    tau_cmd itself and no line without a delay, else plant_kernels.delayed on a copy of the
    state's line."""
    if cfg.max_delay == 0:
        return tau_cmd, None
    slots = cfg.max_delay + 1
    line = (np.zeros((slots, tau_cmd.shape[0])) if state.line is None
            or state.line.shape != (slots, tau_cmd.shape[0]) else state.line.copy())
    out = np.empty(tau_cmd.shape[0])
    K.delayed(line, int(state.k), tau_cmd, config, out)
    return out, line


def measure(state: PlantState, cfg: PlantConfig) -> tuple[np.ndarray, np.ndarray]:
    """(q, qd) of `state` as the encoders report them in period state.k (Noise), for one arm
    (3,) (the simulator's /joint_states); the state's own arrays when there is no noise."""
    if cfg.noise_free:
        return state.q, state.qd
    q_out, qd_out = np.empty(3), np.empty(3)
    K.measure(floats(state.q), floats(state.qd), cfg._lane1, int(state.k), q_out, qd_out)
    return q_out, qd_out
