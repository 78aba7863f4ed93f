"""The floor of f (Eq. 28) on the paper scenario: a certified lower bound and an achievable f.

A lower bound that no controller can beat, and an achievable f from optimal control of the real
plant (issue 20, item 1), written to one JSON file:

    python -m cylarm_tuner.floor --out docs/report/floor.json [--window 1.0] [--duration 20]
        [--tol 1e-10] [--max-iter 3000]

Scenario: episode.Scenario() (the paper reference, q0 = qd0 = 0, dt = 0.01 s, the plant's
+-limits.effort clip and end stops, the plant's disturbance: none in the paper scenario; a
disturbance would widen the effort interval below by its bound), nominal plant, one RK4 step
per period (plant.py). f^2 = sum_j ISE_j with ISE_j = sum_{k<K} e_j(t_k)^2 dt, e_k sampled
before the effort of period k is applied (metrics.compute).

Lower bound (docs/design.md, "The floor of f"). A relaxation of the real problem, solved to
optimality per joint and certified:

1. Reachability. From q0, qd0 and any effort in the box, interval arithmetic (outward rounded)
   through the plant's RK4 step and end stops encloses, at every period k, every stage of every
   admissible trajectory, hence the interval [lo_kj, hi_kj] of joint j's four stage
   accelerations. Joint j's update over period k is exactly
   x_{k+1} = x_k + dt v_k + dt^2/2 alpha_k, v_{k+1} = v_k + dt beta_k with alpha_k, beta_k
   weighted means of the stage accelerations (RK4), so both lie in [lo_kj, hi_kj]. Joint 3's
   stages are all tau3/m3 + g (no coupling), so alpha = beta there: its relaxation is exact.
2. Per joint, "double integrator, alpha_k and beta_k free in [lo_kj, hi_kj], minimise the
   sampled ISE over the first n_j samples" contains the real joint j (as long as it does not
   touch an end stop, 3.), so its minimum bounds ISE_j; the joints decouple (the intervals hold
   for any trajectory of the others), so the sum bounds f^2. n_j runs while the intervals are
   finite (joints 1-2: the plant lets joint 1 spin up and fling joint 2, so their intervals grow
   quickly) and up to --window.
3. End stops: a trajectory whose first contact of joint j is at sample k* follows the
   relaxation before it; its ISE_j is at least the minimum over the relaxation of the samples
   before k*, plus the clipped sample's, subject to the raw position reaching the stop
   (Lagrangian dual bound). Joint j's bound is the smaller of the no-contact and contact cases.
4. Each convex QP is solved by CasADi's qrqp, then certified by convexity: for a feasible z
   and the gradient g there, f(z') >= f(z) + min over the box of g (z' - z), closed form. The
   bound reported is that certified value, so an inexact solve can only weaken it.

Achievable f: direct multiple shooting of the same RK4 step (CasADi, IPOPT), effort held over
each period within the limits, positions kept inside the end stops; the optimal effort
sequence is then replayed through the project's own plant (episode.replay), and its f must
agree with CasADi's within 1e-9.
"""
from __future__ import annotations

if __name__ == '__main__':  # an executable: a signal during the imports below exits 0
    from cylarm_common.exits import exit_on_signals
    exit_on_signals('floor: stopped before it started; nothing written')

import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from cylarm_common.exits import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, NotedStop

FORMAT, VERSION = 'cylarm_tuner.floor', 1
REPLAY_TOL = 1e-9   # |f(replay) - f(CasADi)| allowed
ACC_CAP = 1e4  # m/s^2 or rad/s^2: wider intervals end a joint's window (they bound nothing)
DEFAULT_WINDOW = 1.0  # s: how far the bound looks (its value cannot fall as this grows)


# ------------------------------------------------------------------------------------------
# Interval arithmetic, rounded outward (IEEE round-to-nearest is within half an ulp).

def _dn(x):
    return math.nextafter(float(x), -math.inf)


def _up(x):
    return math.nextafter(float(x), math.inf)


def _interval(lo, hi):
    """(lo, hi) rounded outward; a NaN end (inf - inf) makes the interval unbounded."""
    return (-math.inf if math.isnan(lo) else _dn(lo), math.inf if math.isnan(hi) else _up(hi))


def _add(x, y):
    return _interval(x[0] + y[0], x[1] + y[1])


def _sub(x, y):
    return _interval(x[0] - y[1], x[1] - y[0])


def _mul(x, y):
    p = (x[0] * y[0], x[0] * y[1], x[1] * y[0], x[1] * y[1])
    if any(math.isnan(v) for v in p):  # 0 * inf: the interval is unbounded
        return (-math.inf, math.inf)
    return (_dn(min(p)), _up(max(p)))


def _sq(x):
    lo = 0.0 if x[0] <= 0.0 <= x[1] else min(x[0] * x[0], x[1] * x[1])
    return (_dn(lo), _up(max(x[0] * x[0], x[1] * x[1])))


def _scale(c, x):
    return _mul((c, c), x)


def _inv_pos(y):
    assert y[0] > 0.0
    return (_dn(1.0 / y[1]), _up(1.0 / y[0]))


def _hull(*xs):
    lo, hi = [x[0] for x in xs], [x[1] for x in xs]
    return (-math.inf if any(map(math.isnan, lo)) else min(lo),
            math.inf if any(map(math.isnan, hi)) else max(hi))


def _exact(c):
    return (float(c), float(c))


@dataclass(frozen=True)
class Reach:
    """Enclosures of every admissible trajectory from the scenario's initial state.

    acc (n, 3, 2): [lo, hi] of joint j's stage accelerations over period k; raw (n + 1, 3, 2):
    positions at t_k before the end stops clip them (raw[0] = q0)."""

    acc: np.ndarray
    raw: np.ndarray


def _plant_constants(sc):
    cfg = sc.plant
    if cfg.batch_shape != ():
        raise ValueError('the floor needs one plant (no batch of plants)')
    if int(cfg.substeps) != 1:
        raise ValueError(f'the floor assumes one RK4 step per period (substeps = 1), got '
                         f'{cfg.substeps}')
    p = cfg.params
    d = cfg.disturbance
    dist = np.abs(d.step_magnitude) + np.abs(d.sine_amplitude)   # sup_t |d_j(t)|
    return dict(a=float(p.a), J13=float(p.J13), m3=float(p.m[2]), g=float(p.g),
                limit=np.asarray(cfg.effort_limit, float), dist=np.asarray(dist, float),
                q_min=np.asarray(cfg.q_min, float), q_max=np.asarray(cfg.q_max, float))


def reach(sc, n: int) -> Reach:
    """Interval enclosure of n periods of the plant's RK4 step (plant_kernels._rk4, advance)
    for every effort within the limits (plus the disturbance's bound)."""
    c = _plant_constants(sc)
    a, J13, m3, g, h = c['a'], c['J13'], c['m3'], c['g'], float(sc.dt)
    rhs = [(_dn(-c['limit'][j] - c['dist'][j]), _up(c['limit'][j] + c['dist'][j]))
           for j in range(3)]

    def acc(q2, v1, v2):   # dynamics_kernels.forward
        m11 = _add(_exact(J13), _scale(a, _sq(q2)))
        cor = _scale(2.0 * a, _mul(_mul(q2, v1), v2))
        a1 = _mul(_sub(rhs[0], cor), _inv_pos(m11))
        a2 = _add(_scale(1.0 / a, rhs[1]), _mul(q2, _sq(v1)))
        a3 = _add(_scale(1.0 / m3, rhs[2]), _exact(g))
        return [a1, a2, a3]

    q = [_exact(x) for x in sc.q0]
    v = [_exact(x) for x in sc.qd0]
    accs = np.empty((n, 3, 2))
    raw = np.empty((n + 1, 3, 2))
    raw[0] = [[x[0], x[1]] for x in q]
    hh = 0.5 * h
    for k in range(n):
        s1 = acc(q[1], v[0], v[1])
        k2 = [_add(v[j], _scale(hh, s1[j])) for j in range(3)]
        s2 = acc(_add(q[1], _scale(hh, v[1])), k2[0], k2[1])
        k3 = [_add(v[j], _scale(hh, s2[j])) for j in range(3)]
        s3 = acc(_add(q[1], _scale(hh, k2[1])), k3[0], k3[1])
        k4 = [_add(v[j], _scale(h, s3[j])) for j in range(3)]
        s4 = acc(_add(q[1], _scale(h, k3[1])), k4[0], k4[1])
        qn, vn = [], []
        for j in range(3):
            accs[k, j] = _hull(s1[j], s2[j], s3[j], s4[j])
            x = _add(q[j], _scale(h / 6.0, _add(_add(v[j], _scale(2.0, k2[j])),
                                                _add(_scale(2.0, k3[j]), k4[j]))))
            w = _add(v[j], _scale(h / 6.0, _add(_add(s1[j], _scale(2.0, s2[j])),
                                                _add(_scale(2.0, s3[j]), s4[j]))))
            raw[k + 1, j] = x
            lo, hi = c['q_min'][j], c['q_max'][j]
            if x[1] >= hi:   # some trajectories stop there: x clipped, v <= 0 for those
                x, w = (min(x[0], hi), hi), (min(w[0], 0.0), w[1])
            if x[0] <= lo:
                x, w = (lo, max(x[1], lo)), (w[0], max(w[1], 0.0))
            qn.append(x)
            vn.append(w)
        q, v = qn, vn
    return Reach(acc=accs, raw=raw)


# ------------------------------------------------------------------------------------------
# One joint's relaxation: a sampled double integrator with interval accelerations.

def _design(n: int, h: float, tied: bool) -> np.ndarray:
    """A (n, m): x_k - x_0 - k h v_0 = A[k] @ z for samples k = 0..n-1, z = the accelerations
    of periods 0..n-2 (alpha then beta, or one shared a when tied)."""
    k = np.arange(n)[:, None]
    j = np.arange(n - 1)[None, :]
    before = j < k
    if tied:
        return np.where(before, h * h * (k - j - 0.5), 0.0)
    A_alpha = np.where(before, 0.5 * h * h, 0.0)
    A_beta = np.where(before, h * h * (k - 1 - j), 0.0)
    return np.hstack([A_alpha, A_beta])


def _qp_solver(m: int, constrained: bool = False):
    import casadi as ca
    sp = {'h': ca.Sparsity.dense(m, m)}
    if constrained:
        sp['a'] = ca.Sparsity.dense(1, m)
    return ca.conic('floor_qp', 'qrqp', sp, {
        'print_iter': False, 'print_header': False, 'print_info': False,
        'error_on_fail': False, 'max_iter': 10000, 'constr_viol_tol': 1e-12,
        'dual_inf_tol': 1e-12})


def _polish(H, gvec, lo, hi, z, rounds: int = 30):
    """Active-set refinement of a box-QP solution: fix the variables at a bound whose gradient
    pushes outward, solve the rest exactly, keep what lowers the objective."""
    def value(x):
        return 0.5 * x @ H @ x + gvec @ x
    best = z
    for _ in range(rounds):
        grad = H @ best + gvec
        tol = 1e-10 * (1.0 + np.abs(best))
        at_lo = (best - lo <= tol) & (grad > 0)
        at_hi = (hi - best <= tol) & (grad < 0)
        free = ~(at_lo | at_hi)
        x = best.copy()
        x[at_lo], x[at_hi] = lo[at_lo], hi[at_hi]
        if free.any():
            rhs = -(gvec[free] + H[np.ix_(free, ~free)] @ x[~free])
            x[free] = np.linalg.lstsq(H[np.ix_(free, free)], rhs, rcond=None)[0]
        x = np.clip(x, lo, hi)
        if value(x) < value(best) - 1e-18 * (1.0 + abs(value(best))):
            best = x
        else:
            break
    return best


def _box_qp(H, gvec, const, lo, hi):
    """Certified minimum of 1/2 z'Hz + g'z + const over lo <= z <= hi (H PSD):
    (bound, z, value). The solver's z is polished and then only used as the point of the
    certificate f(z') >= f(z) + min_box g(z) (z' - z), so the bound holds whatever its accuracy."""
    z = np.array(_qp_solver(len(lo))(h=H, g=gvec, lbx=lo, ubx=hi)['x']).ravel()
    z = _polish(H, gvec, lo, hi, np.clip(z, lo, hi))
    grad = H @ z + gvec
    value = 0.5 * z @ H @ z + gvec @ z + const
    gap = np.minimum(grad * (lo - z), grad * (hi - z)).sum()   # <= 0: min over the box
    bound = value + gap
    return bound - 1e-12 * abs(bound), z, value


def joint_floor(r, x0: float, v0: float, h: float, acc: np.ndarray, tied: bool,
                stop: tuple | None = None, raw: np.ndarray | None = None) -> dict:
    """Certified lower bound of sum_{k<n} (r_k - x_k)^2 h over the relaxation of one joint.

    r (n,) the reference at the samples, acc (n - 1, 2) the acceleration intervals of periods
    0..n-2; alpha_k = beta_k when tied. `stop` = (lo, hi) end stops with `raw` (n, 2) the raw
    position enclosures: samples where a contact is possible get the contact case (module
    docstring, 3.); the result is the smaller case."""
    n = len(r)
    A = _design(n, 1.0, tied)    # positions in units of h^2: x_k - x_0 - k h v_0 = h^2 A_k z
    b = (np.asarray(r, float) - x0 - np.arange(n) * h * v0) / (h * h)
    dt, w = h, h ** 5            # the sum's weight: h (r - x)^2 = h^5 (b - A z)^2
    lo = acc[:, 0] if tied else np.concatenate([acc[:, 0], acc[:, 0]])
    hi = acc[:, 1] if tied else np.concatenate([acc[:, 1], acc[:, 1]])
    H = 2.0 * w * A.T @ A
    gvec = -2.0 * w * A.T @ b
    main, z, value = _box_qp(H, gvec, w * b @ b, lo, hi)
    out = {'samples': n, 'no_contact': main, 'solver_value': value, 'contact': None,
           'bound': main}
    if stop is None or raw is None:
        return out
    contacts = []
    for ks in range(1, n):
        for side, level in (('upper', stop[1]), ('lower', stop[0])):
            if not math.isfinite(level):
                continue
            possible = raw[ks, 1] >= level if side == 'upper' else raw[ks, 0] <= level
            if not possible:
                continue
            alone = dt * (r[ks] - level) ** 2
            if alone >= main:   # the clipped sample alone costs more
                contacts.append({'sample': ks, 'side': side, 'bound': alone, 'multiplier': None})
                continue
            contacts.append(_contact_floor(A, b, w, dt, ks, side, level, r[ks], lo, hi, tied))
    if contacts:
        worst = min(contacts, key=lambda c: c['bound'])
        out['contact'] = worst
        out['bound'] = min(main, worst['bound'])
    return out


def _contact_floor(A, b, w, dt, ks, side, level, r_ks, lo, hi, tied) -> dict:
    """First contact at sample ks: the samples before it follow the relaxation, sample ks sits
    on the stop. min w sum_{k<ks} (b_k - A_k z)^2 + dt (r_ks - level)^2 subject to the raw
    position at ks being beyond the stop (positions in units of dt^2, as joint_floor's), bounded
    below by its Lagrangian dual min_box [objective - mu sgn (raw - level)] at mu = 0 and at the
    solver's multiplier (any mu >= 0 gives a lower bound)."""
    m_all = A.shape[1]
    cols = np.arange(ks) if tied else np.concatenate([np.arange(ks), m_all // 2 + np.arange(ks)])
    Ap, bp, row = A[:ks][:, cols], b[:ks], A[ks, cols]
    gap = (level - r_ks) / (dt * dt) + b[ks]   # raw - level = row @ z - gap (units dt^2)
    sgn = 1.0 if side == 'upper' else -1.0
    H = 2.0 * w * Ap.T @ Ap
    g0 = -2.0 * w * Ap.T @ bp
    const = w * bp @ bp + dt * (r_ks - level) ** 2
    zlo, zhi = lo[cols], hi[cols]
    bounds = {'lba': gap, 'uba': np.inf} if side == 'upper' else {'lba': -np.inf, 'uba': gap}
    sol = _qp_solver(len(cols), constrained=True)(h=H, g=g0, a=row[None, :], lbx=zlo, ubx=zhi,
                                                  **bounds)
    best = None
    for mu in (0.0, abs(float(sol['lam_a']))):
        bound = _box_qp(H, g0 - mu * sgn * row, const + mu * sgn * gap, zlo, zhi)[0]
        if best is None or bound > best['bound']:
            best = {'sample': int(ks), 'side': side, 'bound': float(bound), 'multiplier': mu}
    return best


# ------------------------------------------------------------------------------------------

def lower_bound(sc=None, window: float = DEFAULT_WINDOW) -> dict:
    """The certified lower bound of f on scenario `sc` (module docstring): per joint, the
    bound of ISE_j over its first n_j samples; f >= sqrt(sum)."""
    from .episode import Scenario
    sc = Scenario() if sc is None else sc
    h = float(sc.dt)
    n_max = min(sc.steps, max(2, int(round(window / h))))
    R = reach(sc, n_max)
    c = _plant_constants(sc)
    t = np.arange(n_max) * h
    r = np.broadcast_to(sc.reference(t)[0], (n_max, 3))
    joints = []
    for j in range(3):
        finite = np.all(np.abs(R.acc[:, j]) <= ACC_CAP, axis=1)
        n_j = min(n_max, int(np.argmin(finite)) + 1 if not finite.all() else n_max)
        tied = j == 2 and not np.any(c['dist'][2])
        stop = (c['q_min'][j], c['q_max'][j])
        if n_j < 2:   # only the initial sample, which no effort changes
            e0 = float(r[0, j] - sc.q0[j])
            joints.append({'samples': 1, 'no_contact': h * e0 * e0, 'solver_value': h * e0 * e0,
                           'contact': None, 'bound': h * e0 * e0, 'window_s': h})
            continue
        res = joint_floor(r[:n_j, j], float(sc.q0[j]), float(sc.qd0[j]), h,
                          R.acc[:n_j - 1, j], tied, stop=stop, raw=R.raw[:n_j, j])
        res['window_s'] = n_j * h
        joints.append(res)
    ise = np.array([max(0.0, jr['bound']) for jr in joints])
    return {'f': float(math.sqrt(ise.sum())), 'ise': ise.tolist(),
            'cost_joint': np.sqrt(ise).tolist(), 'joints': joints, 'window_s': n_max * h}


# ------------------------------------------------------------------------------------------
# The achievable f: optimal control of the real plant.

def _rk4_function(sc):
    """CasADi's copy of the plant step (plant_kernels._rk4 of dynamics_kernels.forward, one
    period, effort held, disturbance sampled at the RK4 stage times as _effort does)."""
    import casadi as ca
    c = _plant_constants(sc)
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
    c = _plant_constants(sc)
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


# ------------------------------------------------------------------------------------------
# Figures for the report

#: The shipped parameter sets compared with the floor (cylarm_controller_node/config/*.yaml):
#: the tuned sets, and the untuned type-2 defaults for scale.
SHIPPED = ('smc', 't1fsmc', 'ot2fsmc', 't2fsmc')


def percent_above(fs: dict, floor_f: float, achievable_f: float) -> dict:
    """{name: {'f', 'above_floor_pct', 'above_achievable_pct'}} for the f of each name in `fs`
    (on the floor's scenario): 100 (f / floor - 1) and 100 (f / achievable - 1)."""
    if not (floor_f > 0 and achievable_f > 0):
        raise ValueError('the floor and the achievable f must be positive')
    return {name: {'f': float(f), 'above_floor_pct': 100.0 * (f / floor_f - 1.0),
                   'above_achievable_pct': 100.0 * (f / achievable_f - 1.0)}
            for name, f in fs.items()}


def shipped_costs(sc=None, variants=SHIPPED) -> dict:
    """f of each shipped parameter set on scenario `sc` (the project's episode code)."""
    from cylarm_controller_node import schema
    from .episode import Scenario, run_costs
    sc = Scenario() if sc is None else sc
    return {v: float(run_costs(schema.controller_params(schema.defaults(v)), sc).cost)
            for v in variants}


def load(path) -> dict:
    """A floor file written by this module (ValueError naming what is wrong)."""
    from .jsonio import load as load_json
    doc = load_json(path, 'a floor file')
    if doc.get('format') != FORMAT or doc.get('version') != VERSION:
        raise ValueError(f'{path}: not a {FORMAT} file of version {VERSION}')
    return doc


def scenario_of(doc: dict):
    """The episode.Scenario a floor file was computed on (the paper scenario, its duration)."""
    from .episode import Scenario
    s = doc['scenario']
    return Scenario(duration=float(s['duration']))


def effort_of(doc: dict) -> np.ndarray:
    return np.array(doc['achievable']['effort'], dtype=float)


# ------------------------------------------------------------------------------------------

PROG = 'python -m cylarm_tuner.floor'


def _document(sc, window, tol, max_iter, lb, oc, rp, costs, command) -> dict:
    c = _plant_constants(sc)
    ise_rp = np.asarray(rp.metrics.ise, float)
    return {
        'format': FORMAT, 'version': VERSION, 'command': command,
        'scenario': {
            'name': 'paper', 'duration': float(sc.duration), 'dt': float(sc.dt),
            'q0': list(map(float, sc.q0)), 'qd0': list(map(float, sc.qd0)),
            'plant': 'nominal (Table 2)', 'effort_limit': c['limit'].tolist(),
            'q_min': c['q_min'].tolist(), 'q_max': c['q_max'].tolist(),
            'disturbance_bound': c['dist'].tolist(), 'substeps': int(sc.plant.substeps)},
        'bound': {
            'f': lb['f'], 'ise': lb['ise'], 'cost_joint': lb['cost_joint'],
            'window_s': float(window),
            'joints': [{'samples': jr['samples'], 'window_s': jr['window_s'],
                        'no_contact': float(jr['no_contact']),
                        'contact': jr['contact'], 'bound': float(jr['bound'])}
                       for jr in lb['joints']],
            'method': 'per-joint relaxation: interval enclosure of the RK4 stage accelerations '
                      'of every admissible trajectory, sampled double integrator, convex QP '
                      '(CasADi qrqp) certified by its convexity gap; end-stop contacts as a '
                      'separate case (docs/design.md, "The floor of f")'},
        'achievable': {
            'f': float(rp.metrics.cost), 'ise': ise_rp.tolist(),
            'cost_joint': np.sqrt(ise_rp).tolist(), 'casadi_f': oc['f'],
            'nlp_objective': oc['nlp_objective'],
            'solver': {'name': 'IPOPT through CasADi, direct multiple shooting',
                       'status': oc['status'], 'iterations': oc['iterations'], 'tol': tol,
                       'max_iter': max_iter, 'seconds': round(oc['seconds'], 1)},
            'endstop_hits': np.asarray(rp.endstop_hits).tolist(),
            'effort': oc['u'].tolist()},
        'variants': percent_above(costs, lb['f'], float(rp.metrics.cost)),
    }


def _dump(doc) -> str:
    """JSON with one line per effort period (floats round-trip exactly)."""
    import json
    from .jsonio import encode
    doc = encode(doc)
    effort = doc['achievable']['effort']
    body = dict(doc)
    body['achievable'] = dict(doc['achievable'], effort='@EFFORT@')
    text = json.dumps(body, indent=1, allow_nan=False)
    rows = ',\n  '.join(json.dumps(row) for row in effort)
    return text.replace('"@EFFORT@"', '[\n  ' + rows + '\n ]') + '\n'


def main(argv=None) -> int:
    from .cli import OneLineParser, finite_at_least
    from .tune import _atomic_write, check_writable
    ap = OneLineParser(prog=PROG, description=__doc__.splitlines()[0],
                       epilog='Exit status: 0 done (or stopped by Ctrl-C/SIGTERM: nothing '
                       'written), 1 the optimal control failed, disagreed with the replay or '
                       'the file could not be written, 2 bad options.')
    ap.add_argument('--out', required=True, help='the JSON file to write')
    ap.add_argument('--window', type=finite_at_least(0.0), default=DEFAULT_WINDOW,
                    help=f'seconds the lower bound looks at (default {DEFAULT_WINDOW:g}; the '
                    'bound cannot fall as it grows, the solve gets slower)')
    ap.add_argument('--duration', type=finite_at_least(0.0), default=20.0,
                    help='seconds of the paper scenario (default 20)')
    ap.add_argument('--tol', type=finite_at_least(0.0), default=1e-10,
                    help="IPOPT's tolerance (default 1e-10)")
    ap.add_argument('--max-iter', type=int, default=3000, help='IPOPT iterations (default 3000)')
    a = ap.parse_args(argv)
    from .episode import Scenario, replay
    dt = Scenario().dt
    if not a.tol > 0:
        ap.error(f'--tol must be > 0, got {a.tol:g}')
    if a.max_iter < 1:
        ap.error(f'--max-iter must be >= 1, got {a.max_iter}')
    if abs(a.duration / dt - round(a.duration / dt)) > 1e-9 or a.duration < 2 * dt:
        ap.error(f'--duration must be a whole number of periods ({dt:g} s), at least 2, '
                 f'got {a.duration:g}')
    if a.window < 2 * dt or a.window > a.duration:
        ap.error(f'--window must be between 2 periods ({2 * dt:g} s) and --duration '
                 f'({a.duration:g} s), got {a.window:g}')
    out = a.out
    problem = check_writable(out)
    if problem:
        ap.error(f'--out: {problem}')
    sc = Scenario(duration=a.duration)
    command = ' '.join([PROG] + (sys.argv[1:] if argv is None else list(argv)))

    def say(msg):
        print(f'floor: {msg}', file=sys.stderr, flush=True)

    with NotedStop() as stop:
        t0 = time.monotonic()
        lb = lower_bound(sc, a.window)
        say(f'lower bound f >= {lb["f"]:.6f} (ISE per joint {", ".join(f"{x:.4g}" for x in lb["ise"])}; '
            f'{time.monotonic() - t0:.1f} s)')
        if stop.requested:
            say('interrupted; nothing written')
            return EXIT_OK
        last = [0.0]

        def progress(it, obj, infeas):
            now = time.monotonic()
            if it == 1 or now - last[0] >= 5.0:
                last[0] = now
                say(f'optimal control: iteration {it}, f^2 = {obj:.8g}, constraint violation '
                    f'{infeas:.1e}')
        say(f'optimal control of {sc.steps} periods (IPOPT, tol {a.tol:g}) ...')
        oc = optimal_control(sc, tol=a.tol, max_iter=a.max_iter, progress=progress,
                             stop=lambda: stop.requested)
        if oc['stopped'] or stop.requested:
            say('interrupted; nothing written')
            return EXIT_OK
        if not oc['success']:
            say(f'optimal control did not converge ({oc["status"]}, {oc["iterations"]} '
                f'iterations): nothing written')
            return EXIT_FAILED
        rp = replay(oc['u'], sc)
        diff = abs(float(rp.metrics.cost) - oc['f'])
        say(f'achievable f = {rp.metrics.cost:.8f} replayed through the plant (CasADi '
            f'{oc["f"]:.8f}, |difference| {diff:.1e}; {oc["iterations"]} iterations, '
            f'{oc["seconds"]:.0f} s)')
        if not diff <= REPLAY_TOL or np.any(rp.endstop_hits):
            say(f'the replay disagrees with CasADi (|difference| {diff:.1e} > {REPLAY_TOL:g} '
                f'or end-stop contacts {np.asarray(rp.endstop_hits).tolist()}): nothing written')
            return EXIT_FAILED
        if not lb['f'] <= rp.metrics.cost:
            say(f'the lower bound {lb["f"]:.8f} is above the achievable f: nothing written')
            return EXIT_FAILED
        costs = shipped_costs(sc)
        doc = _document(sc, a.window, a.tol, a.max_iter, lb, oc, rp, costs, command)
        try:
            _atomic_write(out, _dump(doc))
        except OSError as exc:
            say(f'cannot write {out}: {exc.strerror or exc}')
            return EXIT_FAILED
        for name, row in doc['variants'].items():
            say(f'{name}: f = {row["f"]:.6f}, {row["above_floor_pct"]:.2f} % above the floor, '
                f'{row["above_achievable_pct"]:.3f} % above the achievable f')
        say(f'wrote {out}')
    return EXIT_OK


if __name__ == '__main__':
    from cylarm_common.exits import run_main
    run_main(main)
