"""The scenarios' settings on the simulator node (friction.*, noise.*, actuator.delay_periods),
launch-free: a lock-step run of a scenario through ROS is the plant's own step and measurement,
a live set takes effect at the next step, and every bad value is refused with its reason while
the node keeps its values and its state."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

pytest.importorskip('rclpy')

from conftest import spin_until  # noqa: E402
from rclpy.exceptions import ParameterException  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402

from cylarm_sim_node import plant  # noqa: E402
from cylarm_sim_node.sim_node import SimNode  # noqa: E402
from cylarm_tuner import scenarios  # noqa: E402
from test_sim_node import DT, DT_NS, _set, connect, make, pd_policy, stamp_ns  # noqa: E402

ROUGH = scenarios.PlantCase('rough', coulomb=scenarios.FRICTION_COULOMB,
                            viscous=scenarios.FRICTION_VISCOUS, q_step=scenarios.NOISE_Q_STEP,
                            qd_sigma=scenarios.NOISE_QD_SIGMA, noise_seed=4, delay=1)


def test_a_scenario_through_ros_is_the_plant_step_and_measurement(executor, ros_context):
    n = 80
    params = dict(scenarios.sim_parameters(ROUGH), duration=n * DT)
    sim, probe = make(executor, ros_context, params, policy=pd_policy)
    assert spin_until(executor, lambda: sim.status().done, timeout=20.0), sim.status().step_count
    assert spin_until(executor, lambda: probe.states and stamp_ns(probe.states[-1]) == n * DT_NS,
                      timeout=20.0)
    one = plant.PlantConfig(
        friction=plant.Friction(scenarios.FRICTION_COULOMB, scenarios.FRICTION_VISCOUS),
        noise=plant.Noise(scenarios.NOISE_Q_STEP, scenarios.NOISE_QD_SIGMA, 4), delay=1)
    state = plant.PlantState.initial()
    expected = {0: plant.measure(state, one)}
    for k in range(n):
        state, applied = plant.step(state, probe.sent[k * DT_NS], DT, one)
        expected[k + 1] = plant.measure(state, one)
    np.testing.assert_allclose(sim.status().q, state.q, rtol=0, atol=1e-12)   # the true state
    np.testing.assert_allclose(sim.status().qd, state.qd, rtol=0, atol=1e-12)
    for msg in probe.states:      # what the controller saw: the encoders' q, qd
        q, qd = expected[stamp_ns(msg) // DT_NS]
        np.testing.assert_allclose(msg.position, q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(msg.velocity, qd, rtol=0, atol=1e-12)
    assert np.abs(np.array(probe.states[-1].velocity) - state.qd).max() > 1e-4   # noisy
    # the delay: the first period applied nothing, then each command one period late
    by_k = {stamp_ns(msg) // DT_NS: msg for msg in probe.states}
    np.testing.assert_array_equal(by_k[1].effort, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(by_k[2].effort, plant.saturate(probe.sent[0], 10.0))


def test_a_live_setting_takes_effect_at_the_next_step_and_bad_ones_are_refused(executor,
                                                                            ros_context):
    sim, probe = make(executor, ros_context, {'lockstep_sync_window': 0.0})
    connect(executor, sim, probe)
    client = AsyncParameterClient(probe, 'cylarm_sim')
    assert client.wait_for_services(timeout_sec=10.0)
    cmd = [0.05, 0.3, -3.0]
    probe.send(cmd)
    assert spin_until(executor, lambda: sim.status().step_count == 1)
    r = _set(executor, client, 'friction.coulomb', list(scenarios.FRICTION_COULOMB))
    assert r.successful, r.reason
    np.testing.assert_array_equal(sim.config.friction.coulomb, scenarios.FRICTION_COULOMB)
    rejected = {      # name: (value, what the one-line reason names)
        'noise.qd_sigma': ([0.01, -0.1, 0.0], 'noise.qd_sigma[1] = -0.1 is out of bounds'),
        'noise.q_step': ([0.0, 0.0, 0.5], 'noise.q_step[2] = 0.5 is out of bounds [0, 0.1]'),
        'noise.seed': (-1, 'noise.seed'),
        'actuator.delay_periods': (11, 'actuator.delay_periods'),
        'friction.coulomb': ([math.nan, 0.0, 0.0], 'friction.coulomb[0] = nan is not finite'),
        'friction.viscous': ([0.0, 0.0, 50.0], 'viscous friction within the range RK4 follows'),
    }
    for name, (value, text) in rejected.items():
        before = sim.get_parameter(name).value
        r = _set(executor, client, name, value)
        assert not r.successful and text in r.reason, (name, r.reason)
        assert r.reason.count('\n') == 0
        now = sim.get_parameter(name).value
        assert now == before or list(now) == list(before), name
    # the state and the settings are the last good ones: the next step is friction's step
    probe.send(cmd)
    assert spin_until(executor, lambda: sim.status().step_count == 2)
    s1, _ = plant.step(plant.PlantState.initial(), cmd, DT, plant.PlantConfig())
    s2, _ = plant.step(s1, cmd, DT, plant.PlantConfig(friction=plant.Friction(
        scenarios.FRICTION_COULOMB)))
    s2_free, _ = plant.step(s1, cmd, DT, plant.PlantConfig())
    np.testing.assert_allclose(sim.status().q, s2.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sim.status().qd, s2.qd, rtol=0, atol=1e-12)
    assert np.abs(s2.qd - s2_free.qd).max() > 1e-4   # friction made a difference


@pytest.mark.parametrize('params, words', [
    ({'noise.qd_sigma': [0.0, 0.0, 20.0]}, 'noise.qd_sigma[2] = 20 is out of bounds'),
    ({'actuator.delay_periods': 12}, 'actuator.delay_periods'),
    ({'engine': 'mujoco', 'friction.viscous': [0.1, 0.0, 0.0]}, 'need engine native'),
    ({'engine': 'mujoco', 'actuator.delay_periods': 1}, 'need engine native'),
])
def test_bad_scenario_settings_are_refused_at_start(ros_context, params, words):
    # rclpy refuses a scalar out of its integer range itself, before the node's check
    with pytest.raises((ValueError, ParameterException), match=re.escape(words)):
        SimNode(context=ros_context,
                parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def test_a_params_file_with_a_bad_noise_level_is_refused_at_start(ros_context, tmp_path):
    path = tmp_path / 'sim.yaml'
    path.write_text('cylarm_sim:\n  ros__parameters:\n    noise.q_step: [0.0, -0.001, 0.0]\n')
    with pytest.raises(ValueError, match=r'noise\.q_step\[1\] = -0\.001 is out of bounds'):
        SimNode(context=ros_context, cli_args=['--ros-args', '--params-file', str(path)])
