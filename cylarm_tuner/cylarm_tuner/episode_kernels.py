"""Compiled closed-loop episodes: kernels.law and plant_kernels.advance, period after period.

Every control period dt: sample q, qd at t_k, compute the effort from the reference at t_k
(Eq. 5-19), hold it over [t_k, t_k + dt] while the plant integrates (Eq. 1-4). The calls are the
ones `laws.update` and `plant.step` make, so the results equal a loop over those.

The episodes of a batch run side by side, each a lane of every array (cylarm_common/lanes.py),
in chunks of lanes (a leading axis of every per-episode array): one period of a whole chunk is
a few short loops over its episodes, which LLVM vectorises, and a chunk's data stays in cache.

`run` records the trajectories (rec (K, 7, 3n) per chunk, rows REC_*) or, with record=False,
only the sums the tuning cost needs (acc (2, 3n) per chunk: sum_k e^2 and the total variation
sum_k |u_k - u_(k-1)| of the applied effort, both per joint; Eq. 28 and metrics.py).
"""
from __future__ import annotations

import numba
import numpy as np

from cylarm_controller_node import kernels as law_kernels
from cylarm_common.jit import kernel
from cylarm_sim_node.plant_kernels import advance

REC_Q, REC_QD, REC_U, REC_S, REC_K_R, REC_U_EQ, REC_U_R = range(7)
ACC_E2, ACC_TV = 0, 1
_RECORDED = ((REC_S, law_kernels.S), (REC_K_R, law_kernels.K_R), (REC_U_EQ, law_kernels.U_EQ),
             (REC_U_R, law_kernels.U_R))


@kernel
def episode(cp, fp, kind, switching, g_model, pc, g_plant, disturbed, substeps, t, dt,
            r, r_dot, r_ddot, q, qd, hits, rec, record, acc):
    """The episodes of one chunk of n lanes from q, qd (3n,), advanced in place; hits (3n,)
    counts end-stops; r, r_dot, r_ddot (K, 3): the reference at each t_k, the same for every
    episode (_episode; batch 1 with n a constant, as kernels.py describes under ONE_ARM)."""
    if q.shape[0] == 3:
        _episode(cp, fp, kind, switching, g_model, pc, g_plant, disturbed, substeps, t, dt,
                 r, r_dot, r_ddot, q, qd, hits, rec, record, acc, 1)
    else:
        _episode(cp, fp, kind, switching, g_model, pc, g_plant, disturbed, substeps, t, dt,
                 r, r_dot, r_ddot, q, qd, hits, rec, record, acc, q.shape[0] // 3)


@kernel(inline=True)
def _episode(cp, fp, kind, switching, g_model, pc, g_plant, disturbed, substeps, t, dt,
             r, r_dot, r_ddot, q, qd, hits, rec, record, acc, n):
    m = 3 * n
    z = np.zeros(m)
    out = np.empty((7, m))
    ref = np.empty((3, m))     # this period's reference in lanes
    tau = np.empty(m)
    tau_prev = np.empty(m)
    t_prev = 0.0
    t_plant = 0.0
    for k in range(t.shape[0]):
        dt_law = 0.0 if k == 0 else t[k] - t_prev   # the first update integrates over dt = 0
        for j in range(3):
            a, b, c = r[k, j], r_dot[k, j], r_ddot[k, j]
            for i in range(n):
                ref[0, j * n + i], ref[1, j * n + i], ref[2, j * n + i] = a, b, c
        law_kernels.law(cp, fp, kind, switching, g_model, z, dt_law, q, qd, ref[0], ref[1],
                        ref[2], out)
        t_prev = t[k]
        if record:
            for col in range(m):
                rec[k, REC_Q, col] = q[col]
                rec[k, REC_QD, col] = qd[col]
        else:
            for col in range(m):
                e = out[law_kernels.E, col]
                acc[ACC_E2, col] += e * e
        advance(q, qd, hits, pc, out[law_kernels.U], tau, t_plant, dt, substeps, g_plant,
                disturbed)
        t_plant = t_plant + dt
        if record:
            for col in range(m):
                rec[k, REC_U, col] = tau[col]
            for to, row in _RECORDED:
                for col in range(m):
                    rec[k, to, col] = out[row, col]
        elif k > 0:
            for col in range(m):
                acc[ACC_TV, col] += abs(tau[col] - tau_prev[col])
                tau_prev[col] = tau[col]
        else:
            for col in range(m):
                tau_prev[col] = tau[col]


def run(cp, fp, kind, switching, g_model, pc, g_plant, disturbed, substeps, t, dt, r, r_dot,
        r_ddot, q, qd, hits, rec, record, acc):
    """episode() for every chunk c of the batch, one call each (a chunk takes milliseconds, a
    call microseconds): cp, pc (C, rows, 3n), fp (C, FUZZY_SIZE, n), q, qd, hits (C, 3n) in
    place, rec (C, K, 7, 3n) when recording, else acc (C, 2, 3n)."""
    for c in range(q.shape[0]):
        episode(cp[c], fp[c], kind, switching, g_model, pc[c], g_plant, disturbed, substeps, t,
                dt, r, r_dot, r_ddot, q[c], qd[c], hits[c], rec[c if record else 0], record,
                acc[c])


def _run_threads(cp, fp, kind, switching, g_model, pc, g_plant, disturbed, substeps, t, dt, r,
                 r_dot, r_ddot, q, qd, hits, rec, record, acc):
    per_chunk = 1 if record else 0     # (an index expression that parfor lowering can type)
    for c in numba.prange(q.shape[0]):
        episode(cp[c], fp[c], kind, switching, g_model, pc[c], g_plant, disturbed, substeps, t,
                dt, r, r_dot, r_ddot, q[c], qd[c], hits[c], rec[c * per_chunk], record, acc[c])


#: `run` over threads, a chunk each (Numba's workqueue layer: no OpenMP, so fork-safe).
#: Compiled on first use; bench/bench_tune.py measures it against `run`.
run_threads = numba.njit(cache=True, error_model='numpy', parallel=True)(_run_threads)
