"""Compiled plant step: saturation, held-effort RK4 of Eq. 1-4, end-stops (see plant.py).

`advance` moves n arms by one control period in place, each arm a lane of every array
(cylarm_common/lanes.py): q, qd, hits, efforts (3n,), the configuration (CONFIG_ROWS, 3n) with
rows indexed by the constants below (packed by `plant.PlantConfig`). It is the one
implementation the simulator (batch 1) and the episode kernels (a population) run.
"""
from __future__ import annotations

import math

import numpy as np

from cylarm_common.dynamics_kernels import forward
from cylarm_common.jit import kernel

MODEL, LIMIT, Q_MIN, Q_MAX, SINE_A, SINE_W, SINE_PHI, STEP_D, STEP_T = range(9)
CONFIG_ROWS = 9   # MODEL row: [a, J13, m3] (Eq. 4)


@kernel(inline=True)
def _disturbed_effort(c, col, tau, t):
    """tau + d(t) of one joint, column col (Eq. 3: step + sine disturbance)."""
    d = c[STEP_D, col] if t >= c[STEP_T, col] else 0.0
    return tau + (d + c[SINE_A, col] * math.sin(c[SINE_W, col] * t + c[SINE_PHI, col]))


@kernel
def advance(q, qd, hits, c, tau_cmd, tau, t, dt, substeps, g, disturbed):
    """One control period of n arms, in place on q, qd (3n,) and hits (3n,) (int64)
    (_advance; batch 1 with n a constant, as kernels.py describes under ONE_ARM)."""
    if q.shape[0] == 3:
        _advance(q, qd, hits, c, tau_cmd, tau, t, dt, substeps, g, disturbed, 1)
    else:
        _advance(q, qd, hits, c, tau_cmd, tau, t, dt, substeps, g, disturbed, q.shape[0] // 3)


@kernel(inline=True)
def _advance(q, qd, hits, c, tau_cmd, tau, t, dt, substeps, g, disturbed, n):
    """advance for n arms.

    tau = clip(tau_cmd, -limit, limit) is held (and returned in `tau`); `substeps` RK4 steps of
    dt / substeps, each followed by the inelastic end-stops (plant.py). The disturbance depends
    on t only, so its three values per RK4 step (t, t + h/2, t + h) are computed before the
    step, in a loop of their own: the RK4 loop then has no branch on `disturbed` and
    vectorises over the arms.
    """
    m = 3 * n
    for col in range(m):
        lim = c[LIMIT, col]
        x = tau_cmd[col]
        tau[col] = lim if x > lim else (-lim if x < -lim else x)   # NaN stays NaN
    h = dt / substeps
    hh = 0.5 * h
    h6 = h / 6.0
    # Efforts at t_i, t_i + h/2 and t_i + h: tau itself without a disturbance.
    f = np.empty((3, m) if disturbed else (0, 0))
    f0, fm, f1 = (f[0], f[1], f[2]) if disturbed else (tau, tau, tau)
    for s in range(substeps):
        ti = t + s * h
        if disturbed:
            for k in range(3):
                tk = ti if k == 0 else (ti + hh if k == 1 else ti + h)
                for col in range(m):
                    f[k, col] = _disturbed_effort(c, col, tau[col], tk)
        for i in range(n):
            a0, a1, a2 = i, n + i, 2 * n + i
            a, J13, m3 = c[MODEL, a0], c[MODEL, a1], c[MODEL, a2]
            q0, q1, q2, v0, v1, v2 = q[a0], q[a1], q[a2], qd[a0], qd[a1], qd[a2]
            # One classical RK4 step of qdd = f(q, qd) with the effort held.
            p0, p1, p2 = forward(f0[a0], f0[a1], f0[a2], q1, v0, v1, a, J13, m3, g)
            k2q0, k2q1, k2q2 = v0 + hh * p0, v1 + hh * p1, v2 + hh * p2
            r0, r1, r2 = forward(fm[a0], fm[a1], fm[a2], q1 + hh * v1, k2q0, k2q1, a, J13, m3, g)
            k3q0, k3q1, k3q2 = v0 + hh * r0, v1 + hh * r1, v2 + hh * r2
            s0, s1, s2 = forward(fm[a0], fm[a1], fm[a2], q1 + hh * k2q1, k3q0, k3q1, a, J13, m3,
                                 g)
            k4q0, k4q1, k4q2 = v0 + h * s0, v1 + h * s1, v2 + h * s2
            w0, w1, w2 = forward(f1[a0], f1[a1], f1[a2], q1 + h * k3q1, k4q0, k4q1, a, J13, m3,
                                 g)
            xs = (q0 + h6 * (v0 + 2.0 * (k2q0 + k3q0) + k4q0),
                  q1 + h6 * (v1 + 2.0 * (k2q1 + k3q1) + k4q1),
                  q2 + h6 * (v2 + 2.0 * (k2q2 + k3q2) + k4q2))
            vs = (v0 + h6 * (p0 + 2.0 * (r0 + s0) + w0), v1 + h6 * (p1 + 2.0 * (r1 + s1) + w1),
                  v2 + h6 * (p2 + 2.0 * (r2 + s2) + w2))
            for j in range(3):   # the inelastic end-stops
                col = j * n + i
                lo, hi, x, v, before = c[Q_MIN, col], c[Q_MAX, col], xs[j], vs[j], q[col]
                over, under = x >= hi, x <= lo
                # a fresh contact: arrived from strictly inside
                hits[col] += 1 if (over & (before < hi)) | (under & (before > lo)) else 0
                if over:
                    x = hi if x > hi else x
                    v = 0.0 if v > 0.0 else v
                elif under:
                    x = lo if x < lo else x
                    v = 0.0 if v < 0.0 else v
                q[col], qd[col] = x, v
