"""Compiled scalar kernels of the arm model (paper Eq. 1-4), shared by the plant and the laws.

Each function works on one arm and returns its three joint components; the batch loops live in
the callers' kernels. The model parameters enter as a = m2 + 4 m3, J13 = J1 + J2 + J3, m3, g
(see dynamics.py for the equations and the two slips of the paper they resolve).
"""
from __future__ import annotations

from .jit import kernel


@kernel
def forward(rhs0, rhs1, rhs2, q2, qd1, qd2, a, J13, m3, g):
    """qdd = M(q)^-1 (rhs - C(q, qd) qd - G) with rhs = tau + d (Eq. 1-4)."""
    qdd0 = (rhs0 - 2.0 * a * q2 * qd1 * qd2) / (J13 + a * q2 * q2)
    qdd1 = rhs1 / a + q2 * qd1 * qd1
    qdd2 = rhs2 / m3 + g
    return qdd0, qdd1, qdd2


@kernel
def inverse(v0, v1, v2, q2, qd1, qd2, a, J13, m3, g):
    """M(q) v + C(q, qd) qd + G (Eq. 4): the effort that gives acceleration v."""
    c = a * q2 * qd1   # C(q, qd) qd = c [2 qd2, -qd1, 0]
    u0 = (J13 + a * (q2 * q2)) * v0 + c * (2.0 * qd2)
    u1 = a * v1 + c * -qd1
    u2 = m3 * v2 - m3 * g
    return u0, u1, u2


@kernel
def forward_batch(q, qd, rhs, model, g, out):
    """forward() for rows of (n, 3) arrays; model rows are [a, J13, m3]."""
    for i in range(q.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = forward(
            rhs[i, 0], rhs[i, 1], rhs[i, 2], q[i, 1], qd[i, 0], qd[i, 1],
            model[i, 0], model[i, 1], model[i, 2], g)
