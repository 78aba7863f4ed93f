"""Tests for cylarm_sim_node.plant: held-effort integration accuracy against scipy, end-stops,
saturation, disturbance.

The accuracy reference is scipy's DOP853 (rtol 1e-10, atol 1e-12) applied to the same
held-effort problem, one solve_ivp call per control period with the effort constant over it,
on a right-hand side written here from the equations of docs/design.md §1 (not from the module).
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cylarm_controller_node import reference, schema
from cylarm_common import dynamics as dyn
from cylarm_sim_node import plant
from cylarm_tuner import episode

DT = 0.01
M_ = np.array([0.46, 0.32, 0.32])
J_ = np.array([0.04624, 0.02545, 0.03616])
A_ = M_[1] + 4 * M_[2]
J13_ = J_.sum()
G_ = 9.81
POS_TOL = 1e-6  # the documented accuracy of the default configuration over 5 s


def _rhs(t, y, tau, dist):
    q, qd = y[:3], y[3:]
    f = tau if dist is None else tau + dist(t)
    qdd = np.array([(f[0] - 2 * A_ * q[1] * qd[0] * qd[1]) / (J13_ + A_ * q[1] ** 2),
                    (f[1] + A_ * q[1] * qd[0] ** 2) / A_,
                    (f[2] + M_[2] * G_) / M_[2]])
    return np.concatenate([qd, qdd])


def reference_trajectory(q0, qd0, taus, dt=DT, dist=None):
    """States (K+1, 6) at the period boundaries; the effort is held over each period."""
    y = np.concatenate([q0, qd0]).astype(float)
    out = [y]
    for k, tau in enumerate(taus):
        sol = solve_ivp(_rhs, (k * dt, (k + 1) * dt), y, method='DOP853', rtol=1e-10,
                        atol=1e-12, args=(np.asarray(tau, float), dist))
        assert sol.success
        y = sol.y[:, -1]
        out.append(y)
    return np.array(out)


def simulate(q0, qd0, taus, cfg, dt=DT):
    st = plant.PlantState.initial(q0, qd0)
    out = [np.concatenate([st.q, st.qd])]
    for tau in taus:
        st, _ = plant.step(st, tau, dt, cfg)
        out.append(np.concatenate([st.q, st.qd]))
    return np.array(out), st


def _inverse_dynamics_efforts(K=500):
    """(a): inverse dynamics along the paper reference at each period start, plus a perturbation."""
    t = np.arange(K) * DT
    r, rd, rdd = reference.paper()(t)
    tau = (dyn.mass_diag(r) * rdd + dyn.coriolis(r, rd) + dyn.gravity()
           + 0.05 * np.sin(np.outer(t, [3.0, 5.0, 7.0])))
    return r[0], rd[0], tau


@pytest.fixture(scope='module')
def smc_episode():
    """(b): a closed-loop smc episode from q = 0 (saturation and sign() chattering)."""
    return episode.run_episode(schema.controller_params(schema.defaults('smc', preset=False)),
                               episode.Scenario(duration=5.0))


def _report(name, err):
    print(f'\n{name}: max |q - q_ref| per joint = {np.array2string(err, precision=2)}')


def test_accuracy_inverse_dynamics_sequence():
    q0, qd0, taus = _inverse_dynamics_efforts()
    ref = reference_trajectory(q0, qd0, taus)
    sim, st = simulate(q0, qd0, taus, plant.PlantConfig())
    assert np.all(st.endstop_hits == 0)
    err = np.abs(sim - ref).max(axis=0)
    _report('inverse dynamics + perturbation, 5 s', err[:3])
    assert np.all(err[:3] < POS_TOL)
    # the trajectory is not trivial: it moves over the whole stroke of the scenario
    assert np.ptp(sim[:, 0]) > 0.5 and np.ptp(sim[:, 2]) > 0.1


def test_rk4_is_fourth_order():
    """Halving the substep divides the error by about 16 (RK4); a wrong stage gives less."""
    q0, qd0, taus = _inverse_dynamics_efforts(200)
    ref = reference_trajectory(q0, qd0, taus)
    errs = [np.abs(simulate(q0, qd0, taus, plant.PlantConfig(substeps=n))[0] - ref)[:, :3].max()
            for n in (1, 2)]
    assert errs[0] / errs[1] > 10.0, errs


def test_accuracy_closed_loop_smc_efforts_replayed(smc_episode):
    ep = smc_episode
    u = ep.u
    # the sequence has saturation at +-10 and sign() chattering in it
    assert np.any(np.isclose(np.abs(u), 10.0, rtol=0, atol=1e-12))
    flips = np.sum(np.diff(np.sign(ep.u_r), axis=0) != 0, axis=0)
    assert flips[0] > 50 and flips[2] > 50, flips  # joint 2 is still reaching at 5 s
    ref = reference_trajectory(np.zeros(3), np.zeros(3), u)
    sim, st = simulate(np.zeros(3), np.zeros(3), u, plant.PlantConfig())
    assert np.all(st.endstop_hits == 0)
    # replaying the applied efforts open loop reproduces the closed-loop trajectory exactly
    np.testing.assert_array_equal(sim[:-1, :3], ep.q)
    err = np.abs(sim - ref).max(axis=0)
    _report('closed-loop smc efforts replayed, 5 s', err[:3])
    assert np.all(err[:3] < POS_TOL)


def test_accuracy_with_sine_disturbance(smc_episode):
    """solve_ivp sees d(t) continuously; the plant samples it at the RK4 stages."""
    dist = plant.Disturbance(sine_amplitude=[0.3, 0.3, 0.3],
                             sine_omega=[2 * np.pi * 1.3, 7.0, 20.0],
                             sine_phase=[np.pi / 2] * 3)
    cfg = plant.PlantConfig(disturbance=dist)
    assert not cfg.disturbance_free
    q0, qd0, taus_a = _inverse_dynamics_efforts()
    ep = episode.run_episode(schema.controller_params(schema.defaults('smc', preset=False)),
                             episode.Scenario(duration=5.0, plant=cfg))
    for name, (q0_, qd0_, taus) in {'inverse dynamics': (q0, qd0, taus_a),
                                    'closed-loop smc': (np.zeros(3), np.zeros(3), ep.u)}.items():
        ref = reference_trajectory(q0_, qd0_, taus, dist=dist)
        sim, st = simulate(q0_, qd0_, taus, cfg)
        assert np.all(st.endstop_hits == 0)
        err = np.abs(sim - ref).max(axis=0)
        _report(f'{name} with sine disturbance, 5 s', err[:3])
        assert np.all(err[:3] < POS_TOL)
        # the disturbance matters: without it the plant ends elsewhere
        sim0, _ = simulate(q0_, qd0_, taus, plant.PlantConfig())
        assert np.abs(sim0 - ref)[:, :3].max() > 100 * POS_TOL


# ------------------------------------------------------------------------------------------
# End-stops


def _contacts(q_series, lo, hi):
    """Independent count: entries onto a stop from strictly inside."""
    n = 0
    for a, b in zip(q_series[:-1], q_series[1:]):
        if (lo < a < hi) and (b >= hi or b <= lo):
            n += 1
    return n


def test_end_stop_joint3_contact_rest_leave_return():
    cfg = plant.PlantConfig()
    qmax, qmin = cfg.q_max[2], cfg.q_min[2]
    st = plant.PlantState.initial()
    # (effort on joint 3, periods): push into q_max and rest there, back off briefly,
    # return, drive down into q_min and rest, then let gravity take it back to q_max
    program = [(10.0, 100), (-10.0, 5), (10.0, 50), (-10.0, 100), (0.0, 150)]
    q3 = [st.q[2]]
    hits = [0]
    for effort, n in program:
        for _ in range(n):
            st, applied = plant.step(st, [0.0, 0.0, effort], DT, cfg)
            assert np.all(np.isfinite(st.q)) and np.all(np.isfinite(st.qd))
            assert qmin <= st.q[2] <= qmax
            if st.q[2] == qmax:
                assert st.qd[2] <= 0.0  # no velocity into the stop
            if st.q[2] == qmin:
                assert st.qd[2] >= 0.0
            q3.append(st.q[2])
            hits.append(int(st.endstop_hits[2]))
    q3 = np.array(q3)
    hits = np.array(hits)
    # the two other joints never moved nor hit anything
    assert np.all(st.endstop_hits[:2] == 0)
    # after 1 s of +10 N (qdd = 10/0.32 + g, about 0.16 s to the stop) it rests on q_max
    assert q3[100] == qmax and hits[100] == 1
    assert np.all(q3[20:101] == qmax)  # resting, still pushed: no new hit
    # leaving and coming back counts again; the bottom stop counts; gravity brings it back
    assert hits[105] == 1 and q3[105] < qmax
    assert hits[155] == 2 and q3[155] == qmax
    assert q3[255] == qmin and hits[255] == 3
    assert q3[-1] == qmax and hits[-1] == 4
    assert _contacts(q3, qmin, qmax) == 4
    # counted exactly at the period of contact, once
    assert np.all(np.diff(hits) >= 0)
    contact_periods = np.flatnonzero(np.diff(hits))
    assert len(contact_periods) == 4
    for k in contact_periods:
        assert q3[k + 1] in (qmin, qmax) and qmin < q3[k] < qmax


def test_end_stop_zeroes_velocity_into_stop():
    cfg = plant.PlantConfig()
    st = plant.PlantState.initial(q0=(0.0, 0.44, 0.44), qd0=(0.0, 10.0, 10.0))
    st, _ = plant.step(st, [0.0, 0.0, 0.0], DT, cfg)  # 10 m/s overshoots 0.5 within 10 ms
    assert st.q[1] == cfg.q_max[1] and st.q[2] == cfg.q_max[2]
    assert st.qd[1] == 0.0 and st.qd[2] == 0.0
    np.testing.assert_array_equal(st.endstop_hits, [0, 1, 1])
    # motion away from a stop is kept
    st2 = plant.PlantState(q=st.q, qd=np.array([0.0, -0.5, -0.5]), t=st.t,
                           endstop_hits=st.endstop_hits)
    st2, _ = plant.step(st2, [0.0, -5.0, -10.0], DT, cfg)
    assert st2.q[1] < cfg.q_max[1] and st2.q[2] < cfg.q_max[2]
    assert st2.qd[1] < -0.5 and st2.qd[2] < -0.5
    np.testing.assert_array_equal(st2.endstop_hits, [0, 1, 1])


def test_end_stop_exact_landing_counts_and_stops():
    """Radial joint at 0.45 m moving at 10 m/s with no acceleration (qd1 = 0): the first
    5 ms substep lands on q_max = 0.5 exactly (0.45 + 0.005 * 10 == 0.5 in binary64).

    Regression (fixed in b8a2f79): with strict comparisons in _end_stops the landing kept its
    velocity into the stop and the contact was never counted."""
    assert 0.45 + (0.005 / 6.0) * (10.0 + 2.0 * (10.0 + 10.0) + 10.0) == 0.5
    cfg = plant.PlantConfig(substeps=1)
    st = plant.PlantState.initial(q0=(0.0, 0.45, 0.2), qd0=(0.0, 10.0, 0.0))
    st, _ = plant.step(st, [0.0, 0.0, -0.32 * 9.81], 0.005, cfg)
    assert st.q[1] == 0.5
    ok_velocity = st.qd[1] <= 0.0  # on the stop: no velocity into it
    for _ in range(10):
        st, _ = plant.step(st, [0.0, 0.0, -0.32 * 9.81], 0.005, cfg)
    assert st.q[1] == 0.5 and st.qd[1] == 0.0
    assert ok_velocity and st.endstop_hits[1] == 1, (ok_velocity, st.endstop_hits)


def test_end_stop_batch_and_huge_efforts_never_nan():
    """A batch pushing every prismatic joint both ways with an (unlimited) huge effort.

    (Joint 1 has no stops; a huge torque on it would just spin it up, so it gets none.)
    """
    cfg = plant.PlantConfig(effort_limit=(1e12, 1e12, 1e12))
    st = plant.PlantState.initial(batch=(4,))
    tau = np.array([[0.0, 1e12, 1e12], [0.0, -1e12, -1e12],
                    [0.0, 1e12, -1e12], [0.0, -1e12, 1e12]])
    for _ in range(20):
        st, applied = plant.step(st, tau, DT, cfg)
        assert np.all(np.isfinite(st.q)) and np.all(np.isfinite(st.qd))
        assert np.all(st.q[:, 1:] >= cfg.q_min[1:]) and np.all(st.q[:, 1:] <= cfg.q_max[1:])
    np.testing.assert_array_equal(applied, tau)
    np.testing.assert_array_equal(st.q[:, 1:], [[0.5, 0.5], [-0.1, -0.1], [0.5, -0.1],
                                                [-0.1, 0.5]])
    np.testing.assert_array_equal(st.qd[:, 1:], 0.0)
    np.testing.assert_array_equal(st.endstop_hits[:, 1:], 1)
    assert np.all(st.endstop_hits[:, 0] == 0)  # joint 1 is continuous: no stops


def test_centrifugal_drive_into_radial_stop():
    """Spinning fast throws the radial joint outward into its stop; joint 1 keeps turning."""
    cfg = plant.PlantConfig()
    st = plant.PlantState.initial(q0=(0.0, 0.2, 0.1), qd0=(8.0, 0.0, 0.0))
    for _ in range(100):
        st, _ = plant.step(st, [0.0, 0.0, -0.32 * 9.81], DT, cfg)
        assert np.all(np.isfinite(st.q))
    assert st.q[1] == cfg.q_max[1] and st.qd[1] == 0.0
    assert st.endstop_hits[1] == 1
    assert st.qd[0] > 0.0
    np.testing.assert_allclose(st.q[2], 0.1, atol=1e-12)  # joint 3 held against gravity


# ------------------------------------------------------------------------------------------
# Saturation


def test_saturation_clips_and_returns_applied_effort():
    cfg = plant.PlantConfig(effort_limit=(1.0, 2.0, 3.0))
    st0 = plant.PlantState.initial(q0=(0.0, 0.2, 0.1))
    cmd = np.array([5.0, -7.0, 2.5])
    st, applied = plant.step(st0, cmd, DT, cfg)
    np.testing.assert_array_equal(applied, [1.0, -2.0, 2.5])
    # the dynamics saw the clipped effort
    st_ref, applied_ref = plant.step(st0, [1.0, -2.0, 2.5], DT, cfg)
    np.testing.assert_array_equal(st.q, st_ref.q)
    np.testing.assert_array_equal(st.qd, st_ref.qd)
    np.testing.assert_array_equal(applied_ref, [1.0, -2.0, 2.5])
    # default limit is +-10 on every joint
    _, applied = plant.step(st0, [11.0, -10.5, 9.0], DT, plant.PlantConfig())
    np.testing.assert_array_equal(applied, [10.0, -10.0, 9.0])
    np.testing.assert_array_equal(plant.saturate([[20.0, -20.0, 0.0]], [10.0, 5.0, 1.0]),
                                  [[10.0, -5.0, 0.0]])


# ------------------------------------------------------------------------------------------
# Disturbance


def test_disturbance_formula():
    d = plant.Disturbance(sine_amplitude=[0.3, 0.0, 0.5], sine_omega=[2.0, 1.0, 7.0],
                          sine_phase=[0.1, 0.0, -1.0], step_magnitude=[0.0, 1.5, -0.7],
                          step_time=[0.0, 2.0, 3.0])
    t = np.linspace(0.0, 5.0, 501)  # contains 2.0 and 3.0 exactly
    assert 2.0 in t and 3.0 in t
    out = d(t)
    assert out.shape == (501, 3)
    for k, tk in enumerate(t):
        for j in range(3):
            expected = ((d.step_magnitude[j] if tk >= d.step_time[j] else 0.0)
                        + d.sine_amplitude[j] * math.sin(d.sine_omega[j] * tk + d.sine_phase[j]))
            assert out[k, j] == pytest.approx(expected, rel=1e-14, abs=1e-15)
    # scalar time
    np.testing.assert_allclose(d(2.0), [0.3 * math.sin(4.1), 1.5, 0.5 * math.sin(13.0)],
                               rtol=1e-14)
    assert not d.is_zero


def test_disturbance_zero_by_default():
    d = plant.Disturbance()
    assert d.is_zero
    np.testing.assert_array_equal(d(np.linspace(0, 10, 11)), np.zeros((11, 3)))
    cfg = plant.PlantConfig()
    assert cfg.disturbance_free and cfg.disturbance.is_zero
    # only a phase or frequency is still no disturbance
    assert plant.Disturbance(sine_omega=[1, 2, 3], sine_phase=[1, 1, 1]).is_zero


def test_step_disturbance_acts_like_extra_effort():
    """A step disturbance active from t = 0 is the same as adding it to the effort."""
    c = np.array([0.2, -0.3, 0.4])
    cfg_d = plant.PlantConfig(disturbance=plant.Disturbance(step_magnitude=c))
    st_d = st = plant.PlantState.initial(q0=(0.0, 0.2, 0.1))
    tau = np.array([0.1, 0.2, -3.0])
    for _ in range(50):
        st_d, applied = plant.step(st_d, tau, DT, cfg_d)
        st, _ = plant.step(st, tau + c, DT, plant.PlantConfig())
    np.testing.assert_array_equal(applied, tau)  # the disturbance is not part of the effort
    np.testing.assert_allclose(st_d.q, st.q, rtol=0, atol=1e-14)
    np.testing.assert_allclose(st_d.qd, st.qd, rtol=0, atol=1e-13)


def test_disturbance_batch():
    amp = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    d = plant.Disturbance(sine_amplitude=amp, sine_omega=[1.0, 2.0, 3.0])
    out = d(0.5)
    assert out.shape == (2, 3)
    np.testing.assert_allclose(out, amp * np.sin(np.array([1.0, 2.0, 3.0]) * 0.5), rtol=1e-15)


# ------------------------------------------------------------------------------------------
# State and configuration


def test_plant_state_initial_and_time():
    st = plant.PlantState.initial(q0=(0.1, 0.2, 0.3), qd0=(1.0, 2.0, 3.0), batch=(2, 4))
    assert st.q.shape == st.qd.shape == st.endstop_hits.shape == (2, 4, 3)
    assert st.t == 0.0
    assert st.endstop_hits.dtype.kind == 'i' and np.all(st.endstop_hits == 0)
    np.testing.assert_array_equal(st.q[1, 3], [0.1, 0.2, 0.3])
    st.q[0, 0, 0] = 5.0  # writable copies, not broadcast views
    assert st.q[1, 1, 0] == 0.1
    st1, _ = plant.step(st, np.zeros(3), DT, plant.PlantConfig())
    st2, _ = plant.step(st1, np.zeros(3), DT, plant.PlantConfig())
    assert st2.t == pytest.approx(2 * DT, rel=1e-15)
    assert st1.q.shape == (2, 4, 3)
    # a state without a hit counter is accepted
    st3, _ = plant.step(plant.PlantState(q=np.zeros(3), qd=np.zeros(3)), np.zeros(3), DT,
                        plant.PlantConfig())
    assert st3.endstop_hits.shape == (3,)


def test_plant_config_validation_and_uncertainty():
    with pytest.raises(ValueError):
        plant.PlantConfig(substeps=0)
    cfg = plant.PlantConfig().with_uncertainty(m_scale=[1.04, 0.96, 1.0], J_scale=0.97)
    np.testing.assert_allclose(cfg.params.m, M_ * [1.04, 0.96, 1.0], rtol=1e-15)
    np.testing.assert_allclose(cfg.params.J, J_ * 0.97, rtol=1e-15)


def test_batched_plant_matches_individual_arms():
    rng = np.random.default_rng(11)
    N = 4
    params = dyn.NOMINAL.scaled(rng.uniform(0.96, 1.04, (N, 3)), rng.uniform(0.96, 1.04, (N, 3)))
    dist = plant.Disturbance(sine_amplitude=rng.uniform(0, 0.3, (N, 3)),
                             sine_omega=[1.0, 2.0, 3.0])
    cfg = plant.PlantConfig(params=params, disturbance=dist)
    q0 = np.column_stack([rng.uniform(-1, 1, N), rng.uniform(0.1, 0.3, N), rng.uniform(0, 0.2, N)])
    qd0 = rng.uniform(-1, 1, (N, 3))
    taus = rng.uniform(-2, 2, (30, N, 3)) + [0, 0, -3.0]
    st = plant.PlantState.initial(q0, qd0, batch=(N,))
    for tau in taus:
        st, _ = plant.step(st, tau, DT, cfg)
    for i in range(N):
        cfg_i = plant.PlantConfig(
            params=dyn.PlantParams(m=params.m[i], J=params.J[i]),
            disturbance=plant.Disturbance(sine_amplitude=dist.sine_amplitude[i],
                                          sine_omega=[1.0, 2.0, 3.0]))
        sti = plant.PlantState.initial(q0[i], qd0[i])
        for tau in taus:
            sti, _ = plant.step(sti, tau[i], DT, cfg_i)
        np.testing.assert_allclose(st.q[i], sti.q, rtol=0, atol=1e-13)
        np.testing.assert_allclose(st.qd[i], sti.qd, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(st.endstop_hits[i], sti.endstop_hits)
