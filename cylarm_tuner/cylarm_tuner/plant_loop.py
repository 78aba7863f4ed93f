"""The paper scenario in process on any engine of the simulator (native or MuJoCo). No ROS.

The same sequence of calls as the ROS lock-step loop: state k -> controller (batch 1, the
controller node's laws.Controller) -> effort held over dt by the engine's `step`. On the native
engine this reproduces the compiled episode runner (tests/test_mujoco.py checks it), so it is
the way to run the paper scenario on MuJoCo without ROS, for the comparison test and the
report's native-vs-MuJoCo figures.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cylarm_controller_node import schema
from cylarm_controller_node.kernels import U
from cylarm_controller_node.laws import Controller
from cylarm_sim_node import sim_schema, sim_settings

from . import metrics as metrics_mod
from .episode import Scenario, episode_metrics


@dataclass(frozen=True)
class LoopRun:
    """States at t_0..t_K (K+1, 3), the effort applied over each period (K, 3), metrics."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    u: np.ndarray
    r: np.ndarray          # the reference at t_0..t_K-1
    endstop_hits: np.ndarray
    metrics: metrics_mod.Metrics


def sim_values(engine: str = 'native', overrides: dict | None = None) -> dict:
    """The simulator's default parameter values with `engine` and `overrides`."""
    values = {p.name: p.default for p in sim_schema.PARAMS}
    values['engine'] = engine
    values.update(overrides or {})
    return values


def run_loop(values: dict, variant: str = 'ot2fsmc', duration: float = 20.0) -> LoopRun:
    """The paper scenario of `variant` (its shipped parameters) on the simulator parameter set
    `values` (lock-step mode: its `dt`), in process."""
    s = sim_settings.settings(values)
    plant, dt = s.plant, s.step
    ctrl_values = schema.defaults(variant)
    law = Controller(schema.controller_params(ctrl_values))
    K = int(round(duration / dt))
    t = np.arange(K + 1) * dt
    # new arrays: the law kernel takes contiguous writeable rows only (broadcast_to is read-only)
    r, r_dot, r_ddot = (np.array(np.broadcast_to(a, (K + 1, 3)), dtype=float)
                        for a in schema.reference_of(ctrl_values)(t))
    state = plant.initial(s.initial_q, s.initial_qd)
    q, qd, u = np.empty((K + 1, 3)), np.empty((K + 1, 3)), np.empty((K, 3))
    q[0], qd[0] = state.q, state.qd
    for k in range(K):
        cmd = law.step(t[k], q[k], qd[k], r[k], r_dot[k], r_ddot[k])[U]
        state, u[k] = plant.step(state, cmd.copy(), dt)
        q[k + 1], qd[k + 1] = state.q, state.qd
    sc = Scenario(duration=duration, dt=dt, plant=s.config)
    m = episode_metrics(r[:K] - q[:K], u, schema.controller_params(ctrl_values), sc,
                        state.endstop_hits)
    return LoopRun(t=t, q=q, qd=qd, u=u, r=r[:K], endstop_hits=state.endstop_hits.copy(),
                   metrics=m)
