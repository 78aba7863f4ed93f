"""Compiled closed-loop episodes: kernels.law and plant_kernels.advance, period after period.

Every control period dt: sample q, qd at t_k, compute the effort from the reference at t_k
(Eq. 5-19), hold it over [t_k, t_k + dt] while the plant integrates (Eq. 1-4). The calls are the
ones `laws.update` and `plant.step` make, so the results equal a loop over those.

`run` records the trajectories (rec (n, K, 7, 3), rows REC_*) or, with record=False, only the
sums the tuning cost needs (acc (n, 2, 3): sum_k e^2 and the total variation sum_k |u_k -
u_(k-1)| of the applied effort, both per joint; Eq. 28 and metrics.py).
"""
from __future__ import annotations

import numba
import numpy as np

from cylarm_controller_node import kernels as law_kernels
from cylarm_common.jit import kernel
from cylarm_sim_node.plant_kernels import advance

REC_Q, REC_QD, REC_U, REC_S, REC_K_R, REC_U_EQ, REC_U_R = range(7)
ACC_E2, ACC_TV = 0, 1


@kernel
def episode(cp, fp, kind, switching, g_model, pc, g_plant, disturbed, substeps, t, dt,
            r, r_dot, r_ddot, q, qd, hits, rec, record, acc):
    """One episode of one arm from q, qd (3,), advanced in place; hits (3,) counts end-stops."""
    z = np.zeros(3)
    out = np.empty((7, 3))
    tau = np.empty(3)
    u = np.empty(3)
    tau_prev = np.empty(3)
    w = np.empty(law_kernels.GRADES)
    t_prev = 0.0
    t_plant = 0.0
    for k in range(t.shape[0]):
        dt_law = 0.0 if k == 0 else t[k] - t_prev   # the first update integrates over dt = 0
        law_kernels.law(cp, fp, kind, switching, g_model, z, dt_law, q, qd, r[k], r_dot[k],
                        r_ddot[k], out, w)
        t_prev = t[k]
        if record:
            for j in range(3):
                rec[k, REC_Q, j] = q[j]
                rec[k, REC_QD, j] = qd[j]
        else:
            for j in range(3):
                e = out[law_kernels.E, j]
                acc[ACC_E2, j] += e * e
        for j in range(3):
            u[j] = out[law_kernels.U, j]
        advance(q, qd, hits, pc, u, tau, t_plant, dt, substeps, g_plant, disturbed)
        t_plant = t_plant + dt
        if record:
            for j in range(3):
                rec[k, REC_U, j] = tau[j]
                rec[k, REC_S, j] = out[law_kernels.S, j]
                rec[k, REC_K_R, j] = out[law_kernels.K_R, j]
                rec[k, REC_U_EQ, j] = out[law_kernels.U_EQ, j]
                rec[k, REC_U_R, j] = out[law_kernels.U_R, j]
        else:
            for j in range(3):
                if k > 0:
                    acc[ACC_TV, j] += abs(tau[j] - tau_prev[j])
                tau_prev[j] = tau[j]


def _run(cp, ci, fp, fi, kind, switching, g_model, pc, pi, g_plant, disturbed, substeps, t, dt,
         r, r_dot, r_ddot, q, qd, hits, rec, record, acc):
    """episode() for every arm i of the batch (q, qd, hits (n, 3) in place; rec (n, K, 7, 3)
    when recording, else acc (n, 2, 3)); arm i uses cp[ci[i]], fp[fi[i]], pc[pi[i]]."""
    for i in numba.prange(q.shape[0]):
        episode(cp[ci[i]], fp[fi[i]], kind, switching, g_model, pc[pi[i]], g_plant, disturbed,
                substeps, t, dt, r, r_dot, r_ddot, q[i], qd[i], hits[i],
                rec[i if record else 0], record, acc[i])


run = kernel(_run)   # serial: prange is a plain range without parallel=True
#: The same over threads (Numba's workqueue layer: no OpenMP, so fork-safe). Compiled on first
#: use; bench/bench_tune.py measures it against `run`.
run_threads = numba.njit(cache=True, error_model='numpy', parallel=True)(_run)
