"""Simulator and controller nodes closing the loop through ROS topics (launch-free).

Both nodes and a recorder run in one executor on a private context; the expected trajectories
come from the in-process episode runner, which makes the same plant.step and laws.update calls
without ROS in between.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from conftest import spin_until
from cylarm_controller_node import schema
from cylarm_controller_node.controller_node import ControllerNode
from cylarm_sim_node.sim_node import SimNode
from cylarm_common.interface import RECORDING_QOS
from cylarm_tuner.ros_episode import Recording, recording_metrics
from cylarm_tuner.episode import Scenario, run_episode


class Recorder:
    def __init__(self, context):
        self.node = Node('recorder', context=context)
        self.states, self.commands = [], []
        # Deep queues: the recorder must not fall behind the loop and lose states.
        self.stamps = set()  # distinct state stamps (ns)
        self.node.create_subscription(JointState, '/joint_states', self._on_state,
                                      RECORDING_QOS)
        self.node.create_subscription(Float64MultiArray, '/effort_controller/commands',
                                      lambda m: self.commands.append(time.monotonic()),
                                      RECORDING_QOS)

    def _on_state(self, msg):
        self.states.append(msg)
        self.stamps.add(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    def recording(self) -> Recording:
        if not self.states:
            return Recording(*(np.zeros((0,) + s) for s in ((), (3,), (3,), (3,))))
        rows, last = [], None
        for m in self.states:
            t = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
            if last is not None and t <= last:
                continue  # the start-up handshake re-sends state 0
            last = t
            rows.append((t, m.position, m.velocity, m.effort))
        t, q, qd, u = zip(*rows)
        return Recording(np.array(t), np.array(q), np.array(qd), np.array(u))


def _params(**values):
    return [Parameter(k, value=v) for k, v in values.items()]


@pytest.mark.parametrize('variant, loop_thread', [('smc', False), ('t2fsmc', False),
                                                  ('t2fsmc', True)])
def test_lockstep_loop_equals_in_process_runner(executor, ros_context, variant, loop_thread):
    """loop_thread: both nodes serve the loop from their own threads, as the executables do."""
    duration = 3.0
    rec = Recorder(ros_context)
    ctl = ControllerNode(context=ros_context, loop_thread=loop_thread,
                         parameter_overrides=_params(variant=variant))
    sim = SimNode(context=ros_context, loop_thread=loop_thread, parameter_overrides=_params(
        duration=duration, wait_for_subscribers=2))
    for n in (rec.node, ctl, sim):
        executor.add_node(n)
    assert spin_until(executor, lambda: sim.status().done, timeout=60.0), \
        f'stopped at t = {sim.status().t}'
    K = int(round(duration / 0.01))
    # the recorder may be behind the loop: wait for the last state and its answer
    spin_until(executor, lambda: len(rec.stamps) >= K + 1 and len(rec.commands) >= K + 1,
               timeout=60.0)
    got = rec.recording()
    assert len(got.t) == K + 1
    np.testing.assert_allclose(got.t, np.arange(K + 1) * 0.01, atol=1e-12)
    ref = run_episode(schema.controller_params(schema.defaults(variant)),
                      Scenario(duration=duration))
    np.testing.assert_allclose(got.q[:-1], ref.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.qd[:-1], ref.qd, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.effort[1:], ref.u, rtol=0, atol=1e-9)
    m = recording_metrics(got, variant, scenario=Scenario(duration=duration))
    assert abs(float(m.cost) - float(ref.metrics.cost)) < 1e-9
    assert sim.status().rejected == {'nonfinite': 0, 'wrong_length': 0, 'empty': 0}


def test_a_recorder_a_whole_episode_behind_still_gets_every_state(executor, ros_context):
    """The lock-step loop waits for the controller, not for recorders: a recorder that takes
    nothing until the episode is over must still get every state (docs/design.md §10). With the
    recorder's queue KEEP_LAST depth 1000 it got only the last 1000 of these 1501 states, the
    failure of the main job whenever its recorder fell 1000 states behind the loop."""
    duration = 15.0
    rec = Recorder(ros_context)  # matched, so the simulator counts it, but not spun yet
    ctl = ControllerNode(context=ros_context, loop_thread=True)
    sim = SimNode(context=ros_context, loop_thread=True, parameter_overrides=_params(
        duration=duration, wait_for_subscribers=2))
    executor.add_node(ctl)
    executor.add_node(sim)
    assert spin_until(executor, lambda: sim.status().done, timeout=120.0), \
        f'stopped at t = {sim.status().t}'
    executor.add_node(rec.node)
    K = int(round(duration / 0.01))
    spin_until(executor, lambda: len(rec.stamps) >= K + 1 and len(rec.commands) >= K + 1,
               timeout=60.0)
    got = rec.recording()
    np.testing.assert_array_equal(np.round(got.t / 0.01).astype(int), np.arange(K + 1))
    assert len(rec.commands) >= K + 1


def test_realtime_smoke_commands_arrive_in_most_periods(executor, ros_context):
    rec = Recorder(ros_context)
    ctl = ControllerNode(context=ros_context)
    sim = SimNode(context=ros_context, parameter_overrides=_params(
        mode='realtime', publish_rate=100.0))
    for n in (rec.node, ctl, sim):
        executor.add_node(n)
    spin_until(executor, lambda: len(rec.commands) > 0, timeout=10.0)
    s0, c0 = len(rec.states), len(rec.commands)
    # 200 periods, however long a loaded machine takes for them: this is not a speed test
    assert spin_until(executor, lambda: len(rec.states) - s0 >= 200, timeout=60.0)
    states, commands = len(rec.states) - s0, len(rec.commands) - c0
    assert commands >= 0.5 * states, (commands, states)
    assert np.all(np.isfinite(sim.status().q))
    # The simulator's own account agrees: states were answered before the next step.
    d = {kv.key: kv.value for kv in sim.diagnostic_status().values}
    answered, missed = int(d['periods_answered']), int(d['periods_missed'])
    assert answered >= 0.5 * (answered + missed) and answered > 100, d


def test_watchdogs_both_ways(executor, ros_context):
    """Controller gone: the simulator zeroes the effort. Simulator gone: no commands, and on
    resume the controller goes on in the simulator's time."""
    ctl = ControllerNode(context=ros_context, parameter_overrides=_params(state_timeout=0.2))
    sim = SimNode(context=ros_context, parameter_overrides=_params(
        mode='realtime', publish_rate=100.0, command_timeout=0.1))
    executor.add_node(ctl)
    executor.add_node(sim)
    assert spin_until(executor, lambda: sim.status().watchdog_ok and ctl.commands_sent > 10,
                      timeout=10.0)
    assert np.any(sim.status().applied_effort != 0.0)
    executor.remove_node(ctl)
    assert spin_until(executor, lambda: not sim.status().watchdog_ok, timeout=2.0)
    spin_until(executor, lambda: False, timeout=0.05)
    np.testing.assert_array_equal(sim.status().applied_effort, 0.0)
    executor.add_node(ctl)
    assert spin_until(executor, lambda: sim.status().watchdog_ok, timeout=2.0)
    executor.remove_node(sim)
    assert spin_until(executor, lambda: ctl.timed_out, timeout=2.0)
    sent = ctl.commands_sent
    spin_until(executor, lambda: False, timeout=0.3)
    assert ctl.commands_sent == sent  # nothing to answer, nothing commanded
    executor.add_node(sim)
    assert spin_until(executor, lambda: ctl.commands_sent > sent and not ctl.timed_out,
                      timeout=2.0)
    # The simulator's time paused with it (its next stamp is one period on): no wind-up, so
    # no restart, and the reference kept its time.
    assert ctl.restarts == 0
    assert ctl.reference_origin == 0.0


def test_private_domain_keeps_discovery_on_this_machine(monkeypatch):
    import os

    from cylarm_tuner.ros_processes import private_domain
    monkeypatch.delenv('ROS_AUTOMATIC_DISCOVERY_RANGE', raising=False)
    with private_domain(17) as d:
        assert d == 17 and os.environ['ROS_DOMAIN_ID'] == '17'
        assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in os.environ
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')  # the user's choice stays
    with private_domain(17):
        assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'


def test_private_domain_gives_fast_dds_the_discovery_profile_unless_one_is_set(monkeypatch):
    """Fast DDS announces a new participant 5 times in 0.5 s, then every 3 s: the closed loop's
    processes announce for 3 s (config/fastdds_discovery.xml), so the nodes, which come up after
    the recorder, find it at once. A user's own profile file or middleware is left alone, and
    every variable is as it was afterwards."""
    import os
    import xml.etree.ElementTree as ET

    from cylarm_tuner import ros_processes as rp
    from cylarm_tuner.ros_processes import PROFILE_VARIABLES, private_domain
    for name in (*PROFILE_VARIABLES, 'RMW_IMPLEMENTATION'):
        monkeypatch.delenv(name, raising=False)
    with private_domain(17):
        paths = {os.environ[name] for name in PROFILE_VARIABLES}   # Fast DDS 2.x and 3.x
        assert len(paths) == 1
        ns = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
        ann = ET.parse(paths.pop()).getroot().find('.//p:initialAnnouncements', ns)
        count = int(ann.find('p:count', ns).text)
        period = ann.find('p:period', ns)
        span = count * (int(period.find('p:sec', ns).text)
                        + 1e-9 * int(period.find('p:nanosec', ns).text))
        assert count >= 5 and span >= 3.0   # covers nodes that start within the 3 s period
    assert not any(name in os.environ for name in PROFILE_VARIABLES)
    for name, value in ((PROFILE_VARIABLES[0], '/mine.xml'), (PROFILE_VARIABLES[1], '/mine.xml'),
                        ('RMW_IMPLEMENTATION', 'rmw_cyclonedds_cpp')):
        monkeypatch.setenv(name, value)
        before = {v: os.environ.get(v) for v in PROFILE_VARIABLES}
        with private_domain(17):
            assert {v: os.environ.get(v) for v in PROFILE_VARIABLES} == before
        assert {v: os.environ.get(v) for v in PROFILE_VARIABLES} == before
        monkeypatch.delenv(name)
    monkeypatch.setenv(PROFILE_VARIABLES[0], '')   # set but empty: counts as unset, comes back
    with private_domain(17):
        assert os.environ[PROFILE_VARIABLES[0]].endswith('fastdds_discovery.xml')
    assert os.environ[PROFILE_VARIABLES[0]] == ''
    monkeypatch.setattr(rp, 'share_file', lambda *parts: '/no/such/profile.xml')
    with private_domain(17):   # not installed: no variable naming a missing file
        assert not any(os.environ.get(name) for name in PROFILE_VARIABLES)


@pytest.mark.parametrize('argv, needle', [
    (['--duration', 'abc'], "invalid float value: 'abc'"),
    (['--duration', 'nan'], '--duration nan: must be a positive number of seconds'),
    (['--timeout', '-3'], '--timeout -3.0: must be a positive number of seconds'),
    (['--variants', 'pid'], "invalid choice: 'pid'"),
    (['--mode', 'fast'], "invalid choice: 'fast'"),
    (['--bag-dir', '/proc/no/such'], '--bag-dir /proc/no/such: '),
])
def test_bad_options_are_one_line_and_status_2(argv, needle, capsys):
    from cylarm_tuner import closed_loop
    with pytest.raises(SystemExit) as stop:
        closed_loop.main(argv)
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.startswith('closed_loop: error: ') and needle in err, err
    assert err.count('\n') == 1, err


def test_engine_mujoco_without_the_package_is_refused_before_any_node_starts(
        monkeypatch, capsys, tmp_path):
    """The simulator would refuse it too, but only in its log: the main job says it itself."""
    import importlib.util

    from cylarm_tuner import closed_loop
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, 'find_spec',
                        lambda name, *a: None if name == 'mujoco' else real(name, *a))
    with pytest.raises(SystemExit) as exc:
        closed_loop.main(['--engine', 'mujoco', '--bag-dir', str(tmp_path / 'b')])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('closed_loop: error: --engine mujoco: '), err
    assert 'pip install mujoco' in err and not (tmp_path / 'b').exists()
