"""The achievable f (floor.py's docstring): direct multiple shooting of the plant's RK4 step
with CasADi and IPOPT, effort held over each period within the limits."""
from __future__ import annotations

import math
import time

import numpy as np

from .floor_bound import plant_constants


# ------------------------------------------------------------------------------------------
# The achievable f: optimal control of the real plant.

def _rk4_function(sc):
    """CasADi's copy of the plant step (plant_kernels._rk4 of dynamics_kernels.forward, one
    period, effort held, disturbance sampled at the RK4 stage times as _effort does)."""
    import casadi as ca
    c = plant_constants(sc)
    a, J13, m3, g, h = c['a'], c['J13'], c['m3'], c['g'], float(sc.dt)
    x, u = ca.SX.sym('x', 6), ca.SX.sym('u', 3)
    d = ca.SX.sym('d', 3, 3)   # disturbance at t_k, t_k + h/2, t_k + h (columns)

    def acc(q2, v1, v2, rhs):
        return ca.vertcat((rhs[0] - 2.0 * a * q2 * v1 * v2) / (J13 + a * q2 * q2),
                          rhs[1] / a + q2 * v1 * v1, rhs[2] / m3 + g)
    q, v, hh = x[:3], x[3:], 0.5 * h
    a1 = acc(q[1], v[0], v[1], u + d[:, 0])
    k2 = v + hh * a1
    a2 = acc(q[1] + hh * v[1], k2[0], k2[1], u + d[:, 1])
    k3 = v + hh * a2
    a3 = acc(q[1] + hh * k2[1], k3[0], k3[1], u + d[:, 1])
    k4 = v + h * a3
    a4 = acc(q[1] + h * k3[1], k4[0], k4[1], u + d[:, 2])
    qn = q + h / 6.0 * (v + 2.0 * (k2 + k3) + k4)
    vn = v + h / 6.0 * (a1 + 2.0 * (a2 + a3) + a4)
    return ca.Function('plant_step', [x, u, d], [ca.vertcat(qn, vn)])


def _disturbance_samples(sc) -> np.ndarray:
    """(3, 3K): d(t) of each period at t_k, t_k + h/2, t_k + h, as the columns the map takes."""
    K, h = sc.steps, float(sc.dt)
    t = np.arange(K) * h
    out = np.zeros((K, 3, 3))
    if not sc.plant.disturbance_free:
        for i, off in enumerate((0.0, 0.5 * h, h)):
            out[:, :, i] = sc.plant.disturbance(t + off)
    return out.transpose(1, 0, 2).reshape(3, 3 * K)


def optimal_control(sc=None, tol: float = 1e-10, max_iter: int = 3000, progress=None,
                    stop=None) -> dict:
    """Direct multiple shooting of the scenario with IPOPT: the effort sequence u (K, 3) that
    minimises f^2 = sum_k |r(t_k) - q_k|^2 dt on the plant's RK4 step, |u_j| <= limit_j, the
    positions kept 1 mm inside the end stops (so the plant never touches them).

    `progress(iteration, objective, infeasibility)` is called every iteration; `stop()`
    returning True ends the solve (the result then has status 'stopped')."""
    import casadi as ca
    from .episode import Scenario
    sc = Scenario() if sc is None else sc
    c = plant_constants(sc)
    K, h = sc.steps, float(sc.dt)
    F = _rk4_function(sc).map(K)
    t = np.arange(K) * h
    r = np.broadcast_to(sc.reference(t)[0], (K, 3))
    X = ca.MX.sym('X', 6, K + 1)
    U = ca.MX.sym('U', 3, K)
    D = ca.DM(_disturbance_samples(sc))
    defects = ca.vec(X[:, 1:] - F(X[:, :K], U, D.reshape((3, 3 * K))))
    E = ca.DM(np.ascontiguousarray(r.T)) - X[:3, :K]
    cost = h * ca.sumsqr(E)
    w = ca.veccat(X, U)
    x_lo = np.full((K + 1, 6), -np.inf)
    x_hi = np.full((K + 1, 6), np.inf)
    x_lo[0, :3], x_hi[0, :3] = sc.q0, sc.q0
    x_lo[0, 3:], x_hi[0, 3:] = sc.qd0, sc.qd0
    margin = 1e-3
    for j in range(3):
        if math.isfinite(c['q_min'][j]):
            x_lo[1:, j] = c['q_min'][j] + margin
        if math.isfinite(c['q_max'][j]):
            x_hi[1:, j] = c['q_max'][j] - margin
    lim = np.broadcast_to(c['limit'], (K, 3))
    lbw = np.concatenate([x_lo.ravel(), -lim.ravel()])
    ubw = np.concatenate([x_hi.ravel(), lim.ravel()])
    opts = {'ipopt.tol': tol, 'ipopt.max_iter': int(max_iter), 'ipopt.print_level': 0,
            'ipopt.sb': 'yes', 'print_time': False, 'ipopt.bound_relax_factor': 0.0,
            'ipopt.honor_original_bounds': 'yes', 'ipopt.acceptable_iter': 0}
    nw, ng = w.shape[0], defects.shape[0]
    callback = None
    if progress is not None or stop is not None:
        callback = _Progress(nw, ng, progress, stop)
        opts['iteration_callback'] = callback
    solver = ca.nlpsol('floor_ocp', 'ipopt', {'x': w, 'f': cost, 'g': defects}, opts)
    guess = np.zeros(nw)
    t0 = time.monotonic()
    sol = solver(x0=guess, lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0)
    stats = solver.stats()
    wopt = np.array(sol['x']).ravel()
    u = np.clip(wopt[6 * (K + 1):].reshape(K, 3), -lim, lim)   # as the plant would apply it
    # CasADi's f of this effort sequence: the same step, integrated from q0 (no shooting gaps)
    Fi = _rk4_function(sc).mapaccum(K)
    x0 = np.concatenate([sc.q0, sc.qd0])
    traj = np.array(Fi(x0, u.T, D.reshape((3, 3 * K)))).T   # states at t_1..t_K
    q = np.vstack([np.asarray(sc.q0, float)[None], traj[:K - 1, :3]])
    e = r - q
    ise = (e * e).sum(axis=0) * h
    return {'u': u, 'f': float(math.sqrt(ise.sum())), 'ise': ise.tolist(),
            'nlp_objective': float(sol['f']), 'status': stats['return_status'],
            'success': bool(stats['success']), 'iterations': int(stats['iter_count']),
            'seconds': time.monotonic() - t0,
            'stopped': bool(callback is not None and callback.stopped)}


def _progress_class():
    import casadi as ca

    class Progress(ca.Callback):
        """IPOPT's iteration callback: reports progress, and asks IPOPT to stop on request."""

        def __init__(self, nx, ng, report, stop):
            ca.Callback.__init__(self)
            self.nx, self.ng, self.report, self.stop = nx, ng, report, stop
            self.iteration, self.stopped = 0, False
            self.construct('floor_progress', {})

        def get_n_in(self):
            return ca.nlpsol_n_out()

        def get_n_out(self):
            return 1

        def get_name_in(self, i):
            return ca.nlpsol_out(i)

        def get_name_out(self, i):
            return 'ret'

        def get_sparsity_in(self, i):
            name = ca.nlpsol_out(i)
            if name == 'f':
                return ca.Sparsity.scalar()
            if name in ('x', 'lam_x'):
                return ca.Sparsity.dense(self.nx)
            if name in ('g', 'lam_g'):
                return ca.Sparsity.dense(self.ng)
            return ca.Sparsity(0, 0)

        def eval(self, arg):
            self.iteration += 1
            if self.report is not None:
                g = np.array(arg[ca.nlpsol_out().index('g')]).ravel()
                self.report(self.iteration, float(arg[ca.nlpsol_out().index('f')]),
                            float(np.abs(g).max()) if g.size else 0.0)
            if self.stop is not None and self.stop():
                self.stopped = True
                return [1]
            return [0]
    return Progress


def _Progress(nx, ng, report, stop):
    return _progress_class()(nx, ng, report, stop)
