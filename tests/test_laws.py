"""Tests for cylarm_controller_node.laws: the sliding-mode law of docs/design.md §3.

References used here: the formula of u_eq assembled from dynamics.mass_diag / coriolis /
gravity, hand-integrated sliding variables, a reference whose inverse dynamics are constant
(so the zero-order hold is exact), a closed-form model of the zero-order-hold lag, and the
discrete reaching/chattering bounds derived in the docstrings below.
"""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cylarm_controller_node import laws, reference, schema
from cylarm_common import dynamics as dyn
from cylarm_sim_node import plant
from cylarm_tuner import episode

KP = np.array([7.41, 8.25, 6.66])
KI = np.array([43.69, 41.12, 48.69])
KD = np.array([0.2, 0.5, 0.3])


def smc_values(**overrides):
    v = schema.defaults('smc', preset=False)
    v.update(overrides)
    return v


def smc(**overrides):
    return schema.controller_params(smc_values(**overrides))


# ------------------------------------------------------------------------------------------
# One update


def _random_inputs(rng, batch=()):
    shape = tuple(batch) + (3,)
    q = np.stack([rng.uniform(-2, 2, batch), rng.uniform(0.0, 0.4, batch),
                  rng.uniform(0.0, 0.4, batch)], axis=-1)
    qd = rng.uniform(-1, 1, shape)
    r = q + rng.uniform(-0.05, 0.05, shape)
    rd = qd + rng.uniform(-0.2, 0.2, shape)
    rdd = rng.uniform(-1, 1, shape)
    return q, qd, r, rd, rdd


@pytest.mark.parametrize('variant', schema.VARIANTS)
def test_equivalent_control_matches_formula(variant):
    """u_eq = M Kd^-1 (Kp e_dot + Ki e) + M r_ddot + C qd + G on the controller's model."""
    rng = np.random.default_rng(21)
    model_m = np.array([0.5, 0.3, 0.35])
    model_J = np.array([0.05, 0.02, 0.04])
    v = schema.defaults(variant, preset=False)
    v['model.m'], v['model.J'] = list(model_m), list(model_J)
    p = schema.controller_params(v)
    model = dyn.PlantParams(m=model_m, J=model_J)
    q, qd, r, rd, rdd = _random_inputs(rng, (6,))
    out, _ = laws.update(p, laws.ControllerState.initial((6,)), 0.0, q, qd, r, rd, rdd)
    e, e_dot = r - q, rd - qd
    M = dyn.mass_diag(q, model)
    kp, ki, kd = (np.array(v[f'gains.{k}']) for k in ('kp', 'ki', 'kd'))
    expected = (M / kd * (kp * e_dot + ki * e) + M * rdd + dyn.coriolis(q, qd, model)
                + dyn.gravity(model))
    np.testing.assert_allclose(out.u_eq, expected, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(laws.equivalent_control(p, e, e_dot, q, qd, rdd), expected,
                               rtol=1e-13, atol=1e-13)
    # the parts add up: u = clip(u_eq + u_r)
    np.testing.assert_allclose(out.u, np.clip(out.u_eq + out.u_r, -10, 10), rtol=1e-15)
    np.testing.assert_array_equal(out.e, e)
    np.testing.assert_array_equal(out.e_dot, e_dot)


def test_on_reference_u_is_inverse_dynamics():
    """With q = r and qd = r_dot the law commands exactly M r_ddot + C r_dot + G."""
    rng = np.random.default_rng(22)
    t = rng.uniform(0, 20, 10)
    r, rd, rdd = reference.paper()(t)
    p = smc(**{'smc.kr': [0.0, 0.0, 0.0]})
    out, _ = laws.update(p, laws.ControllerState.initial((10,)), 0.0, r, rd, r, rd, rdd)
    tau = dyn.mass_diag(r) * rdd + dyn.coriolis(r, rd) + dyn.gravity()
    np.testing.assert_allclose(out.u, tau, rtol=1e-14, atol=1e-15)
    # and the nominal plant then realises r_ddot
    np.testing.assert_allclose(dyn.forward_dynamics(r, rd, out.u), rdd, rtol=1e-12, atol=1e-13)


def test_sign_convention_reaching_pushes_toward_reference():
    p = smc(**{'smc.kr': [1.5, 1.5, 1.5]})
    r = np.array([0.3, 0.2, 0.1])
    zeros = np.zeros(3)
    for sgn in (+1.0, -1.0):
        q = r - sgn * np.array([0.01, 0.02, 0.03])  # e = r - q has sign sgn
        out, _ = laws.update(p, laws.ControllerState.initial(), 0.0, q, zeros, r, zeros, zeros)
        assert np.all(np.sign(out.e) == sgn)
        assert np.all(np.sign(out.S) == sgn)
        np.testing.assert_array_equal(out.u_r, sgn * 1.5)
        np.testing.assert_array_equal(out.K_r, 1.5)
        # physically: one held period with u_r brings q closer to r than without it
        cfg = plant.PlantConfig()
        st0 = plant.PlantState.initial(q)
        with_r, _ = plant.step(st0, out.u, 0.01, cfg)
        without, _ = plant.step(st0, out.u_eq, 0.01, cfg)
        assert np.all(np.abs(r - with_r.q) < np.abs(r - without.q))
    # S = Kp e + Ki z + Kd e_dot: e_dot of the same sign adds up
    q = r - 0.01
    out, _ = laws.update(p, laws.ControllerState.initial(), 0.0, q, -np.ones(3), r, zeros, zeros)
    np.testing.assert_allclose(out.S, KP * 0.01 + KD * 1.0, rtol=1e-14)


def test_switching_functions():
    S = np.array([-1.0, -0.01, 0.0, 0.02, 3.0])
    np.testing.assert_array_equal(laws.switch(S, 'sign'), [-1, -1, 0, 1, 1])
    np.testing.assert_allclose(laws.switch(S, 'sat', 1 / 0.05), [-1, -0.2, 0, 0.4, 1])
    np.testing.assert_allclose(laws.switch(S, 'tanh', 1 / 0.05), np.tanh(S / 0.05))
    with pytest.raises(ValueError):
        laws.switch(S, 'relay')
    # boundary layer inside the law: u_r = K_r sat(S / phi)
    p = smc(**{'switching.function': 'sat', 'switching.phi': [0.05, 0.1, 0.2],
               'smc.kr': [1.0, 2.0, 3.0]})
    r = np.array([0.0, 0.2, 0.1])
    q = r - np.array([0.001, 0.002, -0.003])
    z = np.zeros(3)
    out, _ = laws.update(p, laws.ControllerState.initial(), 0.0, q, z, r, z, z)
    S = KP * (r - q)
    np.testing.assert_allclose(out.S, S, rtol=1e-14)
    np.testing.assert_allclose(out.u_r, [1.0, 2.0, 3.0] * np.clip(S / [0.05, 0.1, 0.2], -1, 1),
                               rtol=1e-14)


def test_fuzzy_gains_non_negative_and_used():
    rng = np.random.default_rng(23)
    q, qd, r, rd, rdd = _random_inputs(rng, (50,))
    for variant in ('t1fsmc', 't2fsmc', 'ot2fsmc'):
        p = schema.controller_params(schema.defaults(variant, preset=False))
        out, _ = laws.update(p, laws.ControllerState.initial((50,)), 0.0, q, qd, r, rd, rdd)
        assert np.all(out.K_r >= 0)
        np.testing.assert_allclose(out.u_r, out.K_r * np.sign(out.S), rtol=1e-15)


def test_effort_clipped_to_limit():
    p = smc(**{'limits.effort': [1.0, 2.0, 3.0]})
    z = np.zeros(3)
    out, st = laws.update(p, laws.ControllerState.initial(), 0.0, np.array([0, 0.2, 0]), z,
                          np.array([1.0, 0.5, -1.0]), z, z)
    assert np.all(np.abs(out.u) <= [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(out.u, np.clip(out.u_eq + out.u_r, [-1, -2, -3], [1, 2, 3]))
    np.testing.assert_array_equal(np.abs(out.u), [1.0, 2.0, 3.0])


def test_controller_params_validation():
    with pytest.raises(ValueError, match='variant'):
        laws.ControllerParams('pid', KP, KI, KD)
    with pytest.raises(ValueError, match='switching'):
        laws.ControllerParams('smc', KP, KI, KD, switching='relay')
    with pytest.raises(ValueError, match='fuzzy'):
        laws.ControllerParams('t2fsmc', KP, KI, KD)
    laws.ControllerParams('smc', KP, KI, KD)  # smc needs no fuzzy system


# ------------------------------------------------------------------------------------------
# Controller state and the integral


def test_controller_state_initial_and_reset():
    st = laws.ControllerState.initial((2, 4))
    assert st.z.shape == (2, 4, 3)
    assert np.all(st.z == 0) and st.t_prev is None
    p = smc()
    rng = np.random.default_rng(24)
    q, qd, r, rd, rdd = _random_inputs(rng, (2, 4))
    for t in (0.0, 0.01, 0.02):
        _, st = laws.update(p, st, t, q, qd, r, rd, rdd)
    assert np.all(st.z != 0) and st.t_prev == 0.02
    st2 = st.reset()
    assert st2.z.shape == (2, 4, 3) and np.all(st2.z == 0)
    assert st2.t_prev is None
    # after a reset the first update integrates over dt = 0, whatever the time stamp
    out, st3 = laws.update(p, st2, 123.0, q, qd, r, rd, rdd)
    np.testing.assert_array_equal(st3.z, 0.0)
    np.testing.assert_allclose(out.S, KP * (r - q) + KD * (rd - qd), rtol=1e-14)


def test_integral_uses_update_times():
    """Irregular update stamps: z = sum_k e_k (t_k - t_{k-1}) (right rectangle), S with it."""
    p = smc()
    times = [0.0, 0.013, 0.02, 0.047, 0.05, 0.1, 0.1005, 0.3]
    rng = np.random.default_rng(25)
    st = laws.ControllerState.initial()
    z_ref = np.zeros(3)
    t_prev = None
    for t in times:
        q, qd, r, rd, rdd = _random_inputs(rng)
        out, st = laws.update(p, st, t, q, qd, r, rd, rdd)
        e = r - q
        if t_prev is not None:
            for j in range(3):
                z_ref[j] += e[j] * (t - t_prev)
        t_prev = t
        np.testing.assert_allclose(st.z, z_ref, rtol=1e-13, atol=1e-16)
        np.testing.assert_allclose(out.S, KP * e + KI * z_ref + KD * (rd - qd), rtol=1e-12,
                                   atol=1e-15)
    # a constant error integrates to e * elapsed time, however the stamps are spaced
    st = laws.ControllerState.initial()
    e = np.array([0.1, -0.2, 0.3])
    z3 = np.zeros(3)
    for t in times:
        _, st = laws.update(p, st, t, z3 + 0.2 - e, z3, z3 + 0.2, z3, z3)
    np.testing.assert_allclose(st.z, e * (times[-1] - times[0]), rtol=1e-12)


# ------------------------------------------------------------------------------------------
# Closed loop on the nominal plant: the equivalent control is exact


def constant_effort_reference(t):
    """Spin at constant rate, fixed radius, joint 3 at constant acceleration: along it the
    inverse dynamics are constant (tau = [0, -a r2 w^2, m3 (c - g)]), so the held effort of
    a zero-order hold is exact and RK4 integrates the motion exactly."""
    w, c = 0.5, 0.0015
    t = np.asarray(t, dtype=float)[..., None]
    one = np.ones_like(t)
    r = np.concatenate([w * t, 0.2 * one, 0.1 + 0.5 * c * t * t], axis=-1)
    rd = np.concatenate([w * one, 0 * one, c * t], axis=-1)
    rdd = np.concatenate([0 * one, 0 * one, c * one], axis=-1)
    return r, rd, rdd


@pytest.mark.parametrize('variant,overrides', [
    ('smc', {'smc.kr': [0.0, 0.0, 0.0]}),
    ('smc', {'smc.kr': [0.0, 0.0, 0.0], 'switching.function': 'sat'}),
    ('smc', {'switching.function': 'sat'}),          # K_r = 1.5 with a boundary layer
    ('t2fsmc', {'switching.function': 'sat'}),
], ids=['smc-kr0', 'smc-kr0-sat', 'smc-sat', 't2fsmc-sat'])
def test_equivalent_control_exact_when_hold_is_exact(variant, overrides):
    v = schema.defaults(variant, preset=False)
    v.update(overrides)
    r0, rd0, _ = constant_effort_reference(0.0)
    ep = episode.run_episode(schema.controller_params(v), episode.Scenario(
        reference=constant_effort_reference, q0=tuple(r0), qd0=tuple(rd0)))
    err = np.abs(ep.e).max(axis=0)
    assert np.all(err < 1e-10), err
    assert np.all(ep.metrics.endstop_hits == 0)
    assert ep.q[-1, 0] > 9.0 and ep.q[-1, 2] > 0.35  # it really moved


def _zoh_lag_prediction(t_eval, dt):
    """Tracking error caused by holding u over each period on the paper reference.

    Along the reference the required effort tau*(t) changes within a period; holding
    tau*(t_k) leaves an average effort deficit (dt/2) dtau*/dt, i.e. an acceleration
    disturbance w = (dt/2) M^-1 dtau*/dt. The loop closed by u_eq is
    e'' + (Kp/Kd) e' + (Ki/Kd) e = w (docs/design.md §3, K_r = 0), integrated here.
    tau* is written out from the equations of docs/design.md §1.
    """
    m = np.array([0.46, 0.32, 0.32])
    a, J13, g = m[1] + 4 * m[2], 0.04624 + 0.02545 + 0.03616, 9.81
    ref = reference.paper()

    def tau_star(t):
        r, rd, rdd = ref(t)
        return np.array([(J13 + a * r[1] ** 2) * rdd[0] + 2 * a * r[1] * rd[0] * rd[1],
                         a * rdd[1] - a * r[1] * rd[0] ** 2, m[2] * (rdd[2] - g)]), r

    def w(t):
        h = 1e-4
        dtau = (tau_star(t + h)[0] - tau_star(t - h)[0]) / (2 * h)
        r = tau_star(t)[1]
        return 0.5 * dt * dtau / np.array([J13 + a * r[1] ** 2, a, m[2]])

    a1, a0 = KP / KD, KI / KD
    sol = solve_ivp(lambda t, y: np.concatenate([y[3:], w(t) - a1 * y[3:] - a0 * y[:3]]),
                    (0.0, t_eval[-1]), np.zeros(6), t_eval=t_eval, rtol=1e-8, atol=1e-14)
    return sol.y[:3].T


def test_equivalent_control_on_paper_reference_only_zoh_lag():
    """Paper reference, started on it, K_r = 0, nominal plant, 20 s.

    The error is not below 1e-6 at dt = 10 ms: the law is exact in continuous time, but
    holding the effort over a period lags by about (dt/2) dtau*/dt, which the loop turns into
    about 3.6e-6 rad on joint 1. The test checks that this lag is *all* there is: the error
    follows the closed-form lag model to within 10 %, is first order in dt, and is below 1e-6
    once dt <= 2 ms.
    """
    r0, rd0, _ = reference.paper()(0.0)
    errs = {}
    for dt in (0.01, 0.002):
        ep = episode.run_episode(smc(**{'smc.kr': [0.0, 0.0, 0.0]}), episode.Scenario(
            q0=tuple(r0), qd0=tuple(rd0), dt=dt))
        errs[dt] = np.abs(ep.e).max(axis=0)
        if dt == 0.01:
            pred = _zoh_lag_prediction(ep.t, dt)
            scale = np.abs(pred).max(axis=0)
            assert np.all(np.abs(ep.e - pred).max(axis=0) < 0.1 * scale)
    print(f'\nequivalent control, paper reference, K_r = 0: max |e| at 10 ms {errs[0.01]}, '
          f'at 2 ms {errs[0.002]}')
    ratio = errs[0.01] / errs[0.002]
    assert np.all((ratio > 4.0) & (ratio < 6.0)), ratio  # first order in dt
    assert np.all(errs[0.002] < 1e-6), errs[0.002]
    assert np.all(errs[0.01] < 5e-6)


def test_boundary_layer_on_paper_reference_below_1e6():
    """With sat(S/phi) and K_r = 1.5 the boundary layer adds a stiff linear feedback
    K_r S / phi, which suppresses the zero-order-hold lag below 1e-6 at dt = 10 ms."""
    r0, rd0, _ = reference.paper()(0.0)
    for variant in ('smc', 't2fsmc'):
        v = schema.defaults(variant, preset=False)
        v['switching.function'] = 'sat'
        ep = episode.run_episode(schema.controller_params(v), episode.Scenario(
            q0=tuple(r0), qd0=tuple(rd0)))
        err = np.abs(ep.e).max(axis=0)
        assert np.all(err < 1e-6), (variant, err)
        assert np.all(np.abs(ep.S) < np.asarray(v['switching.phi']))  # inside the layer


# ------------------------------------------------------------------------------------------
# Reaching and chattering under a bounded disturbance


@pytest.fixture(scope='module')
def disturbed_episode():
    D, kr = 0.3, 1.0
    dist = plant.Disturbance(sine_amplitude=[D] * 3, sine_omega=[1.0, 2.0, 3.0])
    r0, rd0, _ = reference.paper()(0.0)
    q0 = r0 + np.array([0.05, 0.02, 0.02])  # off the surface, without saturating
    ep = episode.run_episode(smc(**{'smc.kr': [kr] * 3}), episode.Scenario(
        q0=tuple(q0), qd0=tuple(rd0), plant=plant.PlantConfig(disturbance=dist)))
    return ep, D, kr


def test_reaching_under_bounded_disturbance(disturbed_episode):
    """S_dot = -(Kd/M)(K_r sign(S) - d): with K_r > sup|d|, |S| decreases at a rate of at least
    (Kd/M_max)(K_r - sup|d|) until it crosses zero, so the first crossing comes no later than
    |S(0)| M_max / (Kd (K_r - sup|d|))."""
    ep, D, kr = disturbed_episode
    S = ep.S
    dt = 0.01
    assert np.all(np.abs(ep.u) < 10.0)  # no saturation: the bound applies
    M = dyn.mass_diag(ep.q)
    t_bound = np.abs(S[0]) * M.max(axis=0) / (KD * (kr - D))
    for j in range(3):
        k_cross = np.flatnonzero(np.sign(S[:, j]) != np.sign(S[0, j]))[0]
        assert k_cross * dt <= t_bound[j] + dt, (j, k_cross, t_bound[j])
        assert np.all(np.diff(np.abs(S[:k_cross, j])) < 0)  # monotonic reaching


def test_chattering_band_after_reaching(disturbed_episode):
    """Band of S after reaching, from the discrete law.

    Over one period with u_r = K_r sign(S_k) held, S changes by
        dS = -(Kd/M)(K_r sign(S_k) - d) dt * (1 + Kp dt / (2 Kd)) + O(e dt^2):
    the first factor is S_dot of the continuous law; the second comes from the feedback term
    M Kd^-1 Kp e_dot of u_eq being held while e_dot moves by (K_r + |d|)/M per second.
    A crossing from S_k > 0 (or < 0) therefore ends within
        B = (Kd/M_min)(K_r + sup|d|) dt (1 + Kp dt / (2 Kd)),
    and from inside the band S cannot leave it. Checked with a 10 % allowance for the
    O(e dt^2) terms; the measured band must also reach half of B (it really chatters there).
    """
    ep, D, kr = disturbed_episode
    S = ep.S
    dt = 0.01
    M = dyn.mass_diag(ep.q)
    B = KD / M.min(axis=0) * (kr + D) * dt * (1 + KP * dt / (2 * KD))
    measured = np.zeros(3)
    for j in range(3):
        k_cross = np.flatnonzero(np.sign(S[:, j]) != np.sign(S[0, j]))[0]
        measured[j] = np.abs(S[k_cross:, j]).max()
        flips = np.count_nonzero(np.diff(np.sign(S[k_cross:, j])))
        assert flips > 100  # sign switching, period after period
    print(f'\nchattering band |S| after reaching: measured {measured}, bound {B}')
    assert np.all(measured <= 1.1 * B), measured / B
    assert np.all(measured >= 0.5 * B), measured / B
    # the tracking error is correspondingly small after reaching
    assert np.all(np.abs(ep.e[300:]).max(axis=0) < 5e-3)


def test_a_preset_runs_its_law():
    """ot2fsmc is a parameter set of the t2fsmc law, not a law of its own: with the same
    parameters both give the same episode, and every variant maps to one of the three laws."""
    assert set(map(laws.law_of, laws.VARIANTS)) == set(laws.LAWS) == {'smc', 't1fsmc', 't2fsmc'}
    assert laws.law_of('ot2fsmc') == 't2fsmc'
    values = schema.defaults('ot2fsmc')
    preset = schema.controller_params(values)
    law = schema.controller_params(dict(values, variant='t2fsmc'))
    sc = episode.Scenario(duration=1.0)
    a, b = episode.run_episode(preset, sc), episode.run_episode(law, sc)
    np.testing.assert_array_equal(a.u, b.u)
    t1 = episode.run_episode(schema.controller_params(dict(values, variant='t1fsmc')), sc)
    assert np.abs(t1.u - a.u).max() > 1e-6   # the law, not the name, decides the gain
