"""Compiled plant step: saturation, held-effort RK4 of Eq. 1-4 with optional joint friction,
end-stops, and what lies around the plant: the actuator's delay line and the sensors' noise
(see plant.py).

`advance` moves n arms by one control period in place, each arm a lane of every array
(cylarm_common/lanes.py): q, qd, hits, efforts (3n,), the configuration (CONFIG_ROWS, 3n) with
rows indexed by the constants below (packed by `plant.PlantConfig`); `delayed` gives the effort
a delayed actuator applies and `measure` the q, qd its encoders report. They are the one
implementation the simulator (batch 1) and the episode kernels (a population) run.
"""
from __future__ import annotations

import math

import numpy as np

from cylarm_common.dynamics_kernels import forward
from cylarm_common.jit import kernel

(MODEL, LIMIT, Q_MIN, Q_MAX, SINE_A, SINE_W, SINE_PHI, STEP_D, STEP_T, COULOMB, VISCOUS,
 Q_STEP, QD_SIGMA, NOISE_SEED, DELAY) = range(15)
CONFIG_ROWS = 15   # MODEL row: [a, J13, m3] (Eq. 4); NOISE_SEED and DELAY hold integers

# SplitMix64's constants (Steele, Lea, Flood 2014): a counter-based generator, so that a noise
# sample depends on (seed, period, joint) only, never on the lanes that share a batch.
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S11, _S27, _S30, _S31 = np.uint64(11), np.uint64(27), np.uint64(30), np.uint64(31)
_2M53 = 2.0 ** -53


@kernel(inline=True)
def _disturbed_effort(c, col, tau, t):
    """tau + d(t) of one joint, column col (Eq. 3: step + sine disturbance)."""
    d = c[STEP_D, col] if t >= c[STEP_T, col] else 0.0
    return tau + (d + c[SINE_A, col] * math.sin(c[SINE_W, col] * t + c[SINE_PHI, col]))


@kernel
def rough(p, v, inv_m, coulomb, viscous, rate):
    """The acceleration of one joint with friction added to the frictionless one p (plant.py,
    Friction): viscous -viscous v, then Coulomb -coulomb sgn(v) regularised by velocity
    stepping. The Coulomb term is the force that stops the joint within 1/rate (one RK4 step),
    bounded by +-coulomb: sliding faster than that it is exactly -coulomb sgn(v); at rest under
    a net force below coulomb it cancels that force exactly (stiction). Continuous in v, with
    no division by v, so v = 0 gives finite values (NaN in p stays NaN)."""
    p = p - viscous * inv_m * v
    lim = coulomb * inv_m
    x = -(p + v * rate)
    return p + (lim if x > lim else (-lim if x < -lim else x))


@kernel
def advance(q, qd, hits, c, tau_cmd, tau, t, dt, substeps, g, disturbed, rough_):
    """One control period of n arms, in place on q, qd (3n,) and hits (3n,) (int64)
    (_advance; batch 1 with n a constant, as kernels.py describes under ONE_ARM). rough_:
    whether any arm has friction (without, every RK4 stage skips its terms); batch 1 with
    friction runs the copy of n arms, so that the node's frictionless step stays straight-line
    code."""
    if q.shape[0] == 3 and not rough_:
        _advance(q, qd, hits, c, tau_cmd, tau, t, dt, substeps, g, disturbed, False, 1)
    else:
        _advance(q, qd, hits, c, tau_cmd, tau, t, dt, substeps, g, disturbed, rough_,
                 q.shape[0] // 3)


@kernel(inline=True)
def _advance(q, qd, hits, c, tau_cmd, tau, t, dt, substeps, g, disturbed, rough_, n):
    """advance for n arms.

    tau = clip(tau_cmd, -limit, limit) is held (and returned in `tau`); `substeps` RK4 steps of
    dt / substeps, each followed by the inelastic end-stops (plant.py). The disturbance depends
    on t only, so its three values per RK4 step (t, t + h/2, t + h) are computed before the
    step, in a loop of their own: the RK4 loop then has no branch on `disturbed` and
    vectorises over the arms. Friction depends on each stage's velocity, so it enters every
    stage (`rough`), after the frictionless acceleration of Eq. 1-4.
    """
    m = 3 * n
    for col in range(m):
        lim = c[LIMIT, col]
        x = tau_cmd[col]
        tau[col] = lim if x > lim else (-lim if x < -lim else x)   # NaN stays NaN
    h = dt / substeps
    hh = 0.5 * h
    h6 = h / 6.0
    rate = 1.0 / h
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
            if rough_:
                p0, p1, p2 = _rough3(c, a0, a1, a2, p0, p1, p2, v0, v1, v2, q1, a, J13, m3,
                                     rate)
            k2q0, k2q1, k2q2 = v0 + hh * p0, v1 + hh * p1, v2 + hh * p2
            r0, r1, r2 = forward(fm[a0], fm[a1], fm[a2], q1 + hh * v1, k2q0, k2q1, a, J13, m3, g)
            if rough_:
                r0, r1, r2 = _rough3(c, a0, a1, a2, r0, r1, r2, k2q0, k2q1, k2q2, q1 + hh * v1,
                                     a, J13, m3, rate)
            k3q0, k3q1, k3q2 = v0 + hh * r0, v1 + hh * r1, v2 + hh * r2
            s0, s1, s2 = forward(fm[a0], fm[a1], fm[a2], q1 + hh * k2q1, k3q0, k3q1, a, J13, m3,
                                 g)
            if rough_:
                s0, s1, s2 = _rough3(c, a0, a1, a2, s0, s1, s2, k3q0, k3q1, k3q2,
                                     q1 + hh * k2q1, a, J13, m3, rate)
            k4q0, k4q1, k4q2 = v0 + h * s0, v1 + h * s1, v2 + h * s2
            w0, w1, w2 = forward(f1[a0], f1[a1], f1[a2], q1 + h * k3q1, k4q0, k4q1, a, J13, m3,
                                 g)
            if rough_:
                w0, w1, w2 = _rough3(c, a0, a1, a2, w0, w1, w2, k4q0, k4q1, k4q2, q1 + h * k3q1,
                                     a, J13, m3, rate)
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


@kernel
def _rough3(c, a0, a1, a2, p0, p1, p2, v0, v1, v2, q2, a, J13, m3, rate):
    """`rough` on the three joints of one arm at one RK4 stage: M(q) = diag(J13 + a q2^2, a,
    m3) (Eq. 4) is diagonal, so each joint's friction force divides by its own M_jj."""
    return (rough(p0, v0, 1.0 / (J13 + a * q2 * q2), c[COULOMB, a0], c[VISCOUS, a0], rate),
            rough(p1, v1, 1.0 / a, c[COULOMB, a1], c[VISCOUS, a1], rate),
            rough(p2, v2, 1.0 / m3, c[COULOMB, a2], c[VISCOUS, a2], rate))


@kernel
def delayed(line, k, tau_cmd, c, out):
    """The efforts a delayed actuator applies in period k: the command of period k - d for a
    delay of d = c[DELAY, col] periods (0 before the first command), in out (3n,).

    line (D + 1, 3n), D >= every delay, holds the commands of periods k - D .. k: tau_cmd is
    stored in slot k mod (D + 1) first, so a delay of 0 gives this period's command."""
    slots = line.shape[0]
    w = k % slots
    for col in range(tau_cmd.shape[0]):
        line[w, col] = tau_cmd[col]
    for col in range(tau_cmd.shape[0]):
        d = int(c[DELAY, col])
        out[col] = line[(k - d) % slots, col] if k >= d else 0.0


@kernel
def _mix(z):
    """SplitMix64's finaliser: a bijection of the 64-bit integers that scrambles every bit."""
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@kernel
def gaussian(seed, k, j):
    """A standard normal sample of (seed, period k, joint j): two uniforms from the counter
    3 k + j of stream `seed` (SplitMix64), then Box-Muller. Deterministic: the same arguments
    give the same sample on any batch, in any process."""
    x = _mix(np.uint64(seed) * _GOLDEN + np.uint64(3 * k + j))
    y = _mix(x + _GOLDEN)
    u1 = (float(x >> _S11) + 1.0) * _2M53      # (0, 1]: log(u1) is finite
    u2 = float(y >> _S11) * _2M53              # [0, 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@kernel
def measure(q, qd, c, k, q_out, qd_out):
    """What the encoders report of n arms in period k, into q_out, qd_out (3n,): q rounded to
    the nearest multiple of c[Q_STEP] (a quantised encoder; error at most half a step) and qd
    plus c[QD_SIGMA] times a standard normal sample of (c[NOISE_SEED], k, joint). A step or a
    sigma of 0 leaves that quantity exact."""
    n = q.shape[0] // 3
    for col in range(q.shape[0]):
        res = c[Q_STEP, col]
        q_out[col] = res * math.floor(q[col] / res + 0.5) if res > 0.0 else q[col]
        sigma = c[QD_SIGMA, col]
        qd_out[col] = (qd[col] + sigma * gaussian(c[NOISE_SEED, col], k, col // n)
                       if sigma > 0.0 else qd[col])
