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
from cylarm_common.lanes import batch_index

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


#: Episodes per chunk at most (episode_kernels: a chunk's lanes run side by side and its data
#: stays in cache).
CHUNK = 32


def chunks(n: int) -> tuple[int, int]:
    """(C, m): n episodes as C chunks of m lanes, m a multiple of 4 from n = 2 on (4 lanes per
    vector instruction: no scalar remainder in the kernels' loops); batch 1 is one lane."""
    if n == 1:
        return 1, 1
    c = -(-n // CHUNK)
    return c, 4 * -(-n // (4 * c))


def _chunked(a: np.ndarray, c: int, m: int, per_joint: bool = True) -> np.ndarray:
    """Per-episode arrays (c * m, ..., k) -> c chunks of m lanes (cylarm_common/lanes.py):
    per joint (k = 3) (c, ..., 3m), joint j of lane i in column j * m + i; else (c, ..., k, m)."""
    a = np.array(np.moveaxis(a.reshape((c, m) + a.shape[1:]), 1, -1), order='C')   # new, writeable
    return a.reshape(a.shape[:-2] + (-1,)) if per_joint else a


def _episodes(a: np.ndarray, n: int) -> np.ndarray:
    """(c, ..., 3m) per-joint lanes of the chunks -> (n, ..., 3) per episode (a view when c = 1)."""
    c, m = a.shape[0], a.shape[-1] // 3
    a = np.moveaxis(a.reshape(a.shape[:-1] + (3, m)), -1, 1)      # (c, m, ..., 3)
    return a.reshape((c * m,) + a.shape[2:])[:n]


def _run(ctrl: laws.ControllerParams, sc: Scenario, record: bool):
    """(batch, t, reference, rec or acc, hits) of the compiled episodes of `ctrl` in `sc`:
    rec (n, K, 7, 3) when recording, acc (n, 2, 3) otherwise, hits batch + (3,)."""
    batch = batch_shape(ctrl, sc.plant)
    n = int(np.prod(batch, dtype=np.int64))
    c, m = chunks(n)
    K_, dt = sc.steps, sc.dt
    t = np.arange(K_) * dt
    ref = [np.ascontiguousarray(np.broadcast_to(a, (K_, 3)), dtype=float)
           for a in sc.reference(t)]   # (K, 3) each, the whole grid in one call
    cfg = sc.plant
    if n == 1:    # one lane: the packed rows are the lanes (every table has one row)
        tables = (ctrl._rows[:1], ctrl._fuzzy_rows[:1].reshape(1, -1, 1), cfg._rows[:1])
        state = [np.array(x, dtype=float).reshape(1, 3) for x in (sc.q0, sc.qd0)]
    else:         # episode e is lane e % m of chunk e // m; the lanes past n repeat episode 0
        pick = np.arange(c * m)
        pick[n:] = 0
        tables = (_chunked(ctrl._rows[batch_index(ctrl.batch_shape, batch)[pick]], c, m),
                  _chunked(ctrl._fuzzy_rows[batch_index(ctrl._fuzzy_batch, batch)[pick]], c, m,
                           per_joint=False),
                  _chunked(cfg._rows[batch_index(cfg.batch_shape, batch)[pick]], c, m))
        state = [_chunked(np.broadcast_to(np.asarray(x, dtype=float), (c * m, 3)), c, m)
                 for x in (sc.q0, sc.qd0)]
    hits = np.zeros((c, 3 * m), np.int64)
    rec = np.empty((c, K_, 7, 3 * m) if record else (1, 1, 1, 1))
    acc = np.zeros((c, 2, 3 * m))
    flags = np.array([not cfg.disturbance_free, not cfg.friction_free, not cfg.noise_free,
                      cfg.max_delay], dtype=np.int64)
    K.run(
        tables[0], tables[1], ctrl._kind, ctrl._switching, float(ctrl.model.g), tables[2],
        float(cfg.params.g), flags, int(cfg.substeps), t, float(dt), *ref, *state, hits, rec,
        record, acc)
    # The recording in one copy as (n, K, 7, 3): each episode's trajectories contiguous, the
    # layout the metrics' NumPy sums were always taken over (their rounding depends on it).
    rec = np.ascontiguousarray(_episodes(rec, n)) if record else None
    return (batch, t, ref, rec, _episodes(acc, n),
            _episodes(hits, n).reshape(batch + (3,)))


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


def run_costs(ctrl: laws.ControllerParams, scenario: Scenario | None = None) -> Costs:
    """The paper cost and chattering of a batch of episodes, without recording trajectories.

    Equal to run_episode(...).metrics.cost and .chattering (the same sums, taken as the episode
    runs).
    """
    sc = Scenario() if scenario is None else scenario
    batch, _, _, _, acc, hits = _run(ctrl, sc, record=False)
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
