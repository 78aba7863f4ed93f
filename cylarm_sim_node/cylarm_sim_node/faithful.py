"""The range of states the fixed-step RK4 of plant.step follows faithfully. No ROS.

The velocity-dependent terms of the arm make the state grow locally like exp(lambda t):
the centrifugal term l_c2'' = l_c2 theta1'^2 with lambda = |theta1'|, and the Coriolis term of
theta1'' with lambda = 2 a |l_c2 l_c2'| / (J13 + a l_c2^2) (a = m2 + 4 m3, J13 = J1 + J2 + J3).
Classical RK4 reproduces exp(lambda h) to a relative 1.7e-4 per substep at lambda h = 0.5 and
becomes unstable at 2.8, so a state with lambda h > MAX_RATE_STEP (h = step / substeps), a
|position| or |velocity| above MAX_MAGNITUDE, or anything non-finite is outside that range.
"""
from __future__ import annotations

import math

import numpy as np

MAX_RATE_STEP = 0.5
MAX_MAGNITUDE = 1e6  # rad, m, rad/s, m/s


class FaithfulRange:
    """The faithful range of one plant and RK4 substep `h`; its constants computed once, since
    the simulator checks every step."""

    def __init__(self, params, h: float):
        self.a = float(params.a)
        self.J13 = float(params.J13)
        self.h = float(h)

    def rate(self, q, qd) -> float:
        """lambda of the state (q, qd: sequences of 3 floats), in 1/s."""
        l2, v1, v2 = q[1], qd[0], qd[1]
        a = self.a
        return max(abs(v1), 2.0 * a * abs(l2 * v2) / (self.J13 + a * l2 * l2))

    def why_outside(self, q, qd) -> str | None:
        """Why the state (q, qd: NumPy arrays of 3) is outside the range, or None."""
        q, qd = q.tolist(), qd.tolist()
        biggest = max(abs(q[0]), abs(q[1]), abs(q[2]), abs(qd[0]), abs(qd[1]), abs(qd[2]))
        if not biggest <= MAX_MAGNITUDE:  # also true for nan
            what = ('non-finite' if not math.isfinite(biggest)
                    else f'|q| or |qd| above {MAX_MAGNITUDE:g}:')
            return f'{what} state q = {q}, qd = {qd}'
        lam_h = self.rate(q, qd) * self.h
        if lam_h > MAX_RATE_STEP:
            return (f'velocities too fast for the RK4 substep: lambda h = {lam_h / self.h:.3g} '
                    f'1/s * {self.h:g} s = {lam_h:.3g} > {MAX_RATE_STEP:g} (qd = {qd}); '
                    'raise substeps or lower the velocities')
        return None


def rate(q, qd, params) -> float:
    """lambda of the state (q, qd) on the plant `params` (one arm), in 1/s."""
    return FaithfulRange(params, 0.0).rate(np.asarray(q, float).tolist(),
                                           np.asarray(qd, float).tolist())


def why_unfaithful(q, qd, h: float, params) -> str | None:
    """Why the state (q, qd) is outside the faithful range of RK4 substeps `h`, or None."""
    return FaithfulRange(params, h).why_outside(np.asarray(q, float), np.asarray(qd, float))
