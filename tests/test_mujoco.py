"""The hand-derived model (dynamics.py, plant.py) against MuJoCo, an independent rigid-body
engine, on the MJCF the simulator generates (mjcf.py), and the MuJoCo engine of the simulator.

MuJoCo's model has four joints (theta1, l_c2, the carriage, l_c3) and the carriage follows l_c2
through a joint equality constraint, so its quantities are reduced to the arm's three joints
with the coupling's Jacobian T (q_full = T q): M = T^T M_full T, C qd + G = T^T qfrc_bias.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip('mujoco')

from cylarm_common import dynamics  # noqa: E402
from cylarm_sim_node import mjcf, plant, sim_schema, sim_settings  # noqa: E402
from cylarm_sim_node.mujoco_plant import SPEC, MujocoPlant  # noqa: E402
from cylarm_tuner.plant_loop import run_loop, sim_values  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
T = np.array([[1.0, 0, 0], [0, 1, 0], [0, 1, 0], [0, 0, 1]])  # theta1, l_c2, carriage, l_c3
CARRIAGE = 2  # the carriage's dof in the MuJoCo model


def _plant(overrides=None) -> MujocoPlant:
    return sim_settings.settings(sim_values('mujoco', overrides)).plant


def _forward(p: MujocoPlant, q, qd, tau=(0.0, 0.0, 0.0)):
    """MuJoCo's model and data at (q, qd) with the carriage on its constraint, effort tau."""
    m, d = p.model, p.data
    mujoco.mj_setState(m, d, p.initial(q, qd).physics, SPEC)
    d.ctrl[:] = tau
    mujoco.mj_forward(m, d)
    return m, d


def _params(p: MujocoPlant) -> dynamics.PlantParams:
    return sim_schema.config_from_values(p.values).params


# ------------------------------------------------------------------ the model
def test_the_installed_mjcf_is_the_generated_one():
    from ament_index_python.packages import get_package_share_directory
    text = mjcf.mjcf_text()
    assert (ROOT / 'cylarm_sim_node' / 'mjcf' / 'cylarm.xml').read_text() == text, \
        'regenerate: python -m cylarm_sim_node.mjcf > cylarm_sim_node/mjcf/cylarm.xml'
    installed = Path(get_package_share_directory('cylarm_sim_node')) / 'mjcf' / 'cylarm.xml'
    assert installed.read_text() == text


def test_mujoco_loads_the_mjcf_with_table_2_stops_and_effort_limits():
    m = mujoco.MjModel.from_xml_path(str(ROOT / 'cylarm_sim_node' / 'mjcf' / 'cylarm.xml'))
    masses = [m.body(n).mass[0] for n in ('link1', 'link2', 'link3')]
    assert masses == list(dynamics.NOMINAL_MASSES)
    for name, J in zip(('link1', 'link2', 'link3'), dynamics.NOMINAL_INERTIAS):
        np.testing.assert_array_equal(m.body(name).inertia, [J, J, J])
    assert m.nq == m.nv == 4 and m.neq == 1 and m.nu == 3
    j1, j2, j3 = (m.joint(n) for n in sim_schema.BY_NAME['joints'].default)
    assert not j1.limited[0]  # the default has no stop on theta1
    assert list(j2.range) == [plant.DEFAULT_Q_MIN[1], plant.DEFAULT_Q_MAX[1]] and j2.limited[0]
    assert list(j3.range) == [plant.DEFAULT_Q_MIN[2], plant.DEFAULT_Q_MAX[2]] and j3.limited[0]
    np.testing.assert_array_equal(m.actuator_ctrlrange, [[-10.0, 10.0]] * 3)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 and m.opt.timestep == 1e-3
    # every geom is visual only: nothing collides, nothing adds mass
    assert not np.any(m.geom_contype) and not np.any(m.geom_conaffinity)


def _states(n, rng, lo=(-math.pi, -0.1, -0.1), hi=(math.pi, 0.5, 0.5)):
    """n states across the joint ranges (the default end stops) and brisk velocities."""
    q = rng.uniform(lo, hi, (n, 3))
    qd = rng.uniform((-3.0, -1.5, -1.5), (3.0, 1.5, 1.5), (n, 3))
    return q, qd


PLANTS = [{}, {'plant.m_scale': [1.4, 0.6, 1.3], 'plant.J_scale': [0.7, 1.5, 0.9]},
          {'plant.m': [2.0, 0.05, 1.1], 'plant.J': [0.3, 0.001, 0.01]}]


def test_mass_matrix_bias_and_inverse_dynamics_equal_mujocos():
    """300 states on 3 plants: M(q), C(q, qd) qd + G and the inverse dynamics of the project
    equal MuJoCo's (mj_fullM, qfrc_bias, mj_inverse, mj_rne) to rounding, 1e-12 relative:
    both are exact evaluations of the same rigid bodies, nothing is integrated or iterated."""
    rng = np.random.default_rng(21)
    worst = dict.fromkeys(('M', 'bias', 'inverse', 'rne'), 0.0)
    for overrides in PLANTS:
        p = _plant(overrides)
        params = _params(p)
        for q, qd in zip(*_states(100, rng)):
            m, d = _forward(p, q, qd)
            M = np.zeros((m.nv, m.nv))
            mujoco.mj_fullM(m, d, M)
            M_ours = np.diag(dynamics.mass_diag(q, params))
            worst['M'] = max(worst['M'], np.abs(T.T @ M @ T - M_ours).max() / np.abs(M_ours).max())
            bias = dynamics.coriolis(q, qd, params) + dynamics.gravity(params)
            scale = 1.0 + np.abs(bias).max()
            worst['bias'] = max(worst['bias'], np.abs(T.T @ d.qfrc_bias - bias).max() / scale)
            # inverse dynamics of the project's forward dynamics: back to the effort
            tau = rng.uniform(-10.0, 10.0, 3)
            qdd = dynamics.forward_dynamics(q, qd, tau, params)
            d.qacc[:] = T @ qdd
            mujoco.mj_inverse(m, d)
            scale = 1.0 + np.abs(tau).max()
            worst['inverse'] = max(worst['inverse'],
                                   np.abs(T.T @ d.qfrc_inverse - tau).max() / scale)
            out = np.zeros(m.nv)
            mujoco.mj_rne(m, d, 1, out)  # M qacc + C qd + G
            worst['rne'] = max(worst['rne'], np.abs(T.T @ out - tau).max() / scale)
    print('largest relative differences over 300 states:', worst)
    assert max(worst.values()) < 1e-12, worst


def test_forward_dynamics_equal_mujocos_qacc_with_its_soft_coupling():
    """qdd of the project against MuJoCo's qacc (mj_forward) at 300 states.

    MuJoCo solves the coupling as a soft constraint: its force is A / (A + R) of the exact one
    (A = J M^-1 J^T, R = MuJoCo's regulariser, R/A about 6e-5 at impedance 0.9999), so
    qacc = T qdd + M^-1 J^T (A^-1 - (A + R)^-1) J a0 with a0 MuJoCo's unconstrained
    acceleration. That identity must hold to rounding (1e-9 relative). The raw difference is
    what the softness leaves at an instant with the coupling exactly satisfied (measured
    2.7e-3 of |qdd| + 1); in a step the constraint's spring takes it up within its 2 ms time
    constant, so trajectories differ by far less (the coupling and episode tests below)."""
    rng = np.random.default_rng(22)
    identity = raw = 0.0
    for overrides in PLANTS:
        p = _plant(overrides)
        params = _params(p)
        for q, qd in zip(*_states(100, rng)):
            tau = rng.uniform(-10.0, 10.0, 3)
            m, d = _forward(p, q, qd, tau)
            qdd = dynamics.forward_dynamics(q, qd, tau, params)
            assert d.nefc == 1 and d.efc_pos[0] == 0.0  # only the coupling, not violated
            M = np.zeros((m.nv, m.nv))
            mujoco.mj_fullM(m, d, M)
            J = d.efc_J.reshape(d.nefc, m.nv)
            Minv_Jt = np.linalg.solve(M, J.T)
            A = (J @ Minv_Jt)[0, 0]
            R = d.efc_R[0]
            soft = (1.0 / A - 1.0 / (A + R)) * (J @ d.qacc_smooth)[0]
            predicted = T @ qdd + Minv_Jt[:, 0] * soft
            scale = 1.0 + np.abs(qdd).max()
            identity = max(identity, np.abs(d.qacc - predicted).max() / scale)
            raw = max(raw, np.abs(d.qacc[[0, 1, 3]] - qdd).max() / scale)
    print(f'forward dynamics: identity residual {identity:.2e}, raw |qacc - qdd| / (1 + |qdd|) '
          f'{raw:.2e}')
    assert identity < 1e-9
    assert raw < 1e-2


def test_paper_scenario_on_mujoco_agrees_with_native():
    """ot2fsmc's paper scenario (20 s) in process on both engines: the native loop is the
    compiled episode runner (to rounding), and MuJoCo's f agrees with it to 1e-6 relative
    (measured 2e-8): the native RK4 at 10 ms is within 1e-6 of the exact held-effort solution
    (tests/test_plant.py), MuJoCo's at 1 ms closer, and the coupling gives way by < 1e-7 m."""
    from cylarm_controller_node import schema
    from cylarm_tuner.episode import Scenario, run_episode
    native = run_loop(sim_values('native'), 'ot2fsmc')
    ref = run_episode(schema.controller_params(schema.defaults('ot2fsmc')), Scenario())
    assert float(native.metrics.cost) == pytest.approx(float(ref.metrics.cost), rel=1e-12)
    on_mujoco = run_loop(sim_values('mujoco'), 'ot2fsmc')
    f_native, f_mujoco = float(native.metrics.cost), float(on_mujoco.metrics.cost)
    dq = np.abs(on_mujoco.q - native.q).max()
    print(f'f native {f_native:.9f}, MuJoCo {f_mujoco:.9f}, relative '
          f'{abs(f_mujoco / f_native - 1):.1e}; max |dq| {dq:.1e}')
    assert f_mujoco == pytest.approx(f_native, rel=1e-6)
    np.testing.assert_allclose(on_mujoco.q, native.q, rtol=0, atol=1e-6)
    np.testing.assert_allclose(on_mujoco.u, native.u, rtol=0, atol=1e-4)


def test_the_coupling_gives_way_by_nanometres_in_the_paper_scenario():
    """Link 3's carriage against joint 2 (the soft equality constraint's violation): in the
    paper scenario (ot2fsmc's efforts replayed) below 1e-7 m (measured 1.5e-8, it scales with
    h^2); under 2 s of full efforts, spinning at 3 rad/s and end-stop hits at 2.5 m/s, the worst
    the constraint meets, below 2e-6 m (measured 1.1e-6)."""
    p = _plant()

    def violation(state):
        mujoco.mj_setState(p.model, p.data, state.physics, SPEC)
        return abs(p.data.qpos[CARRIAGE] - p.data.qpos[1])

    state, worst = p.initial((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), 0.0
    for u in run_loop(sim_values('native'), 'ot2fsmc').u:
        state, _ = p.step(state, u, 0.01)
        worst = max(worst, violation(state))
    print(f'coupling violation: paper scenario {worst:.1e} m', end='')
    assert worst < 1e-7
    state, worst = p.initial((0.0, 0.2, 0.1), (3.0, 0.0, 0.0)), 0.0
    for k in range(200):
        tau = [10.0 * math.sin(0.3 * k), 10.0 if (k // 40) % 2 == 0 else -10.0, -3.0]
        state, _ = p.step(state, tau, 0.01)
        worst = max(worst, violation(state))
    print(f', full efforts and end-stop hits {worst:.1e} m')
    assert state.endstop_hits[1] >= 2
    assert worst < 2e-6


# ------------------------------------------------------------------ end stops
def _open_loop(engine, efforts, overrides=None, seconds=1.6, q0=(0.0, 0.0, 0.0)):
    s = sim_settings.settings(sim_values(engine, overrides))
    state = s.plant.initial(q0, (0.0, 0.0, 0.0))
    q, hits = [state.q], []
    for k in range(int(round(seconds / s.step))):
        state, _ = s.plant.step(state, efforts(k * s.step), s.step)
        q.append(state.q)
        hits.append(state.endstop_hits.copy())
    return np.array(q), np.array(hits)


def test_end_stops_as_mujoco_limits_hit_as_the_native_stops():
    """Joint 2 pushed onto its upper stop then its lower one, joint 3 falling onto its stop:
    MuJoCo's joint limits (soft, time constant 2 ms) count the same hits in the same periods
    as the native inelastic stops, rest on the stop within 1e-6 m, and the trajectories differ
    by at most what the soft stop gives way on impact (a few mm, gone within one period)."""
    def efforts(t):
        return [0.0, 10.0 if t < 0.6 else -10.0, 0.0]
    qn, hn = _open_loop('native', efforts)
    qm, hm = _open_loop('mujoco', efforts)
    assert hn[-1].tolist() == [0, 2, 1]
    np.testing.assert_array_equal(hm, hn)  # every period's counts
    np.testing.assert_allclose(qm[-1], qn[-1], atol=1e-6)
    assert qn[-1][1] == -0.1 and qn[-1][2] == 0.5
    print(f'largest difference {np.abs(qm - qn).max():.1e}')
    assert np.abs(qm - qn).max() < 5e-3


def test_a_stop_on_joint_1_is_a_limited_hinge():
    def efforts(t):
        return [1.0, 0.0, -dynamics.NOMINAL_MASSES[2] * dynamics.GRAVITY]
    stops = {'limits.q_min': [-0.2, -0.1, -0.1], 'limits.q_max': [0.3, 0.5, 0.5]}
    qn, hn = _open_loop('native', efforts, stops, seconds=0.5)
    qm, hm = _open_loop('mujoco', efforts, stops, seconds=0.5)
    assert hn[-1].tolist() == hm[-1].tolist() == [1, 0, 0]
    assert qm[-1][0] == pytest.approx(0.3, abs=1e-6)


# ------------------------------------------------------------------ the engine's bad input
def test_a_model_file_that_does_not_exist_is_refused():
    with pytest.raises(ValueError, match="mujoco.model: no such file '/nonexistent/arm.xml'"):
        _plant({'mujoco.model': '/nonexistent/arm.xml'})


def _model_file(tmp_path, text: str) -> str:
    path = tmp_path / 'arm.xml'
    path.write_text(text)
    return str(path)


def test_a_model_file_whose_joints_do_not_match_is_refused(tmp_path):
    text = mjcf.mjcf_text()
    renamed = _model_file(tmp_path, text.replace('"joint3"', '"lift"'))
    with pytest.raises(ValueError, match=r"no joint named 'joint3' .*the model has joint1, "
                       r"joint2, joint2_carriage, lift"):
        _plant({'mujoco.model': renamed})
    # joint 1 a slide instead of a hinge
    root = ET.fromstring(text)
    next(j for j in root.iter('joint') if j.get('name') == 'joint1').set('type', 'slide')
    with pytest.raises(ValueError, match="joint 'joint1' must be a hinge"):
        _plant({'mujoco.model': _model_file(tmp_path, ET.tostring(root, encoding='unicode'))})
    # two motors on joint 2
    root = ET.fromstring(text)
    actuators = root.find('actuator')
    actuators.append(ET.fromstring('<motor name="extra" joint="joint2" gear="2"/>'))
    with pytest.raises(ValueError, match="joint 'joint2' has 2 actuators; the simulator"):
        _plant({'mujoco.model': _model_file(tmp_path, ET.tostring(root, encoding='unicode'))})
    with pytest.raises(ValueError, match='mujoco.model .*arm.xml: .*'):
        _plant({'mujoco.model': _model_file(tmp_path, '<mujoco><worldbody>')})


def test_a_model_file_runs_as_the_generated_model(tmp_path):
    path = _model_file(tmp_path, mjcf.mjcf_text())
    a, b = _plant(), _plant({'mujoco.model': path})
    sa, sb = a.initial((0.1, 0.2, 0.0), (0.5, 0.1, 0.0)), b.initial((0.1, 0.2, 0.0),
                                                                     (0.5, 0.1, 0.0))
    for _ in range(20):
        sa, ua = a.step(sa, [0.3, -1.0, -2.0], 0.01)
        sb, ub = b.step(sb, [0.3, -1.0, -2.0], 0.01)
    np.testing.assert_array_equal(sa.q, sb.q)
    np.testing.assert_array_equal(ua, ub)


def test_an_effort_limit_of_zero_is_a_joint_without_a_motor(tmp_path):
    """limits.effort 0 (a passive joint) has no MuJoCo form but no motor; a model file's
    joint without an actuator is passive in the same way, and a gear scales the command."""
    values = sim_values('mujoco', {'limits.effort': [0.0, 5.0, 0.0]})
    p = sim_settings.settings(values).plant
    assert p.model.nu == 1
    native = sim_settings.settings(dict(values, engine='native')).plant
    sm, um = p.step(p.initial((0, 0.2, 0), (0, 0, 0)), [3.0, 7.0, -1.0], 0.01)
    sn, un = native.step(native.initial((0, 0.2, 0), (0, 0, 0)), [3.0, 7.0, -1.0], 0.01)
    np.testing.assert_array_equal(um, [0.0, 5.0, 0.0])
    np.testing.assert_array_equal(um, un)
    np.testing.assert_allclose(sm.q, sn.q, atol=1e-9)
    root = ET.fromstring(mjcf.mjcf_text())
    actuators = root.find('actuator')
    actuators.remove(next(a for a in actuators if a.get('joint') == 'joint1'))
    next(a for a in actuators if a.get('joint') == 'joint2').set('gear', '2')
    path = _model_file(tmp_path, ET.tostring(root, encoding='unicode'))
    p = _plant({'mujoco.model': path, 'limits.effort': [10.0, 10.0, 10.0]})
    _, u = p.step(p.initial((0, 0.2, 0), (0, 0, 0)), [3.0, 4.0, -1.0], 0.01)
    np.testing.assert_allclose(u, [0.0, 4.0, -1.0], rtol=1e-15)


def test_a_live_plant_change_rebuilds_the_generated_model():
    """The new plant from the next step on: the same as a model built for the new values from
    the same state, not the old one."""
    values = sim_values('mujoco')
    s0 = sim_settings.settings(values)
    state = s0.plant.initial((0.0, 0.2, 0.1), (1.0, 0.0, 0.0))
    state, _ = s0.plant.step(state, [1.0, 1.0, -2.0], 0.01)
    changed = dict(values, **{'plant.m_scale': [1.0, 1.5, 1.2]})
    s1 = sim_settings.settings(changed, s0)
    assert s1.plant.model is not s0.plant.model
    assert s1.plant.model.body('link2').mass[0] == pytest.approx(1.5 * 0.32, rel=1e-15)
    fresh = sim_settings.settings(changed).plant
    new, _ = s1.plant.step(state, [1.0, 1.0, -2.0], 0.01)
    expected, _ = fresh.step(state, [1.0, 1.0, -2.0], 0.01)
    old, _ = s0.plant.step(state, [1.0, 1.0, -2.0], 0.01)
    np.testing.assert_array_equal(new.qd, expected.qd)
    assert np.abs(new.qd - old.qd).max() > 1e-4
    # a change that leaves the model alone (duration) keeps the compiled model
    assert sim_settings.settings(dict(changed, duration=5.0), s1).plant.model is s1.plant.model


def test_a_live_plant_change_with_a_model_file_is_refused(tmp_path):
    values = sim_values('mujoco', {'mujoco.model': _model_file(tmp_path, mjcf.mjcf_text())})
    s0 = sim_settings.settings(values)
    with pytest.raises(ValueError, match=r'plant\.m_scale: the simulated arm is the model file '
                       r'.*arm\.xml \(mujoco\.model\); edit the file and restart'):
        sim_settings.settings(dict(values, **{'plant.m_scale': [1.0, 1.5, 1.2]}), s0)
    # what the file does not hold still applies: the effort limit
    s1 = sim_settings.settings(dict(values, **{'limits.effort': [1.0, 1.0, 1.0]}), s0)
    _, applied = s1.plant.step(s1.plant.initial((0, 0, 0), (0, 0, 0)), [5.0, -5.0, 0.5], 0.01)
    np.testing.assert_array_equal(applied, [1.0, -1.0, 0.5])


def test_a_live_change_that_removes_a_motor_goes_on_from_the_same_state():
    """limits.effort 0 on a joint removes its actuator from the generated model, so MuJoCo's
    integration state changes size: the rebuilt model goes on from the state's q and qd, as
    the old model would with that joint's effort 0 (up to MuJoCo's warm start)."""
    values = sim_values('mujoco')
    s0 = sim_settings.settings(values)
    state = s0.plant.initial((0.0, 0.2, 0.1), (1.0, 0.0, 0.0))
    for _ in range(5):
        state, _ = s0.plant.step(state, [1.0, 1.0, -2.0], 0.01)
    s1 = sim_settings.settings(dict(values, **{'limits.effort': [0.0, 10.0, 10.0]}), s0)
    assert s1.plant.model.nu == 2 and s0.plant.model.nu == 3
    new, applied = s1.plant.step(state, [1.0, 1.0, -2.0], 0.01)
    old, _ = s0.plant.step(state, [0.0, 1.0, -2.0], 0.01)
    np.testing.assert_array_equal(applied, [0.0, 1.0, -2.0])
    assert new.t == pytest.approx(state.t + 0.01) and new.model is s1.plant.model
    np.testing.assert_allclose(new.q, old.q, atol=1e-9)
    np.testing.assert_allclose(new.qd, old.qd, atol=1e-6)
    again, _ = s1.plant.step(new, [1.0, 1.0, -2.0], 0.01)   # and on, in the new model
    assert np.all(np.isfinite(again.q))


def test_an_effort_limit_beyond_a_model_files_control_range_is_refused(tmp_path):
    """The file's motor clips at ctrlrange x gear: a larger limit, at start-up or live, would
    be accepted and silently not applied."""
    values = sim_values('mujoco', {'mujoco.model': _model_file(tmp_path, mjcf.mjcf_text())})
    s0 = sim_settings.settings(values)
    words = r"limits\.effort 20 of joint 'joint1': the model file .*arm\.xml lets its motor give 10"
    with pytest.raises(ValueError, match=words):
        sim_settings.settings(dict(values, **{'limits.effort': [20.0, 10.0, 10.0]}), s0)
    with pytest.raises(ValueError, match=words):
        sim_settings.settings(dict(values, **{'limits.effort': [20.0, 10.0, 10.0]}))


def test_a_model_file_given_to_the_native_engine_is_named_in_a_warning():
    from cylarm_sim_node import engines
    note = engines.unused_model('native', sim_values('native', {'mujoco.model': '/x/arm.xml'}))
    assert "mujoco.model '/x/arm.xml' is not used: the engine is native" in note
    assert engines.unused_model('mujoco', sim_values('mujoco', {'mujoco.model': '/x'})) == ''
    assert engines.unused_model('native', sim_values('native')) == ''


def test_an_unstable_step_is_a_non_finite_state(tmp_path, monkeypatch):
    """A step MuJoCo cannot follow (it would reset its data) is reported as non-finite, which
    the simulator refuses (faithful range), never as the reset state; MuJoCo's warning is kept,
    not written into a MUJOCO_LOG.TXT of the working directory."""
    from cylarm_sim_node import mujoco_plant
    monkeypatch.chdir(tmp_path)
    p = _plant({'limits.effort': [1e6, 1e6, 1e6], 'plant.m': [1e-6, 1e-6, 1e-6],
                'plant.J': [1e-9, 1e-9, 1e-9]})
    state = p.initial((0.0, 0.2, 0.0), (0.0, 0.0, 0.0))
    for _ in range(50):
        state, _ = p.step(state, [1e6, 1e6, 1e6], 0.01)
        if not np.all(np.isfinite(state.q)):
            break
    assert not np.all(np.isfinite(state.q))
    assert 'simulation is unstable' in mujoco_plant.last_warning[0]
    assert not (tmp_path / 'MUJOCO_LOG.TXT').exists()


# ------------------------------------------------------------------ the report's figures
def test_engine_figures_one_png_per_joint_and_a_still(tmp_path, capsys):
    """engines_joint{1,2,3}.png always; the still where a headless OpenGL exists (skipped with
    a note naming why otherwise)."""
    from cylarm_tuner import engine_figures
    names = engine_figures.write(tmp_path, duration=1.0)
    assert names[:3] == [f'engines_joint{j}.png' for j in (1, 2, 3)]
    for name in names:
        assert (tmp_path / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n', name
    if 'mujoco_still.png' not in names:
        assert 'MuJoCo still skipped: no offscreen OpenGL' in capsys.readouterr().err


# ------------------------------------------------------------------ through ROS
def test_the_main_job_through_ros_on_mujoco_is_the_in_process_mujoco_loop(ros_domain):
    """closed_loop's episode with the simulator process on engine:=mujoco (as `--engine
    mujoco` starts it): the same states as the in-process loop on the MuJoCo engine."""
    from cylarm_tuner import closed_loop, ros_episode
    rec = ros_episode.run_ros_episode('smc', duration=0.5, engine='mujoco', timeout=60.0)
    ref = run_loop(sim_values('mujoco'), 'smc', duration=0.5)
    np.testing.assert_allclose(rec.q, ref.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec.effort[1:], ref.u, rtol=0, atol=1e-12)
    with pytest.raises(SystemExit):
        closed_loop.main(['--engine', 'bullet'])
