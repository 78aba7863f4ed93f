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

MAX_RATE_STEP = 0.5
MAX_MAGNITUDE = 1e6  # rad, m, rad/s, m/s


def rate(q, qd, params) -> float:
    """lambda of the state (q, qd) on the plant `params` (one arm), in 1/s."""
    a = float(params.a)
    l2, v1, v2 = float(q[1]), float(qd[0]), float(qd[1])
    return max(abs(v1), 2.0 * a * abs(l2 * v2) / (float(params.J13) + a * l2 * l2))


def why_unfaithful(q, qd, h: float, params) -> str | None:
    """Why the state (q, qd) is outside the faithful range of RK4 substeps `h`, or None."""
    q, qd = [float(x) for x in q], [float(x) for x in qd]
    biggest = max(map(abs, q + qd))
    if not biggest <= MAX_MAGNITUDE:  # also true for nan
        what = 'non-finite' if not math.isfinite(biggest) else f'|q| or |qd| above {MAX_MAGNITUDE:g}:'
        return f'{what} state q = {q}, qd = {qd}'
    lam = rate(q, qd, params)
    if lam * h > MAX_RATE_STEP:
        return (f'velocities too fast for the RK4 substep: lambda h = {lam:.3g} 1/s * '
                f'{h:g} s = {lam * h:.3g} > {MAX_RATE_STEP:g} (qd = {qd}); '
                'raise substeps or lower the velocities')
    return None
