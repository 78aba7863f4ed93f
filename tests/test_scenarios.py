"""The scenarios where the controllers can differ (cylarm_tuner/scenarios.py) and what they add to
the plant (cylarm_sim_node/plant.py): friction, encoder noise, actuator delay, wide uncertainty,
payload, a larger disturbance. Each is checked against a reference written here from physics
or from the definition (energy balance, closed-form motion under friction, the shifted command
sequence, sample statistics), never against numbers taken from the code.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats
from scipy.integrate import simpson

from cylarm_controller_node import laws, schema
from cylarm_sim_node import plant
from cylarm_tuner import campaign_files, campaign_run, report, scenarios, tune as tune_mod
import no_figures
from cylarm_tuner.episode import Scenario, replay, run_costs, run_episode
from cylarm_tuner.objective import TuningProblem

M = np.array([0.46, 0.32, 0.32])   # Table 2, written here again
J = np.array([0.04624, 0.02545, 0.03616])
A, J13, G = M[1] + 4 * M[2], J.sum(), 9.81
FREE = dict(q_min=[-np.inf] * 3, q_max=[np.inf] * 3)   # no end stops
NEW = ('noise', 'delay', 'friction', 'uncertainty20', 'payload', 'disturbance3x')


def energy(q, qd, m3=M[2], a=A, j13=J13):
    """T + V of the Lagrangian of docs/design.md §1 (V = -m3 g q3, l_c3 positive downward)."""
    return (0.5 * (j13 + a * q[..., 1] ** 2) * qd[..., 0] ** 2 + 0.5 * a * qd[..., 1] ** 2
            + 0.5 * m3 * qd[..., 2] ** 2 - m3 * G * q[..., 2])


def run_plant(cfg, q0, qd0, tau, periods, dt=0.01):
    st = plant.PlantState.initial(q0, qd0)
    q, qd = [st.q], [st.qd]
    for _ in range(periods):
        st, _ = plant.step(st, np.asarray(tau, float), dt, cfg)
        q.append(st.q)
        qd.append(st.qd)
    return np.array(q), np.array(qd)


# ---------------------------------------------------------------------------------------------
# Friction

FC, FV = np.array(scenarios.FRICTION_COULOMB), np.array(scenarios.FRICTION_VISCOUS)


def test_friction_dissipates_energy_at_the_rate_of_its_power():
    # Zero effort, every joint sliding for the whole window: dE/dt = -sum(Fc |v| + Fv v^2),
    # integrated by Simpson's rule over the period samples (its error here: a few 1e-8 of the
    # total; 0.1 % more Coulomb friction would change the energy lost by 4e-5 of it).
    cfg = plant.PlantConfig(friction=plant.Friction(FC, FV), **FREE)
    q, qd = run_plant(cfg, [0.0, 0.2, 0.1], [1.0, 0.3, 0.2], np.zeros(3), 50)
    assert np.all(np.abs(qd) > 0.05)   # no joint stopped: the friction law is smooth here
    power = -(FC * np.abs(qd) + FV * qd ** 2).sum(axis=1)
    dissipated = simpson(power, dx=0.01)
    lost = energy(q[-1], qd[-1]) - energy(q[0], qd[0])
    assert dissipated < -0.05
    assert abs(lost - dissipated) <= 1e-6 * abs(dissipated), (lost, dissipated)
    # without friction the same motion keeps its energy
    q0, qd0 = run_plant(plant.PlantConfig(**FREE), [0.0, 0.2, 0.1], [1.0, 0.3, 0.2],
                        np.zeros(3), 50)
    assert abs(energy(q0[-1], qd0[-1]) - energy(q0[0], qd0[0])) < 1e-8


def test_coulomb_friction_holds_a_joint_still_under_a_smaller_effort():
    cfg = plant.PlantConfig(friction=plant.Friction(FC, FV), **FREE)
    q0 = np.array([0.3, 0.2, 0.1])
    hold = np.array([0.0, 0.0, -M[2] * G])     # the effort that balances gravity on joint 3
    q, qd = run_plant(cfg, q0, np.zeros(3), hold + 0.8 * FC * [1, 1, -1], 200)
    assert np.all(q == q0) and np.all(qd == 0.0)   # exactly still, 2 s, every joint
    # a larger effort slides: a v' = F - Fc - Fv v from rest, in closed form (joints 2, 3)
    F = 1.2 * FC
    q, qd = run_plant(plant.PlantConfig(friction=plant.Friction(FC, FV), substeps=10, **FREE),
                      q0, np.zeros(3), hold + [0.0, F[1], F[2]], 100)
    t = 1.0
    for j, mass in ((1, A), (2, M[2])):
        c = (F[j] - FC[j]) / FV[j]
        x = c * (t - mass / FV[j] * (1.0 - math.exp(-FV[j] * t / mass)))
        assert q[-1, j] - q0[j] == pytest.approx(x, rel=1e-6), j
    assert q[-1, 0] == q0[0]   # joint 1, without effort, stays at rest


def test_a_sliding_joint_comes_to_rest_where_coulomb_and_viscous_friction_stop_it():
    cfg = plant.PlantConfig(friction=plant.Friction(FC, FV), substeps=10, **FREE)
    v0 = 0.1
    q, qd = run_plant(cfg, [0.0, 0.2, 0.1], [0.0, v0, 0.0], [0.0, 0.0, -M[2] * G], 100)
    # a v' = -Fc - Fv v: stops at t* = (a/Fv) ln(1 + Fv v0/Fc), after x* = a v0/Fv - Fc t*/Fv
    t_stop = A / FV[1] * math.log(1.0 + FV[1] * v0 / FC[1])
    x_stop = A * v0 / FV[1] - FC[1] * t_stop / FV[1]
    assert t_stop < 0.5
    assert q[-1, 1] - 0.2 == pytest.approx(x_stop, abs=1e-6)
    assert np.all(np.abs(qd[60:]) < 1e-12) and np.ptp(q[60:], axis=0).max() < 1e-12
    assert np.all(q[:, 0] == 0.0) and np.all(q[:, 2] == 0.1)


@pytest.mark.parametrize('m', [[0.46, 0.32, 0.32], [1e-6, 1e-6, 1e-6]])
def test_stiction_gives_finite_values_at_rest_and_through_zero_velocity(m):
    rng = np.random.default_rng(3)
    cfg = plant.PlantConfig(params=plant.PlantParams(m=m), friction=plant.Friction(
        [100.0] * 3, [0.0] * 3), **FREE)
    st = plant.PlantState.initial()
    for k in range(300):
        st, _ = plant.step(st, rng.uniform(-10, 10, 3) if k % 50 else np.zeros(3), 0.01, cfg)
        assert np.all(np.isfinite(st.q)) and np.all(np.isfinite(st.qd))


# ---------------------------------------------------------------------------------------------
# Delay

@pytest.mark.parametrize('delay', [1, 3])
def test_a_delayed_episode_is_the_undelayed_plant_driven_by_the_shifted_commands(delay):
    ctrl = schema.controller_params(schema.defaults('smc'))
    sc = Scenario(duration=2.0, plant=plant.PlantConfig(delay=delay))
    ep = run_episode(ctrl, sc)
    commanded = np.clip(ep.u_eq + ep.u_r, -10.0, 10.0)   # what the law sent in each period
    np.testing.assert_array_equal(ep.u[:delay], 0.0)
    np.testing.assert_allclose(ep.u[delay:], commanded[:-delay], rtol=0, atol=1e-12)
    free = replay(ep.u, Scenario(duration=2.0))     # no delay: the shifted sequence itself
    np.testing.assert_allclose(free.q[:-1], ep.q, rtol=0, atol=1e-12)
    undelayed = run_episode(ctrl, Scenario(duration=2.0))
    assert np.abs(undelayed.q - ep.q).max() > 1e-3     # and the delay matters


# ---------------------------------------------------------------------------------------------
# Noise

def test_quantisation_error_is_at_most_half_a_count():
    step = np.array(scenarios.NOISE_Q_STEP)
    assert step[0] == pytest.approx(2 * math.pi / 4096)
    cfg = plant.PlantConfig(noise=plant.Noise(q_step=step))
    rng = np.random.default_rng(0)
    for k in range(2000):
        q = rng.uniform(-10, 10, 3) * [1.0, 0.1, 0.1]
        if k < 10:
            q = step * (k - 5 + 0.5)   # exactly half way between two counts
        qm, qd = plant.measure(plant.PlantState(q=q, qd=np.ones(3), k=k), cfg)
        assert np.all(np.abs(qm - q) <= 0.5 * step * (1 + 1e-12)), (q, qm)
        counts = qm / step
        assert np.all(np.abs(counts - np.round(counts)) < 1e-6)
        assert np.all(qd == 1.0)    # no velocity noise asked for


def _velocity_noise(sigma, seed, periods):
    cfg = plant.PlantConfig(noise=plant.Noise(qd_sigma=sigma, seed=seed))
    return np.array([plant.measure(plant.PlantState(q=np.zeros(3), qd=np.zeros(3), k=k),
                                   cfg)[1] for k in range(periods)])


def test_velocity_noise_has_the_stated_sigma_and_is_seeded():
    sigma = np.array(scenarios.NOISE_QD_SIGMA)
    n = 20000
    x = _velocity_noise(sigma, 7, n) / sigma
    assert np.all(np.abs(x.mean(axis=0)) < 4 / math.sqrt(n))
    assert np.all(np.abs(x.std(axis=0) - 1) < 4 / math.sqrt(2 * n))
    for j in range(3):
        assert stats.kstest(x[:, j], 'norm').pvalue > 1e-3
    corr = np.corrcoef(np.vstack([x.T, np.roll(x[:, 0], 1)]))
    assert np.all(np.abs(corr[np.triu_indices(4, 1)]) < 4 / math.sqrt(n))  # joints, periods
    np.testing.assert_array_equal(_velocity_noise(sigma, 7, 50), _velocity_noise(sigma, 7, 50))
    assert np.all(_velocity_noise(sigma, 8, 50) != _velocity_noise(sigma, 7, 50))


def test_a_noisy_episode_is_the_node_loop_of_controller_measure_and_plant_step():
    # the simulator node's path, written out: the controller sees plant.measure of each state
    one = plant.PlantConfig(noise=plant.Noise(scenarios.NOISE_Q_STEP, scenarios.NOISE_QD_SIGMA,
                                              5))
    sc = Scenario(duration=1.0, plant=one)
    p = schema.controller_params(schema.defaults('t2fsmc'))
    ep = run_episode(p, sc)
    ctrl, st = laws.Controller(p), plant.PlantState.initial()
    r, rd, rdd = (np.ascontiguousarray(a) for a in sc.reference(ep.t))
    for k in range(sc.steps):
        np.testing.assert_allclose(st.q, ep.q[k], rtol=0, atol=1e-12)
        qm, qdm = (np.array(a) for a in plant.measure(st, one))
        u = ctrl.step(ep.t[k], qm, qdm, r[k].copy(), rd[k].copy(), rdd[k].copy())[0].copy()
        st, _ = plant.step(st, u, sc.dt, one)
    # the cost is the true error's: the same as the recorded q gives
    f = math.sqrt(((ep.r - ep.q) ** 2).sum() * sc.dt)
    assert run_costs(p, sc).cost == pytest.approx(f, rel=1e-12)
    assert run_costs(p, sc).cost != run_costs(p, Scenario(duration=1.0)).cost


# ---------------------------------------------------------------------------------------------
# Uncertainty, payload, disturbance

def _model(case):
    m, j = M * case.m_scale, J * case.J_scale
    return np.array([m[1] + 4 * m[2], j.sum(), m[2]])   # a, J13, m3


def test_the_twenty_percent_corners_bracket_every_plant_of_the_box():
    corners = np.array([_model(c) for c in scenarios.plant_cases('uncertainty20')])
    assert len(corners) == 4
    rng = np.random.default_rng(1)
    inside = [_model(scenarios.PlantCase('x', tuple(s[:3]), tuple(s[3:])))
              for s in rng.uniform(0.8, 1.2, (500, 6))] + [_model(scenarios.PlantCase('n'))]
    assert np.all((corners.min(0) <= inside) & (inside <= corners.max(0)))
    np.testing.assert_allclose(corners.min(0), 0.8 * _model(scenarios.PlantCase('n')))
    np.testing.assert_allclose(corners.max(0), 1.2 * _model(scenarios.PlantCase('n')))
    # the open-loop motion under a constant effort is bracketed too (a q2'' = F, m3 q3'' = ...)
    cfg = scenarios.batched_plant(scenarios.plant_cases('nominal,uncertainty20'))
    st = plant.PlantState.initial(batch=(1, 5))
    for _ in range(20):
        st, _ = plant.step(st, np.array([0.0, 1.0, -2.0]), 0.01, cfg)
    moved = st.q[0, :, 1:]
    assert np.all((moved[1:].min(0) < moved[0]) & (moved[0] < moved[1:].max(0)))


def test_the_payload_adds_its_mass_to_link_3_as_a_point_mass():
    cfg = scenarios.batched_plant(scenarios.plant_cases('payload'))
    m3 = M[2] + 0.16
    assert scenarios.PAYLOAD_MASS == 0.16
    st, _ = plant.step(plant.PlantState.initial(batch=(1, 1)), np.array([0.0, 1.0, -2.0]), 0.01,
                       cfg)
    # from rest, a constant acceleration: RK4 is exact, q = qdd dt^2 / 2
    assert st.q[0, 0, 1] == pytest.approx(1.0 / (M[1] + 4 * m3) * 0.01 ** 2 / 2, rel=1e-12)
    assert st.q[0, 0, 2] == pytest.approx((-2.0 / m3 + G) * 0.01 ** 2 / 2, rel=1e-12)
    np.testing.assert_array_equal(cfg.params.J, J[None, None])


def test_the_3x_disturbance_is_three_times_the_disturbance_term():
    cfg = scenarios.batched_plant(scenarios.plant_cases('nominal,disturbance,disturbance3x'))
    t = np.linspace(0.0, 20.0, 2001)
    d = cfg.disturbance(t[:, None, None])     # (K, 1, 3 plants, 3 joints)
    np.testing.assert_array_equal(d[:, 0, 0], 0.0)
    assert np.abs(d[:, 0, 1]).max() > 0.4
    np.testing.assert_allclose(d[:, 0, 2], 3.0 * d[:, 0, 1], rtol=1e-15, atol=1e-16)
    # joint 3 is linear (m3 q3'' = u3 + m3 g + d3): its response to d scales by 3 as well
    u = np.tile([0.0, 0.0, -M[2] * G + 0.3], (300, 1))

    def q3(amplitude, omega):
        cfg = plant.PlantConfig(disturbance=plant.Disturbance(sine_amplitude=amplitude,
                                                              sine_omega=omega), **FREE)
        return replay(u, Scenario(duration=3.0, plant=cfg)).q[:, 2]
    d1 = cfg.disturbance
    none, once = q3(np.zeros(3), d1.sine_omega[0, 1]), q3(d1.sine_amplitude[0, 1],
                                                         d1.sine_omega[0, 1])
    thrice = q3(d1.sine_amplitude[0, 2], d1.sine_omega[0, 2])
    assert np.abs(once - none).max() > 1e-3
    np.testing.assert_allclose(thrice - none, 3.0 * (once - none), rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# Names, batches, the command lines and files that take them

def test_every_new_scenario_runs_in_one_batch_as_it_runs_alone():
    names = ','.join(('nominal',) + NEW)
    prob = TuningProblem('smc', names, duration=0.5, seed=3)
    x = prob.space.encode(prob.base_values)[None]
    together = prob.evaluate(x)['scenario_cost'][0]
    assert len(together) == prob.n_scenarios == 1 + 1 + 1 + 1 + 4 + 1 + 1
    alone = np.concatenate([TuningProblem('smc', n, duration=0.5, seed=3).evaluate(x)[
        'scenario_cost'][0] for n in ('nominal',) + NEW])
    np.testing.assert_array_equal(together, alone)
    assert np.all(np.isfinite(together))
    assert len(set(together.tolist())) == len(together)   # ten plants, ten costs
    assert prob.labels[1:3] == ['noise', 'delay']


def test_scenario_parameters_are_simulator_parameters_within_their_bounds():
    from cylarm_common.paramspec import check_value
    from cylarm_sim_node.sim_schema import BY_NAME
    for name in scenarios.SCENARIOS:
        for case in scenarios.plant_cases(name, seed=11):
            for k, v in scenarios.sim_parameters(case).items():
                assert check_value(BY_NAME[k], v) is None, (name, k, v)


@pytest.mark.parametrize('bad', ['windy', 'noise,windy', 'delay:2', 'random:0', ','])
def test_an_unknown_scenario_is_refused_with_one_line(bad, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        tune_mod.main(['--scenarios', bad, '--quiet', '--out', 'out/t.yaml'])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('tune: error: --scenarios'), err
    assert not (tmp_path / 'out').exists()


def test_a_checkpoint_naming_an_unknown_scenario_is_refused_with_one_line(tmp_path,
                                                                          monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    args = ['--population', '3', '--iterations', '2', '--duration', '0.2', '--quiet',
            '--scenarios', 'friction,delay', '--out', 'out/t.yaml', '--checkpoint-every', '1']
    assert tune_mod.main(args) == 0
    ckpt = tmp_path / 'out' / 't.ckpt.json'   # tune keeps its last checkpoint
    doc = json.loads(ckpt.read_text())
    doc['options']['scenarios'] = ['friction', 'windy']
    ckpt.write_text(json.dumps(doc))
    with pytest.raises(SystemExit) as exc:
        tune_mod.main(['--resume', str(ckpt), '--quiet'])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and "unknown scenario 'windy'" in err, err


def test_a_campaign_on_the_new_scenarios_is_reported(tmp_path, monkeypatch):
    from dataclasses import asdict
    monkeypatch.setenv('SOURCE_DATE_EPOCH', '1700000000')
    out = tmp_path / 'camp'
    spec = campaign_files.CampaignSpec(variants=('smc',), seeds=(0,), population=3,
                                       iterations=2, duration=0.3, scenarios=NEW)
    date = campaign_files.open_folder(str(out), spec)
    o = spec.tune_options(str(out), 'smc', 0)
    campaign_run.write_tune(o, campaign_run.run_tune(asdict(o), date))
    rec = campaign_files.records(out)[('smc', 0)]
    assert len(rec['best_scenario_cost']) == 9
    no_figures.off(monkeypatch)  # it reads the text only
    assert report.main(['--campaign', str(out), '--out-dir', str(tmp_path / 'r'),
                        '--samples', '2']) == 0
    assert ','.join(NEW) in (tmp_path / 'r' / 'report.md').read_text()
