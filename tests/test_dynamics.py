"""Tests for cylarm_common.dynamics against an independent Lagrangian derivation.

The reference knows only the Lagrangian of docs/design.md §1,

    T = 1/2 (J13 + a q2^2) qd1^2 + 1/2 a qd2^2 + 1/2 m3 qd3^2,   V = -m3 g q3,
    a = m2 + 4 m3,  J13 = J1 + J2 + J3,

with Table 2 written out here, and derives the equations of motion
d/dt(dL/dqd) - dL/dq = tau numerically: first derivatives by complex step (exact to rounding),
and the time derivative of dL/dqd along (qd, qdd) by central differences, which are exact for
polynomials of degree <= 2 (dL/dqd is quadratic in q and linear in qd), so only rounding is left.
"""
import numpy as np
import pytest

from cylarm_common import dynamics as dyn
from cylarm_sim_node import plant

# Table 2 of the paper, written out independently of the module.
TABLE2_M = np.array([0.46, 0.32, 0.32])
TABLE2_J = np.array([0.04624, 0.02545, 0.03616])
G_ACC = 9.81


def lagrangian(q, qd, m=TABLE2_M, J=TABLE2_J, g=G_ACC):
    """L = T - V of docs/design.md §1; q and qd may be complex (for the complex step)."""
    a = m[1] + 4.0 * m[2]
    J13 = J[0] + J[1] + J[2]
    T = 0.5 * (J13 + a * q[1] ** 2) * qd[0] ** 2 + 0.5 * a * qd[1] ** 2 + 0.5 * m[2] * qd[2] ** 2
    V = -m[2] * g * q[2]
    return T - V


def _cstep_grad(fun, x, h=1e-30):
    """Gradient of a real-analytic fun at real x by complex step."""
    x = np.asarray(x, dtype=complex)
    out = np.empty(x.size)
    for i in range(x.size):
        xp = x.copy()
        xp[i] += 1j * h
        out[i] = fun(xp).imag / h
    return out


def lagrange_residual(q, qd, qdd, **kw):
    """d/dt(dL/dqd) - dL/dq at (q, qd, qdd), derived from L alone."""
    q, qd, qdd = (np.asarray(v, dtype=float) for v in (q, qd, qdd))

    def p(qq, vv):  # generalised momentum dL/dqd
        return _cstep_grad(lambda v: lagrangian(qq, v, **kw), vv)

    h = 1e-3  # exact for polynomials of degree <= 2; larger h only reduces rounding
    dp_dq_qd = (p(q + h * qd, qd) - p(q - h * qd, qd)) / (2 * h)
    dp_dqd_qdd = (p(q, qd + h * qdd) - p(q, qd - h * qdd)) / (2 * h)
    dL_dq = _cstep_grad(lambda x: lagrangian(x, qd, **kw), q)
    return dp_dq_qd + dp_dqd_qdd - dL_dq


def mass_from_lagrangian(q, qd, **kw):
    """Hessian d2L/dqd2 by central differences of the complex-step momentum (L quadratic in qd)."""
    M = np.empty((3, 3))
    h = 1e-3
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        pp = _cstep_grad(lambda v: lagrangian(q, v, **kw), qd + e)
        pm = _cstep_grad(lambda v: lagrangian(q, v, **kw), qd - e)
        M[:, j] = (pp - pm) / (2 * h)
    return M


def random_states(rng, n):
    q = np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.1, 0.5, n),
                         rng.uniform(-0.1, 0.5, n)])
    qd = rng.uniform(-3.0, 3.0, (n, 3))
    tau = rng.uniform(-10.0, 10.0, (n, 3))
    return q, qd, tau


# ------------------------------------------------------------------------------------------
# Equations of motion


def test_forward_dynamics_satisfies_lagrange_equations():
    rng = np.random.default_rng(1)
    q, qd, tau = random_states(rng, 50)
    worst = 0.0
    for k in range(len(q)):
        qdd = dyn.forward_dynamics(q[k], qd[k], tau[k])
        res = lagrange_residual(q[k], qd[k], qdd)
        err = np.max(np.abs(res - tau[k])) / (1.0 + np.max(np.abs(tau[k])))
        worst = max(worst, err)
    assert worst < 1e-8, worst


def test_forward_dynamics_with_disturbance_and_scaled_plant():
    """Uncertain plant (scaled masses/inertias, +-4 %) and an additive disturbance d."""
    rng = np.random.default_rng(2)
    q, qd, tau = random_states(rng, 20)
    for k in range(len(q)):
        ms = rng.uniform(0.96, 1.04, 3)
        Js = rng.uniform(0.96, 1.04, 3)
        d = rng.uniform(-1.0, 1.0, 3)
        params = dyn.NOMINAL.scaled(ms, Js)
        qdd = dyn.forward_dynamics(q[k], qd[k], tau[k], params, d=d)
        res = lagrange_residual(q[k], qd[k], qdd, m=TABLE2_M * ms, J=TABLE2_J * Js)
        np.testing.assert_allclose(res, tau[k] + d, rtol=0, atol=1e-8 * (1 + np.abs(tau[k]).max()))


def test_zero_gravity_params():
    q, qd, tau = np.array([0.3, 0.2, 0.1]), np.array([0.5, -0.2, 0.3]), np.array([0.1, 0.2, 0.3])
    params = dyn.PlantParams(g=0.0)
    qdd = dyn.forward_dynamics(q, qd, tau, params)
    np.testing.assert_allclose(lagrange_residual(q, qd, qdd, g=0.0), tau, atol=1e-10)


def test_matrices_match_lagrangian():
    """M = d2L/dqd2, G = dV/dq, T and V as written, and M qdd + C qd + G == tau."""
    rng = np.random.default_rng(3)
    q, qd, tau = random_states(rng, 20)
    for k in range(len(q)):
        M = mass_from_lagrangian(q[k], qd[k])
        np.testing.assert_allclose(M, np.diag(dyn.mass_diag(q[k])), rtol=1e-10, atol=1e-12)
        # G = dV/dq = -dL/dq at qd = 0
        G = -_cstep_grad(lambda x: lagrangian(x, np.zeros(3)), q[k])
        np.testing.assert_allclose(dyn.gravity(), G, rtol=1e-12, atol=1e-14)
        a = TABLE2_M[1] + 4 * TABLE2_M[2]
        J13 = TABLE2_J.sum()
        T_ref = (0.5 * (J13 + a * q[k, 1] ** 2) * qd[k, 0] ** 2 + 0.5 * a * qd[k, 1] ** 2
                 + 0.5 * TABLE2_M[2] * qd[k, 2] ** 2)
        assert dyn.kinetic_energy(q[k], qd[k]) == pytest.approx(T_ref, rel=1e-13)
        assert dyn.potential_energy(q[k]) == pytest.approx(-TABLE2_M[2] * G_ACC * q[k, 2],
                                                           rel=1e-13)
        # gradient of the module's V is the module's G
        h = 1e-4
        dV = np.array([(dyn.potential_energy(q[k] + h * e) - dyn.potential_energy(q[k] - h * e))
                       / (2 * h) for e in np.eye(3)])
        np.testing.assert_allclose(dV, dyn.gravity(), atol=1e-9)
        # equation of motion assembled from the module's parts
        qdd = dyn.forward_dynamics(q[k], qd[k], tau[k])
        lhs = dyn.mass_diag(q[k]) * qdd + dyn.coriolis(q[k], qd[k]) + dyn.gravity()
        np.testing.assert_allclose(lhs, tau[k], rtol=0, atol=1e-12 * (1 + np.abs(tau[k]).max()))
        np.testing.assert_allclose(dyn.coriolis_matrix(q[k], qd[k]) @ qd[k],
                                   dyn.coriolis(q[k], qd[k]), rtol=1e-14, atol=1e-14)


def test_coriolis_equals_lagrangian_velocity_terms():
    """C qd is the part of the Lagrange residual that does not involve qdd or gravity."""
    rng = np.random.default_rng(4)
    q, qd, _ = random_states(rng, 20)
    for k in range(len(q)):
        Cqd_ref = lagrange_residual(q[k], qd[k], np.zeros(3), g=0.0)
        np.testing.assert_allclose(dyn.coriolis(q[k], qd[k]), Cqd_ref, atol=1e-10)


def test_mdot_minus_2c_is_skew_symmetric():
    rng = np.random.default_rng(5)
    q, qd, _ = random_states(rng, 30)
    h = 1e-4
    for k in range(len(q)):
        # M_dot along the motion: dM/dq . qd, by central differences (M is quadratic in q)
        Mdot = (np.diag(dyn.mass_diag(q[k] + h * qd[k])) - np.diag(dyn.mass_diag(q[k] - h * qd[k]))
                ) / (2 * h)
        N = Mdot - 2.0 * dyn.coriolis_matrix(q[k], qd[k])
        assert np.max(np.abs(N + N.T)) < 1e-9 * (1 + np.max(np.abs(N)))
        # so qd^T (M_dot - 2C) qd = 0: the power balance dT/dt = qd^T (tau - G)
        assert abs(qd[k] @ N @ qd[k]) < 1e-9 * (1 + np.max(np.abs(N)) * qd[k] @ qd[k])
    # not vacuous: N is non-zero where the arm turns with q2 != 0
    N = -2.0 * dyn.coriolis_matrix([0, 0.3, 0], [1.0, 0.0, 0.0])
    assert np.abs(N).max() > 0.1


def test_mass_matrix_positive_definite():
    rng = np.random.default_rng(6)
    q, _, _ = random_states(rng, 100)
    assert np.all(dyn.mass_diag(q) > 0)


# ------------------------------------------------------------------------------------------
# Free motion: conservation laws under plant.step


def _free_config(g=0.0):
    return plant.PlantConfig(params=dyn.PlantParams(g=g),
                             q_min=(-np.inf,) * 3, q_max=(np.inf,) * 3)


def _T12(q, qd):
    a = TABLE2_M[1] + 4 * TABLE2_M[2]
    J13 = TABLE2_J.sum()
    return 0.5 * (J13 + a * q[..., 1] ** 2) * qd[..., 0] ** 2 + 0.5 * a * qd[..., 1] ** 2


def test_free_motion_conserves_energy_and_angular_momentum():
    """tau = 0, no gravity: T of joints 1-2 and p1 = (J13 + a q2^2) qd1 are invariants."""
    cfg = _free_config()
    a = TABLE2_M[1] + 4 * TABLE2_M[2]
    J13 = TABLE2_J.sum()
    # a batch of initial conditions; the first moves inward first (q2 passes its minimum)
    q0 = np.array([[0.0, 0.2, 0.0], [1.0, 0.05, 0.1], [-2.0, 0.3, 0.2]])
    qd0 = np.array([[2.0, -0.3, 0.1], [-3.0, 0.2, -0.5], [1.0, 0.0, 0.0]])
    st = plant.PlantState.initial(q0, qd0, batch=(3,))
    T0 = _T12(st.q, st.qd)
    p0 = (J13 + a * st.q[:, 1] ** 2) * st.qd[:, 0]
    worst_T = worst_p = 0.0
    q2_min = np.inf
    for _ in range(1000):  # 10 s
        st, applied = plant.step(st, np.zeros(3), 0.01, cfg)
        worst_T = max(worst_T, np.max(np.abs(_T12(st.q, st.qd) / T0 - 1)))
        p = (J13 + a * st.q[:, 1] ** 2) * st.qd[:, 0]
        worst_p = max(worst_p, np.max(np.abs(p / p0 - 1)))
        q2_min = min(q2_min, st.q[0, 1])
    assert np.all(np.isfinite(st.q))
    assert np.all(applied == 0.0)
    assert q2_min < 0.2 - 0.01  # the radial joint really moved
    print(f"free motion: max relative drift T12 {worst_T:.2e}, p1 {worst_p:.2e}")
    assert worst_T < 1e-8, worst_T
    assert worst_p < 1e-8, worst_p
    # joint 3 without gravity and effort: uniform motion, exact under RK4
    np.testing.assert_allclose(st.qd[:, 2], qd0[:, 2], atol=1e-13)
    np.testing.assert_allclose(st.q[:, 2], q0[:, 2] + 10.0 * qd0[:, 2], atol=1e-9)
    assert np.all(st.endstop_hits == 0)


def test_free_fall_conserves_total_energy():
    """With gravity and tau = 0, T + V is conserved (joint 3 accelerates at g)."""
    cfg = _free_config(g=G_ACC)
    st = plant.PlantState.initial((0.0, 0.25, 0.0), (1.5, 0.1, -0.5))
    E0 = dyn.kinetic_energy(st.q, st.qd) + dyn.potential_energy(st.q)
    scale = dyn.kinetic_energy(st.q, st.qd)
    worst = 0.0
    for _ in range(200):
        st, _ = plant.step(st, np.zeros(3), 0.01, cfg)
        E = dyn.kinetic_energy(st.q, st.qd) + dyn.potential_energy(st.q)
        worst = max(worst, abs(E - E0))
    # the energy exchanged is large (q3 falls ~2 m); drift stays at rounding/truncation level
    assert st.q[2] > 1.5
    assert worst < 1e-8 * (scale + TABLE2_M[2] * G_ACC * st.q[2])


# ------------------------------------------------------------------------------------------
# Batch shapes, nominal parameters, scaling


def test_nominal_params_are_table2():
    np.testing.assert_array_equal(dyn.NOMINAL.m, TABLE2_M)
    np.testing.assert_array_equal(dyn.NOMINAL.J, TABLE2_J)
    assert dyn.NOMINAL.g == G_ACC
    assert dyn.NOMINAL.a == pytest.approx(0.32 + 4 * 0.32, rel=1e-15)
    assert dyn.NOMINAL.J13 == pytest.approx(0.10785, rel=1e-14)  # docs/design.md §1


def test_params_none_equals_nominal():
    rng = np.random.default_rng(7)
    q, qd, tau = random_states(rng, 10)
    explicit = dyn.PlantParams(m=TABLE2_M.copy(), J=TABLE2_J.copy(), g=G_ACC)
    for fn, args in ((dyn.forward_dynamics, (q, qd, tau)), (dyn.mass_diag, (q,)),
                     (dyn.coriolis, (q, qd)), (dyn.coriolis_matrix, (q, qd)),
                     (dyn.kinetic_energy, (q, qd)), (dyn.potential_energy, (q,))):
        np.testing.assert_array_equal(fn(*args), fn(*args, params=explicit))
    np.testing.assert_array_equal(dyn.gravity(), dyn.gravity(explicit))
    np.testing.assert_allclose(dyn.gravity(), [0.0, 0.0, -0.32 * 9.81], rtol=1e-15)


def test_scaled_multiplies_masses_and_inertias():
    ms = np.array([1.04, 0.97, 1.01])
    Js = np.array([0.96, 1.02, 1.03])
    p = dyn.NOMINAL.scaled(ms, Js)
    np.testing.assert_allclose(p.m, TABLE2_M * ms, rtol=1e-15)
    np.testing.assert_allclose(p.J, TABLE2_J * Js, rtol=1e-15)
    assert p.g == dyn.NOMINAL.g
    np.testing.assert_array_equal(dyn.NOMINAL.m, TABLE2_M)  # the original is unchanged
    # scalar scale
    p2 = dyn.NOMINAL.scaled(1.04, 0.96)
    np.testing.assert_allclose(p2.m, 1.04 * TABLE2_M, rtol=1e-15)
    np.testing.assert_allclose(p2.J, 0.96 * TABLE2_J, rtol=1e-15)
    # batch of scales (N, 3)
    rng = np.random.default_rng(8)
    MS, JS = rng.uniform(0.96, 1.04, (5, 3)), rng.uniform(0.96, 1.04, (5, 3))
    pb = dyn.NOMINAL.scaled(MS, JS)
    assert pb.m.shape == (5, 3) and pb.J.shape == (5, 3)
    np.testing.assert_allclose(pb.a, TABLE2_M[1] * MS[:, 1] + 4 * TABLE2_M[2] * MS[:, 2])
    np.testing.assert_allclose(pb.J13, (TABLE2_J * JS).sum(axis=1))


def test_batch_shapes_broadcast():
    rng = np.random.default_rng(9)
    q = np.column_stack([rng.uniform(-1, 1, 4), rng.uniform(0, 0.4, 4),
                         rng.uniform(0, 0.4, 4)])[:, None, :]        # (4, 1, 3)
    qd = rng.uniform(-2, 2, (1, 5, 3))                                 # (1, 5, 3)
    tau = rng.uniform(-5, 5, 3)                                        # (3,)
    params = dyn.NOMINAL.scaled(rng.uniform(0.96, 1.04, (5, 3)), rng.uniform(0.96, 1.04, (5, 3)))
    d = rng.uniform(-1, 1, (4, 1, 3))
    out = {
        'fd': dyn.forward_dynamics(q, qd, tau, params, d=d),
        'M': dyn.mass_diag(q, params),
        'C': dyn.coriolis(q, qd, params),
        'Cm': dyn.coriolis_matrix(q, qd, params),
        'T': dyn.kinetic_energy(q, qd, params),
        'V': dyn.potential_energy(q, params),
    }
    assert out['fd'].shape == (4, 5, 3)
    assert out['M'].shape == (4, 5, 3)
    assert out['C'].shape == (4, 5, 3)
    assert out['Cm'].shape == (4, 5, 3, 3)
    assert out['T'].shape == (4, 5)
    assert out['V'].shape == (4, 5)
    assert dyn.gravity(params).shape == (5, 3)
    for i in range(4):
        for j in range(5):
            pj = dyn.PlantParams(m=params.m[j], J=params.J[j])
            qi, qdj = q[i, 0], qd[0, j]
            np.testing.assert_allclose(out['fd'][i, j],
                                       dyn.forward_dynamics(qi, qdj, tau, pj, d=d[i, 0]),
                                       rtol=1e-14, atol=1e-14)
            np.testing.assert_allclose(out['M'][i, j], dyn.mass_diag(qi, pj), rtol=1e-15)
            np.testing.assert_allclose(out['C'][i, j], dyn.coriolis(qi, qdj, pj), rtol=1e-15)
            np.testing.assert_allclose(out['Cm'][i, j], dyn.coriolis_matrix(qi, qdj, pj),
                                       rtol=1e-15)
            np.testing.assert_allclose(out['T'][i, j], dyn.kinetic_energy(qi, qdj, pj), rtol=1e-15)
            # and against the independent Lagrangian
            qdd = out['fd'][i, j]
            res = lagrange_residual(qi, qdj, qdd, m=pj.m, J=pj.J)
            np.testing.assert_allclose(res, tau + d[i, 0], atol=1e-8 * 6)
