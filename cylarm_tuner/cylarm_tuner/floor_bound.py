"""The certified lower bound of f (floor.py's docstring, steps 1-4; docs/design.md §12):
reachable accelerations by outward-rounded interval arithmetic through the plant's RK4
step, then per joint a sampled double integrator with interval accelerations, solved as a
convex QP and certified by convexity."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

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


def plant_constants(sc):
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
    c = plant_constants(sc)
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
    c = plant_constants(sc)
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
