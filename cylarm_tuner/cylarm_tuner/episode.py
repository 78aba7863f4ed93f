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
from cylarm_common.dynamics import gravity
from cylarm_common.jit import batch_index

from . import episode_kernels as K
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


@dataclass(frozen=True)
class Costs:
    """What the tuner needs of a batch of episodes, without trajectories (run_costs)."""

    cost: np.ndarray          # (...) paper cost f (Eq. 28), as metrics.Metrics.cost
    chattering: np.ndarray    # (..., 3) total variation of the applied effort per joint
    endstop_hits: np.ndarray  # (..., 3)


def batch_shape(ctrl: laws.ControllerParams, cfg: plant_mod.PlantConfig) -> tuple:
    """The broadcast batch shape of a controller parameter set and a plant configuration."""
    shapes = [ctrl.batch_shape, cfg.batch_shape]
    if ctrl.fuzzy is not None:
        shapes.append(ctrl.fuzzy.batch_shape)
    return np.broadcast_shapes(*shapes)


def episode_metrics(e, u, ctrl: laws.ControllerParams, sc: Scenario, endstop_hits=None):
    """Metrics of sampled e and applied u under `ctrl` in scenario `sc` (in process or via ROS):
    saturation against the tighter of the two effort limits, energy net of the nominal gravity
    load the controller compensates."""
    return metrics_mod.compute(e, u, sc.dt,
                               effort_limit=np.minimum(ctrl.effort_limit, sc.plant.effort_limit),
                               gravity_load=gravity(ctrl.model), settle_time=sc.settle_time,
                               endstop_hits=endstop_hits)


def _run(ctrl: laws.ControllerParams, sc: Scenario, record: bool, threads: bool = False):
    """(batch, t, reference, rec or acc, hits) of the compiled episodes of `ctrl` in `sc`."""
    batch = batch_shape(ctrl, sc.plant)
    n = int(np.prod(batch, dtype=np.int64))
    K_, dt = sc.steps, sc.dt
    t = np.arange(K_) * dt
    ref = [np.ascontiguousarray(np.broadcast_to(a, (K_, 3)), dtype=float)
           for a in sc.reference(t)]   # (K, 3) each, the whole grid in one call
    q = np.array(np.broadcast_to(np.asarray(sc.q0, dtype=float), (n, 3)))
    qd = np.array(np.broadcast_to(np.asarray(sc.qd0, dtype=float), (n, 3)))
    hits = np.zeros((n, 3), np.int64)
    rec = np.empty((n, K_, 7, 3) if record else (1, 1, 7, 3))
    acc = np.zeros((n, 2, 3))
    fuzzy_batch = ctrl.fuzzy.batch_shape if ctrl.fuzzy is not None else ()
    cfg = sc.plant
    (K.run_threads if threads else K.run)(
        ctrl._rows, batch_index(ctrl.batch_shape, batch), ctrl._fuzzy_rows,
        batch_index(fuzzy_batch, batch), ctrl._kind, ctrl._switching, float(ctrl.model.g),
        cfg._rows, batch_index(cfg.batch_shape, batch), float(cfg.params.g),
        not cfg.disturbance_free, int(cfg.substeps), t, float(dt), *ref, q, qd, hits, rec,
        record, acc)
    return batch, t, ref, rec, acc, hits.reshape(batch + (3,))


def run_episode(ctrl: laws.ControllerParams, scenario: Scenario | None = None) -> Episode:
    """Run one batch of closed-loop episodes and return trajectories and metrics."""
    sc = Scenario() if scenario is None else scenario
    batch, t, (r, r_dot, _), rec, _, hits = _run(ctrl, sc, record=True)
    full = batch + (sc.steps, 3)
    names = ('q', 'qd', 'u', 'S', 'K_r', 'u_eq', 'u_r')   # the REC_* rows, in order
    arrays = {name: rec[:, :, row].reshape(full) for row, name in enumerate(names)}
    r_b = np.broadcast_to(r, full)
    m = episode_metrics(r_b - arrays['q'], arrays['u'], ctrl, sc, hits)
    return Episode(t=t, r=r_b, r_dot=np.broadcast_to(r_dot, full), metrics=m, **arrays)


def run_costs(ctrl: laws.ControllerParams, scenario: Scenario | None = None,
              threads: bool = False) -> Costs:
    """The paper cost and chattering of a batch of episodes, without recording trajectories.

    Equal to run_episode(...).metrics.cost and .chattering (the same sums, taken as the episode
    runs). threads=True spreads the batch over Numba's threads (workqueue layer).
    """
    sc = Scenario() if scenario is None else scenario
    batch, _, _, _, acc, hits = _run(ctrl, sc, record=False, threads=threads)
    ise = acc[:, K.ACC_E2].reshape(batch + (3,)) * sc.dt
    return Costs(cost=metrics_mod.paper_cost(ise),
                 chattering=acc[:, K.ACC_TV].reshape(batch + (3,)), endstop_hits=hits)


@dataclass(frozen=True)
class Replay:
    """An effort sequence replayed open loop: states at t_0..t_K (K+1, 3), applied effort (K, 3),
    the reference at t_0..t_K-1 and the metrics of the K samples (as run_episode's)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    u: np.ndarray
    r: np.ndarray
    endstop_hits: np.ndarray
    metrics: metrics_mod.Metrics


def replay(u, scenario: Scenario | None = None) -> Replay:
    """The effort sequence u (K, 3), u[k] held over [t_k, t_k + dt], through the simulator's own
    plant step (plant.step: saturation, held-effort RK4, end stops, disturbance): an open-loop
    "controller". Sampling and metrics as run_episode: e_k = r(t_k) - q(t_k), k = 0..K-1."""
    sc = Scenario() if scenario is None else scenario
    u = np.asarray(u, dtype=float)
    if u.shape != (sc.steps, 3):
        raise ValueError(f'expected an effort sequence of shape ({sc.steps}, 3), got {u.shape}')
    K, cfg = sc.steps, sc.plant
    t = np.arange(K + 1) * sc.dt
    state = plant_mod.PlantState.initial(sc.q0, sc.qd0)
    q, qd, applied = np.empty((K + 1, 3)), np.empty((K + 1, 3)), np.empty((K, 3))
    q[0], qd[0] = state.q, state.qd
    for k in range(K):
        state, applied[k] = plant_mod.step(state, u[k], sc.dt, cfg)
        q[k + 1], qd[k + 1] = state.q, state.qd
    r = np.broadcast_to(sc.reference(t[:K])[0], (K, 3))
    m = metrics_mod.compute(r - q[:K], applied, sc.dt, effort_limit=cfg.effort_limit,
                            gravity_load=gravity(cfg.params), settle_time=sc.settle_time,
                            endstop_hits=state.endstop_hits)
    return Replay(t=t, q=q, qd=qd, u=applied, r=np.array(r), endstop_hits=state.endstop_hits.copy(),
                  metrics=m)
