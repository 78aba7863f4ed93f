"""The in-process episode runner: plant + reference + controller, batched, no ROS.

Every control period dt (the paper's Ts = 10 ms by default): sample q, qd at t_k, compute the
effort from the reference at t_k, hold it over [t_k, t_k + dt] while the plant integrates. The
ROS lock-step loop (simulator node + controller node) performs the same sequence of calls, so
its trajectories equal this runner's.

Batch axes broadcast between the controller parameters and the plant: a population of P
parameter sets against S plant scenarios is controller fields of shape (P, 1, 3) and plant
fields of shape (1, S, 3), giving episodes of batch shape (P, S).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from cylarm_controller_node import laws
from cylarm_controller_node.reference import paper
from cylarm_sim_node import plant as plant_mod
from cylarm_sim_node.dynamics import gravity

from . import metrics as metrics_mod


@dataclass(frozen=True)
class Scenario:
    """What an episode runs: reference, duration, control period, plant, initial state."""

    reference: Callable = field(default_factory=paper)
    duration: float = 20.0  # s
    dt: float = 0.01  # s, control period (the paper's Ts)
    plant: plant_mod.PlantConfig = field(default_factory=plant_mod.PlantConfig)
    q0: tuple = (0.0, 0.0, 0.0)
    qd0: tuple = (0.0, 0.0, 0.0)
    settle_time: float = metrics_mod.DEFAULT_SETTLE_TIME

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.dt))


@dataclass(frozen=True)
class Episode:
    """Sampled trajectories (..., K, 3) at t (K,), and their metrics."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    r: np.ndarray
    r_dot: np.ndarray
    u: np.ndarray  # effort as applied by the plant (after its saturation)
    S: np.ndarray
    K_r: np.ndarray
    u_eq: np.ndarray
    u_r: np.ndarray
    metrics: metrics_mod.Metrics

    @property
    def e(self) -> np.ndarray:
        return self.r - self.q


def batch_shape(ctrl: laws.ControllerParams, cfg: plant_mod.PlantConfig) -> tuple:
    """The broadcast batch shape of a controller parameter set and a plant configuration."""
    d = cfg.disturbance
    arrays = [ctrl.kp, ctrl.ki, ctrl.kd, ctrl.kr, ctrl.phi, ctrl.effort_limit, ctrl.model.m,
              ctrl.model.J, cfg.params.m, cfg.params.J, cfg.effort_limit, cfg.q_min, cfg.q_max,
              d.sine_amplitude, d.sine_omega, d.sine_phase, d.step_magnitude, d.step_time]
    shapes = [a.shape for a in arrays]
    if ctrl.fuzzy is not None:
        shapes.append(ctrl.fuzzy.batch_shape + (3,))
    return np.broadcast_shapes(*shapes)[:-1]


def episode_metrics(e, u, ctrl: laws.ControllerParams, sc: Scenario, endstop_hits=None):
    """Metrics of sampled e and applied u under `ctrl` in scenario `sc` (in process or via ROS):
    saturation against the tighter of the two effort limits, energy net of the nominal gravity
    load the controller compensates."""
    return metrics_mod.compute(e, u, sc.dt,
                               effort_limit=np.minimum(ctrl.effort_limit, sc.plant.effort_limit),
                               gravity_load=gravity(ctrl.model), settle_time=sc.settle_time,
                               endstop_hits=endstop_hits)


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
