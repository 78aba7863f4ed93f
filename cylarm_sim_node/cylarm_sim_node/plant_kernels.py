"""Compiled plant step: saturation, held-effort RK4 of Eq. 1-4, end-stops (see plant.py).

The configuration of an arm is packed by `plant.PlantConfig` into a (CONFIG_ROWS, 3) array,
rows indexed by the constants below; `advance` moves one arm by one control period in place and
is the one implementation the simulator (batch 1) and the episode kernels (batch N) run.
"""
from __future__ import annotations

import math

from cylarm_common.dynamics_kernels import forward
from cylarm_common.jit import kernel

MODEL, LIMIT, Q_MIN, Q_MAX, SINE_A, SINE_W, SINE_PHI, STEP_D, STEP_T = range(9)
CONFIG_ROWS = 9   # MODEL row: [a, J13, m3] (Eq. 4)


@kernel(inline=True)
def _effort(c, j, tau, t, disturbed):
    """tau + d(t) of joint j (Eq. 3: step + sine disturbance; tau itself when there is none)."""
    if not disturbed:
        return tau
    d = c[STEP_D, j] if t >= c[STEP_T, j] else 0.0
    return tau + (d + c[SINE_A, j] * math.sin(c[SINE_W, j] * t + c[SINE_PHI, j]))


@kernel(inline=True)
def _acc(c, tau, t, q2, v1, v2, g, disturbed):
    return forward(_effort(c, 0, tau[0], t, disturbed), _effort(c, 1, tau[1], t, disturbed),
                   _effort(c, 2, tau[2], t, disturbed), q2, v1, v2,
                   c[MODEL, 0], c[MODEL, 1], c[MODEL, 2], g)


@kernel(inline=True)
def _rk4(q, qd, c, tau, t, h, g, disturbed):
    """One classical RK4 step of qdd = f(q, qd) with the effort held: (q_new, qd_new)."""
    hh = 0.5 * h
    a1 = _acc(c, tau, t, q[1], qd[0], qd[1], g, disturbed)
    k2q0, k2q1, k2q2 = qd[0] + hh * a1[0], qd[1] + hh * a1[1], qd[2] + hh * a1[2]
    a2 = _acc(c, tau, t + hh, q[1] + hh * qd[1], k2q0, k2q1, g, disturbed)
    k3q0, k3q1, k3q2 = qd[0] + hh * a2[0], qd[1] + hh * a2[1], qd[2] + hh * a2[2]
    a3 = _acc(c, tau, t + hh, q[1] + hh * k2q1, k3q0, k3q1, g, disturbed)
    k4q0, k4q1, k4q2 = qd[0] + h * a3[0], qd[1] + h * a3[1], qd[2] + h * a3[2]
    a4 = _acc(c, tau, t + h, q[1] + h * k3q1, k4q0, k4q1, g, disturbed)
    h6 = h / 6.0
    return ((q[0] + h6 * (qd[0] + 2.0 * (k2q0 + k3q0) + k4q0),
             q[1] + h6 * (qd[1] + 2.0 * (k2q1 + k3q1) + k4q1),
             q[2] + h6 * (qd[2] + 2.0 * (k2q2 + k3q2) + k4q2)),
            (qd[0] + h6 * (a1[0] + 2.0 * (a2[0] + a3[0]) + a4[0]),
             qd[1] + h6 * (a1[1] + 2.0 * (a2[1] + a3[1]) + a4[1]),
             qd[2] + h6 * (a1[2] + 2.0 * (a2[2] + a3[2]) + a4[2])))


@kernel(inline=True)
def advance(q, qd, hits, c, tau_cmd, tau, t, dt, substeps, g, disturbed):
    """One control period of one arm, in place on q, qd (3,) and hits (3,) (int64).

    tau = clip(tau_cmd, -limit, limit) is held (and returned in `tau`); `substeps` RK4 steps of
    dt / substeps, each followed by the inelastic end-stops (plant.py).
    """
    # Branch once, with a constant in each arm: LLVM then folds the disturbance out of the RK4
    # (a run-time flag inside it made the disturbance-free step about 4x slower).
    if disturbed:
        _advance(q, qd, hits, c, tau_cmd, tau, t, dt, substeps, g, True)
    else:
        _advance(q, qd, hits, c, tau_cmd, tau, t, dt, substeps, g, False)


@kernel(inline=True)
def _advance(q, qd, hits, c, tau_cmd, tau, t, dt, substeps, g, disturbed):
    for j in range(3):
        lim = c[LIMIT, j]
        x = tau_cmd[j]
        tau[j] = lim if x > lim else (-lim if x < -lim else x)   # NaN stays NaN
    h = dt / substeps
    for i in range(substeps):
        qn, qdn = _rk4(q, qd, c, tau, t + i * h, h, g, disturbed)
        for j in range(3):
            lo, hi, x, v = c[Q_MIN, j], c[Q_MAX, j], qn[j], qdn[j]
            over, under = x >= hi, x <= lo
            if (over and q[j] < hi) or (under and q[j] > lo):
                hits[j] += 1          # a fresh contact (arrived from strictly inside)
            if over:
                x = hi if x > hi else x
                v = 0.0 if v > 0.0 else v
            elif under:
                x = lo if x < lo else x
                v = 0.0 if v < 0.0 else v
            q[j], qd[j] = x, v


@kernel
def step_batch(q, qd, hits, config, index, tau_cmd, tau, t, dt, substeps, g, disturbed):
    """advance() for every row of (n, 3) arrays; arm i has configuration config[index[i]]."""
    for i in range(q.shape[0]):
        advance(q[i], qd[i], hits[i], config[index[i]], tau_cmd[i], tau[i], t, dt, substeps, g,
                disturbed)


@kernel
def step_one(q, qd, hits, config, tau_cmd, tau, t, dt, substeps, g, disturbed):
    """advance() of a single arm with (3,) arrays (the simulator node's call)."""
    advance(q, qd, hits, config[0], tau_cmd, tau, t, dt, substeps, g, disturbed)
