"""REFERENCE ORACLE, used only by the tests (tests/test_equality.py): the plain NumPy control laws
(Eq. 5-14), as the package ran it before its compiled kernels. The kernels must reproduce it to
1e-12; data classes and validation are the package's own.
"""
from __future__ import annotations

import numpy as np

from cylarm_controller_node import laws as _laws
from cylarm_controller_node.laws import ControllerState, ControlOutput
from cylarm_common.dynamics import gravity

from . import fuzzy


def _arr(x) -> np.ndarray:
    return np.asarray(x, dtype=float)


class ControllerParams(_laws.ControllerParams):
    """The package's ControllerParams holding the oracle's PreparedFuzzy (and its old constants)."""

    def __post_init__(self):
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
    gain = {'smc': None, 't1fsmc': fuzzy.t1_gain}.get(p.variant, fuzzy.it2_gain)
    return p.kr if gain is None else gain(p.fuzzy, e, e_dot)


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
    return out, ControllerState(z=z, t_prev=float(t))

