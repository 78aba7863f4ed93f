"""REFERENCE ORACLE, used only by the tests (tests/test_equality.py): the plain NumPy plant step
(Eq. 1-4, RK4, end-stops), as the package ran it before its compiled kernels. The kernels must
reproduce it to 1e-12; data classes and validation are the package's own.
"""
from __future__ import annotations

import numpy as np

from cylarm_sim_node.plant import PlantConfig, PlantState, saturate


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
