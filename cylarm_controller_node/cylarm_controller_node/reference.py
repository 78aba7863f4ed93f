"""Reference trajectories q_d(t) with analytic first and second derivatives, batch-first.

Every reference maps a time array t of any shape to (r, r_dot, r_ddot), each t.shape + (3,),
so a whole time grid is evaluated in one call; `at(t)` gives the three rows at one time t as a
(3, 3) array; `rows(t)` gives them as the rows of a buffer the reference keeps (the controller
node's callback: nothing allocated per call).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cylarm_common.arrays import floats

from .kernels import sine_reference


class _RowBuffer:
    """A (3, 3) array and its three row views, made once (a copy, a pickle: a new buffer)."""

    def __init__(self):
        self.array = np.empty((3, 3))
        self.rows = tuple(self.array)

    def __reduce__(self):
        return _RowBuffer, ()

    def __deepcopy__(self, memo):
        return _RowBuffer()


@dataclass(frozen=True)
class SineReference:
    """r_j(t) = offset_j + amplitude_j sin(omega_j t + phase_j); omega in rad/s."""

    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    amplitude: np.ndarray = field(default_factory=lambda: np.zeros(3))
    omega: np.ndarray = field(default_factory=lambda: np.zeros(3))
    phase: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        for name in ('offset', 'amplitude', 'omega', 'phase'):
            object.__setattr__(self, name, floats(getattr(self, name)))
        coeffs = np.stack(np.broadcast_arrays(self.offset, self.amplitude, self.omega, self.phase))
        object.__setattr__(self, '_coeffs', np.ascontiguousarray(coeffs, dtype=float))
        object.__setattr__(self, '_buffer', _RowBuffer())

    @property
    def coefficients(self) -> np.ndarray | None:
        """The rows offset, amplitude, omega, phase (4, 3) the compiled kernels read
        (kernels.sine_reference); None for a batch of references."""
        return self._coeffs if self._coeffs.shape == (4, 3) else None

    def at(self, t: float, out: np.ndarray | None = None) -> np.ndarray:
        """(3, 3): rows r, r_dot, r_ddot at one time t, compiled (into `out` if given)."""
        out = np.empty((3, 3)) if out is None else out
        if self._coeffs.shape != (4, 3):
            out[:] = self(float(t))
        else:
            sine_reference(float(t), self._coeffs, out)
        return out

    def rows(self, t: float) -> tuple:
        """(r, r_dot, r_ddot) at one time t: the rows of a buffer of this reference, overwritten
        by its next call (for one caller, such as the controller node's callback)."""
        buffer = self._buffer
        if self._coeffs.shape == (4, 3):
            sine_reference(float(t), self._coeffs, buffer.array)
        else:
            buffer.array[:] = self(float(t))
        return buffer.rows

    def __call__(self, t):
        t = floats(t)[..., None]
        arg = self.omega * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        A, w = self.amplitude, self.omega
        return self.offset + A * s, A * w * c, -A * w * w * s


def paper() -> SineReference:
    """The paper scenario (docs/design.md §2):

    r1 = sin(t/2) rad, r2 = 0.2 + 0.05 cos(t/1.5) m, r3 = 0.1 + 0.1 sin(t/3) m,
    written as sines (cos x = sin(x + pi/2)) so the derivatives are analytic.
    """
    return SineReference(offset=(0.0, 0.2, 0.1), amplitude=(1.0, 0.05, 0.1),
                         omega=(0.5, 1.0 / 1.5, 1.0 / 3.0), phase=(0.0, np.pi / 2, 0.0))


@dataclass(frozen=True)
class StepReference:
    """Hold `initial` until step_time, then hold `final` (per joint); derivatives are zero."""

    initial: np.ndarray = field(default_factory=lambda: np.zeros(3))
    final: np.ndarray = field(default_factory=lambda: np.zeros(3))
    step_time: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        for name in ('initial', 'final', 'step_time'):
            object.__setattr__(self, name, floats(getattr(self, name)))
        object.__setattr__(self, '_buffer', _RowBuffer())

    def at(self, t: float, out: np.ndarray | None = None) -> np.ndarray:
        """(3, 3): rows r, r_dot, r_ddot at one time t (into `out` if given)."""
        if out is None:
            return np.stack(self(float(t)))
        out[:] = self(float(t))
        return out

    def rows(self, t: float) -> tuple:
        """As SineReference.rows."""
        self.at(t, self._buffer.array)
        return self._buffer.rows

    def __call__(self, t):
        t = floats(t)[..., None]
        r = np.where(t >= self.step_time, self.final, self.initial)
        z = np.zeros_like(r)
        return r, z, z.copy()


KINDS = ('paper', 'sine', 'step')


def make(kind: str, offset=(0, 0, 0), amplitude=(0, 0, 0), omega=(0, 0, 0), phase=(0, 0, 0),
         initial=(0, 0, 0), final=(0, 0, 0), step_time=(0, 0, 0)):
    """A reference by name: 'paper', 'sine' (offset, amplitude, omega, phase) or 'step'."""
    if kind == 'paper':
        return paper()
    if kind == 'sine':
        return SineReference(offset, amplitude, omega, phase)
    if kind == 'step':
        return StepReference(initial, final, step_time)
    raise ValueError(f"unknown reference kind {kind!r}; expected one of {', '.join(KINDS)}")
