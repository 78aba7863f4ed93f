"""Compiled closed-loop episodes: kernels.law and plant_kernels.advance, period after period.

Every control period dt: sample q, qd at t_k (as the encoders report them: plant_kernels.measure,
when the plant has noise), compute the effort from the reference at t_k (Eq. 5-19), hold the
effort the actuator applies (plant_kernels.delayed, when it has a delay) over [t_k, t_k + dt]
while the plant integrates (Eq. 1-4). The calls are the ones `laws.update`, `plant.measure` and
`plant.step` make, so the results equal a loop over those.

The episodes of a batch run side by side, each a lane of every array (cylarm_common/lanes.py),
in chunks of lanes (a leading axis of every per-episode array): one period of a whole chunk is
a few short loops over its episodes, which LLVM vectorises, and a chunk's data stays in cache.

`run` records the trajectories (rec (K, 7, 3n) per chunk, rows REC_*) or, with record=False,
only the sums the tuning cost needs (acc (2, 3n) per chunk: sum_k e^2 and the total variation
sum_k |u_k - u_(k-1)| of the applied effort, both per joint; Eq. 28 and metrics.py). The error
of the cost is the true one, r - q, whatever the controller saw.
"""
from __future__ import annotations

import numpy as np

from cylarm_controller_node import kernels as law_kernels
from cylarm_common.jit import kernel
from cylarm_sim_node.plant_kernels import advance, delayed, measure

REC_Q, REC_QD, REC_U, REC_S, REC_K_R, REC_U_EQ, REC_U_R = range(7)
ACC_E2, ACC_TV = 0, 1
_RECORDED = ((REC_S, law_kernels.S), (REC_K_R, law_kernels.K_R), (REC_U_EQ, law_kernels.U_EQ),
             (REC_U_R, law_kernels.U_R))


@kernel
def episode(cp, fp, kind, switching, g_model, pc, g_plant, plant_flags, substeps, t, dt,
            r, r_dot, r_ddot, q, qd, hits, rec, record, acc):
    """The episodes of one chunk of n lanes from q, qd (3n,), advanced in place; hits (3n,)
    counts end-stops; r, r_dot, r_ddot (K, 3): the reference at each t_k, the same for every
    episode; plant_flags (4,) int64: disturbed, rough (friction), noisy, and the longest delay
    in periods (_episode; batch 1 with n a constant, as kernels.py describes under ONE_ARM)."""
    if q.shape[0] == 3:
        _episode(cp, fp, kind, switching, g_model, pc, g_plant, plant_flags, substeps, t, dt,
                 r, r_dot, r_ddot, q, qd, hits, rec, record, acc, 1)
    else:
        _episode(cp, fp, kind, switching, g_model, pc, g_plant, plant_flags, substeps, t, dt,
                 r, r_dot, r_ddot, q, qd, hits, rec, record, acc, q.shape[0] // 3)


@kernel(inline=True)
def _episode(cp, fp, kind, switching, g_model, pc, g_plant, plant_flags, substeps, t, dt,
             r, r_dot, r_ddot, q, qd, hits, rec, record, acc, n):
    m = 3 * n
    disturbed, rough, noisy = plant_flags[0] != 0, plant_flags[1] != 0, plant_flags[2] != 0
    delay = plant_flags[3]
    line = np.zeros((delay + 1, m if delay > 0 else 0))   # the actuators' delay line
    applied = np.empty(m if delay > 0 else 0)
    qm, qdm = np.empty(m if noisy else 0), np.empty(m if noisy else 0)   # as measured
    z = np.zeros(m)
    out = np.empty((7, m))
    ref = np.empty((3, m))     # this period's reference in lanes
    tau = np.empty(m)
    tau_prev = np.empty(m)
    t_prev = 0.0
    t_plant = 0.0
    # what the law reads and what the plant is given (one call site of each kernel: another
    # would be compiled again)
    q_law, qd_law = (qm, qdm) if noisy else (q, qd)
    u_law = out[law_kernels.U]
    u_plant = applied if delay > 0 else u_law
    for k in range(t.shape[0]):
        dt_law = 0.0 if k == 0 else t[k] - t_prev   # the first update integrates over dt = 0
        for j in range(3):
            a, b, c = r[k, j], r_dot[k, j], r_ddot[k, j]
            for i in range(n):
                ref[0, j * n + i], ref[1, j * n + i], ref[2, j * n + i] = a, b, c
        if noisy:
            measure(q, qd, pc, k, qm, qdm)
        law_kernels.law(cp, fp, kind, switching, g_model, z, dt_law, q_law, qd_law, ref[0],
                        ref[1], ref[2], out)
        t_prev = t[k]
        if record:
            for col in range(m):
                rec[k, REC_Q, col] = q[col]
                rec[k, REC_QD, col] = qd[col]
        else:
            if noisy:    # the cost's error is the true one, not the law's (r - measured q)
                for col in range(m):
                    out[law_kernels.E, col] = ref[0, col] - q[col]
            for col in range(m):
                e = out[law_kernels.E, col]
                acc[ACC_E2, col] += e * e
        if delay > 0:
            delayed(line, k, u_law, pc, applied)
        advance(q, qd, hits, pc, u_plant, tau, t_plant, dt, substeps, g_plant, disturbed, rough)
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


def run(cp, fp, kind, switching, g_model, pc, g_plant, plant_flags, substeps, t, dt, r, r_dot,
        r_ddot, q, qd, hits, rec, record, acc):
    """episode() for every chunk c of the batch, one call each (a chunk takes milliseconds, a
    call microseconds): cp, pc (C, rows, 3n), fp (C, FUZZY_SIZE, n), q, qd, hits (C, 3n) in
    place, rec (C, K, 7, 3n) when recording, else acc (C, 2, 3n)."""
    for c in range(q.shape[0]):
        episode(cp[c], fp[c], kind, switching, g_model, pc[c], g_plant, plant_flags, substeps, t,
                dt, r, r_dot, r_ddot, q[c], qd[c], hits[c], rec[c if record else 0], record,
                acc[c])
