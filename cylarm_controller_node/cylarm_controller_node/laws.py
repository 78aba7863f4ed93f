"""Sliding-mode control laws for the cylindrical arm (paper Eq. 5-19), batch-first, no ROS.

With e = q_d - q (Eq. 5):

    S     = Kp e + Ki z + Kd e_dot,             z = int e dt                       (Eq. 5)
    u_eq  = M Kd^-1 (Kp e_dot + Ki e) + M qdd_d + C(q, qd) qd + G     (nominal model, Eq. 8)
    u_r   = K_r sw(S)                                                             (Eq. 14)
    u     = clip(u_eq + u_r, -u_max, u_max)

Eq. 8 of the paper omits the M qdd_d feed-forward and the text writes u = u_eq - u_r; both are
slips (design notes section 4). With the law above, on the nominal plant
S_dot_i = -(Kd_i / M_ii) (K_r,i sw(S_i) - d_i), so S reaches zero when K_r,i > sup |d_i|.

Variants differ only in K_r: `smc` a constant per joint, `t1fsmc` a type-1 fuzzy K_r with the
rules of Table 1, `t2fsmc` and `ot2fsmc` the interval type-2 fuzzy K_r (Eq. 15-19); ot2fsmc is
the t2fsmc law with the WOA-tuned parameter set.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cylarm_sim_node.dynamics import NOMINAL, PlantParams, gravity

from . import fuzzy

VARIANTS = ('smc', 't1fsmc', 't2fsmc', 'ot2fsmc')
SWITCHING = ('sign', 'sat', 'tanh')


def _arr(x) -> np.ndarray:
    return np.asarray(x, dtype=float)


@dataclass(frozen=True)
class ControllerParams:
    """One law and its parameters; numeric fields may carry leading batch axes.

    kp, ki, kd, kr, phi, effort_limit: (..., 3); fuzzy: prepared fuzzy
    system (required for the fuzzy variants); model: the nominal plant the law inverts.
    """

    variant: str
    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    kr: np.ndarray = field(default_factory=lambda: np.zeros(3))
    switching: str = 'sign'
    phi: np.ndarray = field(default_factory=lambda: _arr((0.05, 0.05, 0.05)))
    effort_limit: np.ndarray = field(default_factory=lambda: _arr((10.0, 10.0, 10.0)))
    fuzzy: fuzzy.PreparedFuzzy | None = None
    model: PlantParams = NOMINAL

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown variant {self.variant!r}; expected one of {', '.join(VARIANTS)}")
        if self.switching not in SWITCHING:
            raise ValueError(
                f"unknown switching function {self.switching!r}; expected one of {', '.join(SWITCHING)}")
        if self.variant != 'smc' and self.fuzzy is None:
            raise ValueError(f'variant {self.variant!r} needs fuzzy parameters')
        for name in ('kp', 'ki', 'kd', 'kr', 'phi', 'effort_limit'):
            object.__setattr__(self, name, _arr(getattr(self, name)))
        # Hoisted out of the update: M Kd^-1 Kp and M Kd^-1 Ki need only these ratios.
        object.__setattr__(self, '_kp_kd', self.kp / self.kd)
        object.__setattr__(self, '_ki_kd', self.ki / self.kd)
        object.__setattr__(self, '_inv_phi', 1.0 / self.phi)
        # The nominal model as M_diag = M0 + M2 q2^2 and C qd + G = a q2 qd1 (qd @ P) + G, so an
        # update is a handful of whole-array operations (no per-joint assembly).
        m = self.model
        a = m.a
        zero = np.zeros_like(a)
        M0 = np.stack(np.broadcast_arrays(m.J13, a, m.m[..., 2]), axis=-1)
        M2 = np.stack(np.broadcast_arrays(a, zero, zero), axis=-1)
        object.__setattr__(self, '_M0', M0)
        object.__setattr__(self, '_M2', M2)
        object.__setattr__(self, '_a', a[..., None])
        object.__setattr__(self, '_G', gravity(m))


# qd @ _P = [2 qd2, -qd1, 0]: the velocity pattern of C(q, qd) qd (Eq. 4).
_P = np.array([[0.0, -1.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 0.0]])


@dataclass(frozen=True)
class ControllerState:
    """Explicit controller memory: the integral z of e, the last output, the last update time.

    `t_prev` is None before the first update; the first update then integrates over dt = 0.
    """

    z: np.ndarray
    u_prev: np.ndarray
    t_prev: float | None = None

    @staticmethod
    def initial(batch=()) -> 'ControllerState':
        shape = tuple(batch) + (3,)
        return ControllerState(z=np.zeros(shape), u_prev=np.zeros(shape), t_prev=None)

    def reset(self) -> 'ControllerState':
        return ControllerState.initial(self.z.shape[:-1])


@dataclass(frozen=True)
class ControlOutput:
    """What one update computed, per joint (..., 3): the effort u and its parts."""

    u: np.ndarray
    e: np.ndarray
    e_dot: np.ndarray
    S: np.ndarray
    K_r: np.ndarray
    u_eq: np.ndarray
    u_r: np.ndarray


def switch(S, kind: str, inv_phi=1.0) -> np.ndarray:
    """sw(S): sign (Eq. 14), or the boundary layers sat(S/phi) and tanh(S/phi)."""
    if kind == 'sign':
        return np.sign(S)
    if kind == 'sat':
        return np.clip(S * inv_phi, -1.0, 1.0)
    if kind == 'tanh':
        return np.tanh(S * inv_phi)
    raise ValueError(f'unknown switching function {kind!r}')


def reaching_gain(p: ControllerParams, e, e_dot) -> np.ndarray:
    """K_r per joint: constant (smc), type-1 fuzzy (t1fsmc) or interval type-2 fuzzy."""
    if p.variant == 'smc':
        return p.kr
    if p.variant == 't1fsmc':
        return fuzzy.t1_gain(p.fuzzy, e, e_dot)
    return fuzzy.it2_gain(p.fuzzy, e, e_dot)


def equivalent_control(p: ControllerParams, e, e_dot, q, qd, rdd) -> np.ndarray:
    """u_eq = M Kd^-1 (Kp e_dot + Ki e) + M qdd_d + C(q, qd) qd + G on the nominal model."""
    q2 = q[..., 1:2]
    v = p._kp_kd * e_dot + p._ki_kd * e + rdd  # the commanded acceleration
    M = p._M0 + p._M2 * (q2 * q2)
    return M * v + (p._a * q2 * qd[..., 0:1]) * (qd @ _P) + p._G


def update(p: ControllerParams, state: ControllerState, t: float, q, qd, r, r_dot, r_ddot
           ) -> tuple[ControlOutput, ControllerState]:
    """One control update at time t from the measured q, qd and the reference r, r_dot, r_ddot.

    The integral advances by the time since the previous update (right rectangle rule), so a
    caller whose updates come at irregular stamps integrates correctly.
    """
    dt = 0.0 if state.t_prev is None else float(t) - state.t_prev
    e = r - q
    e_dot = r_dot - qd
    z = state.z + e * dt
    S = p.kp * e + p.ki * z + p.kd * e_dot  # Eq. 5
    K_r = reaching_gain(p, e, e_dot)
    u_r = K_r * switch(S, p.switching, p._inv_phi)  # Eq. 14, plus sign (e = q_d - q)
    u_eq = equivalent_control(p, e, e_dot, q, qd, r_ddot)
    u = np.minimum(np.maximum(u_eq + u_r, -p.effort_limit), p.effort_limit)
    out = ControlOutput(u=u, e=e, e_dot=e_dot, S=S, K_r=K_r, u_eq=u_eq, u_r=u_r)
    return out, ControllerState(z=z, u_prev=u, t_prev=float(t))

