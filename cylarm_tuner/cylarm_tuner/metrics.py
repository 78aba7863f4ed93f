"""Tracking and effort metrics of sampled episodes, batch-first, no ROS.

Inputs are sampled at the control period dt: e and u of shape (..., K, 3), time axis second to
last, leading axes a batch. Integrals are right-rectangle sums over the K samples (each sample
holds for one period, as the effort does).
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

DEFAULT_SETTLE_TIME = 5.0  # s; the paper scenario's initial transient is over well before


@dataclass(frozen=True)
class Metrics:
    """Per episode: scalars have shape (...), per-joint figures (..., 3)."""

    #: paper cost f = sqrt(int sum_j e_j^2 dt) (Eq. 28), joints summed (rad and m mix)
    cost: np.ndarray
    cost_joint: np.ndarray  # sqrt(int e_j^2 dt) per joint
    cost_transient: np.ndarray  # f over [0, settle_time)
    cost_steady: np.ndarray  # f over [settle_time, end]; nan if the episode ends before
    rmse: np.ndarray  # root mean square error per joint
    iae: np.ndarray  # int |e_j| dt
    ise: np.ndarray  # int e_j^2 dt
    max_error_steady: np.ndarray  # max |e_j| after settle_time; nan if none
    chattering: np.ndarray  # total variation sum_k |u_k - u_(k-1)| per joint, at the period dt
    energy_net: np.ndarray  # int (u_j - G_j)^2 dt: control energy net of the gravity load
    saturated: np.ndarray  # fraction of periods with |u_j| at the effort limit
    endstop_hits: np.ndarray  # end-stop contacts per joint

    def item(self, index) -> 'Metrics':
        """The metrics of one batch element."""
        return Metrics(**{f.name: np.asarray(getattr(self, f.name))[index] for f in fields(self)})

    def as_dict(self) -> dict:
        return {f.name: np.asarray(getattr(self, f.name)) for f in fields(self)}


def paper_cost(ise) -> np.ndarray:
    """f = sqrt(sum_j ise_j) (Eq. 28) from the per-joint integrals ise (..., 3) of e_j^2."""
    return np.sqrt(np.asarray(ise).sum(axis=-1))


def compute(e, u, dt: float, effort_limit=10.0, gravity_load=(0.0, 0.0, 0.0),
            settle_time: float = DEFAULT_SETTLE_TIME, endstop_hits=None) -> Metrics:
    """Metrics of sampled errors e and applied efforts u, both (..., K, 3).

    `gravity_load` is the effort that holds the arm against gravity (G of Eq. 4); the energy is
    reported net of it, because on joint 3 it dominates whatever the controller does.
    """
    e = np.asarray(e, dtype=float)
    u = np.asarray(u, dtype=float)
    K = e.shape[-2]
    k_settle = min(K, int(round(settle_time / dt)))
    e2 = e * e
    ise = e2.sum(axis=-2) * dt
    ise_tr = e2[..., :k_settle, :].sum(axis=(-2, -1)) * dt
    steady = np.abs(e[..., k_settle:, :])
    if steady.shape[-2]:
        ise_ss = e2[..., k_settle:, :].sum(axis=(-2, -1)) * dt
        max_ss = steady.max(axis=-2)
    else:  # no sample after settle_time: the steady-state figures are undefined, not 0
        ise_ss = np.full(e.shape[:-2], np.nan)
        max_ss = np.full(e.shape[:-2] + (3,), np.nan)
    limit = np.asarray(effort_limit, dtype=float)
    if limit.ndim:
        limit = limit[..., None, :]
    du = np.abs(np.diff(u, axis=-2)).sum(axis=-2)
    net = u - np.asarray(gravity_load, dtype=float)[..., None, :]
    hits = np.zeros(e.shape[:-2] + (3,), np.int64) if endstop_hits is None else endstop_hits
    return Metrics(
        cost=paper_cost(ise),
        cost_joint=np.sqrt(ise),
        cost_transient=np.sqrt(ise_tr),
        cost_steady=np.sqrt(ise_ss),
        rmse=np.sqrt(e2.mean(axis=-2)),
        iae=np.abs(e).sum(axis=-2) * dt,
        ise=ise,
        max_error_steady=max_ss,
        chattering=du,
        energy_net=(net * net).sum(axis=-2) * dt,
        saturated=(np.abs(u) >= limit * (1.0 - 1e-12)).mean(axis=-2),
        endstop_hits=np.asarray(hits),
    )
