"""Compiled kernels of the control laws (Eq. 5-14); the fuzzy reaching gain (Eq. 15-19) is
fuzzy_kernels.py.

One implementation used by everything: `law` updates n arms at once, each arm a lane of every
array (cylarm_common/lanes.py): batch 1 in the controller node, a population in the episodes
of the tuner. Its loops run over the arms, so LLVM vectorises them; each arm's arithmetic is
the same operation for operation whatever n is.

Parameters arrive packed (see fuzzy.prepare and laws.ControllerParams): a fuzzy column of
FUZZY_SIZE floats per arm, (FUZZY_SIZE, n), laid out as fuzzy_kernels.py names, and the law
block (CTRL_ROWS, 3n), rows named below.

Compile time (docs/design.md §11): Numba copies and re-processes an inlined function at every call
site, so inlining nested helpers multiplied the work. Inlined at Numba's level are only the
helpers that take arrays (a call would pass each array's struct and count its references) and
the ONE_ARM bodies; every other call is a call to a kernel compiled once, and LLVM inlines the
small ones (the scalar helpers), within the loops it then vectorises.

ONE_ARM: law has its body in an inlined function of n (as plant_kernels.advance and
episode_kernels.episode), which it calls twice, once with the constant 1 and once with n from
its arrays. Single episodes run the first copy, in which LLVM turns each loop over one arm into
straight-line code; a loop over one arm left a loop costs more than the arithmetic in it.
Python's batch-1 calls (laws.update, the controller node) go to law_one and law_one_sine, two
more copies of the body with n = 1 that take fewer arguments.
"""
from __future__ import annotations

import math

import numpy as np

from cylarm_common.jit import kernel   # before numba: it sets up what numba imports (jit.py)
from numba import types

from cylarm_common.dynamics_kernels import inverse

from .fuzzy_kernels import FUZZY_SIZE, IT2_WORK, KR_HALF, it2_reduced, t1_gains

# Law block rows (per joint columns).
KP, KI, KD, KR, INV_PHI, LIMIT, KP_KD, KI_KD, MODEL = range(9)
CTRL_ROWS = 9     # MODEL row: nominal [a, J13, m3] the law inverts (Eq. 8)

SMC, T1, IT2 = 0, 1, 2            # reaching gain kinds
SIGN, SAT, TANH = 0, 1, 2         # switching functions
U, E, E_DOT, S, K_R, U_EQ, U_R = range(7)   # rows of a law output (7, 3n)

@kernel
def switched(S, kind, inv_phi, out):
    """sw(S) element-wise on flat arrays: sign (Eq. 14), or the boundary layers sat(S/phi) and
    tanh(S/phi) (inv_phi of the same length). One loop per kind, so the first two vectorise."""
    if kind == SIGN:
        for c in range(S.shape[0]):
            s = S[c]
            out[c] = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else s)   # sign(NaN) is NaN
    elif kind == SAT:
        for c in range(S.shape[0]):
            v = S[c] * inv_phi[c]
            out[c] = 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)
    else:
        for c in range(S.shape[0]):
            out[c] = math.tanh(S[c] * inv_phi[c])


@kernel
def equivalent(cp, g, e, e_dot, q, qd, r_ddot, u_eq):
    """u_eq = M Kd^-1 (Kp e_dot + Ki e) + M qdd_d + C(q, qd) qd + G (Eq. 8, nominal model), for
    the 3n lanes."""
    n = q.shape[0] // 3
    for i in range(n):
        a, b, c = i, n + i, 2 * n + i
        v0 = cp[KP_KD, a] * e_dot[a] + cp[KI_KD, a] * e[a] + r_ddot[a]
        v1 = cp[KP_KD, b] * e_dot[b] + cp[KI_KD, b] * e[b] + r_ddot[b]
        v2 = cp[KP_KD, c] * e_dot[c] + cp[KI_KD, c] * e[c] + r_ddot[c]
        u_eq[a], u_eq[b], u_eq[c] = inverse(v0, v1, v2, q[b], qd[a], qd[b], cp[MODEL, a],
                                            cp[MODEL, b], cp[MODEL, c], g)


@kernel
def law(cp, fp, kind, switching, g, z, dt, q, qd, r, r_dot, r_ddot, out):
    """One update of n arms (Eq. 5-14): z (3n,) advances in place; q, qd, r, r_dot, r_ddot
    (3n,); out (7, 3n) gets the rows U, E, E_DOT, S, K_R, U_EQ, U_R. ValueError if the lengths
    do not agree."""
    if z.shape[0] == 3:     # batch 1 (ONE_ARM)
        _law(cp, fp, kind, switching, g, z, dt, q, qd, r, r_dot, r_ddot, out, 1)
    else:
        _law(cp, fp, kind, switching, g, z, dt, q, qd, r, r_dot, r_ddot, out, z.shape[0] // 3)


#: Length of the one-arm parameter vector: the law block, the fuzzy column, kind, switching, g.
ONE_SIZE = CTRL_ROWS * 3 + FUZZY_SIZE + 3


@kernel
def law_one(P, z, dt, q, qd, r, r_dot, r_ddot, out):
    """law for one arm as Python calls it (laws.update at batch 1, laws.Controller): the same
    body, the parameters in one vector P (ONE_SIZE,) = the law block (CTRL_ROWS, 3) row by row,
    the fuzzy column (FUZZY_SIZE,), then kind, switching and g (laws.ControllerParams). Numba's
    dispatcher checks and unboxes every argument on every call: 9 here against law's 13."""
    _one_arm(P, z, dt, q, qd, r, r_dot, r_ddot, out)


@kernel
def law_one_sine(P, c, tau, z, dt, q, qd, out):
    """law_one with the sine reference of coefficients c (4, 3) at reference time tau
    (sine_reference) computed in the same call: the controller node's path, one call per state."""
    if c.shape[0] != 4 or c.shape[1] != 3:
        raise ValueError('kernels.law_one_sine: sine coefficients must be (4, 3)')
    ref = np.empty((3, 3))
    sine_reference(tau, c, ref)
    _one_arm(P, z, dt, q, qd, ref[0], ref[1], ref[2], out)


@kernel(inline=True)
def _one_arm(P, z, dt, q, qd, r, r_dot, r_ddot, out):
    if P.shape[0] != ONE_SIZE:
        raise ValueError('kernels.law_one: a parameter vector of the wrong length')
    cp = P[:CTRL_ROWS * 3].reshape((CTRL_ROWS, 3))
    fp = P[CTRL_ROWS * 3:CTRL_ROWS * 3 + FUZZY_SIZE].reshape((FUZZY_SIZE, 1))
    _law(cp, fp, int(P[ONE_SIZE - 3]), int(P[ONE_SIZE - 2]), P[ONE_SIZE - 1], z, dt, q, qd, r,
         r_dot, r_ddot, out, 1)


@kernel(inline=True)
def _law(cp, fp, kind, switching, g, z, dt, q, qd, r, r_dot, r_ddot, out, n):
    m = 3 * n
    if (z.shape[0] != m or q.shape[0] != m or qd.shape[0] != m or r.shape[0] != m
            or r_dot.shape[0] != m or r_ddot.shape[0] != m or out.shape[0] != 7 or out.shape[1] != m
            or cp.shape[0] != CTRL_ROWS or cp.shape[1] != m
            or (kind != SMC and (fp.shape[0] != FUZZY_SIZE or 3 * fp.shape[1] != m))):
        raise ValueError('kernels.law: arrays of lengths that do not agree')
    for c in range(m):
        out[E, c] = r[c] - q[c]
        out[E_DOT, c] = r_dot[c] - qd[c]
    # The fuzzy gains are kept out of line, one function per kind: inlined into the law, their
    # code would slow the other kinds down as well.
    if kind == SMC:
        for c in range(m):
            out[K_R, c] = cp[KR, c]
    elif kind == IT2:                               # Eq. 19
        work = np.empty((IT2_WORK + 6) * n)       # one allocation: y (2, 3n), then scratch
        y = work[:6 * n].reshape(2, m)
        it2_reduced(fp, out[E], out[E_DOT], y, work[6 * n:])
        for j in range(3):
            for i in range(n):
                c = j * n + i
                out[K_R, c] = fp[KR_HALF + j, i] * (y[0, c] - y[1, c])
    else:
        t1_gains(fp, out[E], out[E_DOT], out[K_R])
    for c in range(m):                              # z, then S (Eq. 5)
        zc = z[c] + out[E, c] * dt
        z[c] = zc
        out[S, c] = cp[KP, c] * out[E, c] + cp[KI, c] * zc + cp[KD, c] * out[E_DOT, c]
    switched(out[S], switching, cp[INV_PHI], out[U_R])
    equivalent(cp, g, out[E], out[E_DOT], q, qd, r_ddot, out[U_EQ])
    for c in range(m):                              # u_r = K_r sw(S) (Eq. 14), u clipped
        u_r = out[K_R, c] * out[U_R, c]
        out[U_R, c] = u_r
        u, lim = out[U_EQ, c] + u_r, cp[LIMIT, c]
        out[U, c] = -lim if u < -lim else (lim if u > lim else u)


_F1, _F2 = types.float64[::1], types.float64[:, ::1]
#: The law's one signature (cylarm_common/lanes.py), which laws.py seals it to.
LAW_SIGNATURE = (_F2, _F2, types.int64, types.int64, types.float64, _F1, types.float64, _F1, _F1,
                 _F1, _F1, _F1, _F2)
#: law_one's and law_one_sine's one signature each.
ONE_SIGNATURE = (_F1, _F1, types.float64, _F1, _F1, _F1, _F1, _F1, _F2)
ONE_SINE_SIGNATURE = (_F1, _F2, types.float64, _F1, types.float64, _F1, _F1, _F2)


@kernel
def sine_reference(t, c, out):
    """r, r_dot, r_ddot (rows of out (3, 3)) of r_j = c[0] + c[1] sin(c[2] t + c[3]) per joint."""
    for j in range(3):
        A, w = c[1, j], c[2, j]
        arg = w * t + c[3, j]
        s, co = math.sin(arg), math.cos(arg)
        out[0, j] = c[0, j] + A * s
        out[1, j] = A * w * co
        out[2, j] = -A * w * w * s
