"""REFERENCE ORACLE, used only by the tests (tests/test_equality.py): the plain NumPy episode
runner, as the package ran it before its compiled kernels. The kernels must reproduce it to
1e-12; data classes and validation are the package's own.
"""
from __future__ import annotations

import numpy as np

from cylarm_tuner.episode import Episode, Scenario, episode_metrics

from . import laws
from . import plant as plant_mod


def batch_shape(ctrl: laws.ControllerParams, cfg) -> tuple:
    d = cfg.disturbance
    arrays = [ctrl.kp, ctrl.ki, ctrl.kd, ctrl.kr, ctrl.phi, ctrl.effort_limit, ctrl.model.m,
              ctrl.model.J, cfg.params.m, cfg.params.J, cfg.effort_limit, cfg.q_min, cfg.q_max,
              d.sine_amplitude, d.sine_omega, d.sine_phase, d.step_magnitude, d.step_time]
    shapes = [a.shape for a in arrays]
    if ctrl.fuzzy is not None:
        shapes.append(ctrl.fuzzy.batch_shape + (3,))
    return np.broadcast_shapes(*shapes)[:-1]


def run_episode(ctrl: laws.ControllerParams, scenario: Scenario | None = None) -> Episode:
    """Run one batch of closed-loop episodes and return trajectories and metrics."""
    sc = Scenario() if scenario is None else scenario
    batch = batch_shape(ctrl, sc.plant)
    K, dt = sc.steps, sc.dt
    t = np.arange(K) * dt
    r, r_dot, r_ddot = sc.reference(t)  # (K, 3), evaluated for the whole grid at once
    ps = plant_mod.PlantState.initial(sc.q0, sc.qd0, batch)
    cs = laws.ControllerState.initial(batch)
    # Recorded straight into preallocated arrays of shape sample.shape[:-1] + (K, 3) (what
    # stacking the per-period samples on axis -2 gives), allocated at the first period, when
    # the sample shapes are known; they stay the same for the rest of the episode.
    names = ('q', 'qd', 'u', 'S', 'K_r', 'u_eq', 'u_r')
    update, step, plant_cfg = laws.update, plant_mod.step, sc.plant
    arrays = {}
    for k in range(K):
        out, cs = update(ctrl, cs, t[k], ps.q, ps.qd, r[k], r_dot[k], r_ddot[k])
        q, qd = ps.q, ps.qd
        ps, applied = step(ps, out.u, dt, plant_cfg)
        if k == 0:
            first = (q, qd, applied, out.S, out.K_r, out.u_eq, out.u_r)
            for name, v in zip(names, first):
                v = np.asarray(v)
                arrays[name] = np.empty(v.shape[:-1] + (K, v.shape[-1]), dtype=v.dtype)
            q_rec, qd_rec, u_rec, S_rec, K_r_rec, u_eq_rec, u_r_rec = (
                np.moveaxis(arrays[name], -2, 0) for name in names)   # views, (K, ..., 3)
        q_rec[k] = q
        qd_rec[k] = qd
        u_rec[k] = applied
        S_rec[k] = out.S
        K_r_rec[k] = out.K_r
        u_eq_rec[k] = out.u_eq
        u_r_rec[k] = out.u_r
    full = batch + (K, 3)
    r_b = np.broadcast_to(r, full)
    m = episode_metrics(r_b - arrays['q'], arrays['u'], ctrl, sc, ps.endstop_hits)
    return Episode(t=t, r=r_b, r_dot=np.broadcast_to(r_dot, full), metrics=m, **arrays)
