"""Tests for cylarm_sim_node.sim_node: the simulator node, launch-free.

Every test runs the sim and a probe node in the fixtures' executor on a private context and
domain. Physics is checked against direct plant.step calls (the node must add none of its own).
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip('rclpy')

from conftest import spin_future, spin_until  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from rosgraph_msgs.msg import Clock as ClockMsg  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from cylarm_common import ros_params
from cylarm_sim_node import plant  # noqa: E402
from cylarm_common.dynamics import NOMINAL_MASSES, GRAVITY  # noqa: E402
from cylarm_common.interface import QOS  # noqa: E402
from cylarm_sim_node.sim_node import SimNode  # noqa: E402
from cylarm_sim_node.sim_schema import BY_NAME, PARAMS  # noqa: E402

DT = 0.01
DT_NS = 10_000_000
M3G = NOMINAL_MASSES[2] * GRAVITY  # the effort that holds joint 3 against gravity (N)


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Probe(Node):
    """Records what the sim publishes; publishes commands, optionally answering each state."""

    def __init__(self, context, policy=None):
        super().__init__('probe', context=context)
        self.states: list[JointState] = []
        self.clocks: list[int] = []
        self.diagnostics: list[DiagnosticStatus] = []
        self.sent: dict[int, np.ndarray] = {}  # stamp (ns) -> last command sent for it
        self.policy = policy
        self.pub = self.create_publisher(Float64MultiArray, '/effort_controller/commands', QOS)
        self.create_subscription(JointState, '/joint_states', self._on_state, QOS)
        self.create_subscription(ClockMsg, '/clock', self._on_clock, QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, QOS)

    def _on_state(self, msg):
        self.states.append(msg)
        if self.policy is not None:
            ns = stamp_ns(msg)
            cmd = np.asarray(self.policy(round(ns / DT_NS), np.array(msg.position),
                                         np.array(msg.velocity)), dtype=float)
            self.sent[ns] = cmd
            self.send(cmd)

    def _on_clock(self, msg):
        self.clocks.append(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    def _on_diag(self, msg):
        self.diagnostics.extend(s for s in msg.status if s.name == 'cylarm_sim')

    def send(self, data):
        msg = Float64MultiArray()
        msg.data = [float(x) for x in data]
        self.pub.publish(msg)


def make(executor, ros_context, params=(), policy=None):
    sim = SimNode(context=ros_context,
                  parameter_overrides=[Parameter(k, value=v) for k, v in dict(params).items()])
    probe = Probe(ros_context, policy)
    executor.add_node(sim)
    executor.add_node(probe)
    return sim, probe


def connect(executor, sim, probe):
    """Wait until both directions are matched and the probe has the current state."""
    assert spin_until(executor, lambda: probe.pub.get_subscription_count() > 0
                      and probe.states, timeout=10.0), 'no discovery'


def pd_policy(k, q, qd):
    """PD towards a moving target with gravity compensation; saturates for k in [10, 20)."""
    target = np.array([0.5 * math.sin(0.05 * k), 0.2, 0.1])
    tau = 20.0 * (target - q) - 4.0 * qd + np.array([0.0, 0.0, -M3G])
    if 10 <= k < 20:
        tau[0] = 50.0  # beyond the 10 N m limit: must saturate in the plant
    return tau


# ------------------------------------------------------------------ lock-step
def test_lockstep_matches_plant_step(executor, ros_context):
    n = 150
    joints = ['base_yaw', 'radial', 'vertical']
    sim, probe = make(executor, ros_context,
                      {'duration': n * DT, 'joints': joints}, policy=pd_policy)
    assert spin_until(executor, lambda: sim.status().done, timeout=20.0), sim.status().step_count
    # the probe may not have taken the final state yet: wait for it, not for a time window
    assert spin_until(executor, lambda: probe.states and stamp_ns(probe.states[-1]) == n * DT_NS
                      and n * DT_NS in probe.clocks, timeout=20.0)
    assert sim.status().step_count == n and math.isclose(sim.status().t, n * DT)
    assert sim.status().ignored_commands >= 1  # the start-up handshake consumed the first answer

    # Replay: n plant.step calls with the commands the probe sent for states 0..n-1.
    cfg = plant.PlantConfig()
    state = plant.PlantState.initial()
    expected = {0: (state.q, state.qd, np.zeros(3))}
    for k in range(n):
        state, applied = plant.step(state, probe.sent[k * DT_NS], DT, cfg)
        expected[k + 1] = (state.q, state.qd, applied)
    np.testing.assert_allclose(sim.status().q, state.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sim.status().qd, state.qd, rtol=0, atol=1e-12)
    assert np.any(np.abs(state.q) > 0.05)  # it moved

    seen = set()
    for msg in probe.states:
        ns = stamp_ns(msg)
        assert ns % DT_NS == 0  # stamps are k * dt exactly
        k = ns // DT_NS
        seen.add(k)
        q, qd, applied = expected[k]
        assert list(msg.name) == joints
        assert msg.header.frame_id == ''
        np.testing.assert_allclose(msg.position, q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(msg.velocity, qd, rtol=0, atol=1e-12)
        np.testing.assert_allclose(msg.effort, applied, rtol=0, atol=1e-12)
    assert seen == set(range(n + 1))
    # The effort field is the saturated effort of the period ending at that state.
    assert expected[15][2][0] == 10.0
    # /clock carries the state stamps, ending at the final time.
    assert set(probe.clocks) == {k * DT_NS for k in range(n + 1)}
    assert max(probe.clocks) == n * DT_NS


def test_lockstep_without_sync_window_steps_on_first_command(executor, ros_context):
    sim, probe = make(executor, ros_context, {'lockstep_sync_window': 0.0})
    connect(executor, sim, probe)
    assert sim.status().step_count == 0
    probe.send([0.0, 0.0, -M3G])
    assert spin_until(executor, lambda: sim.status().step_count == 1)
    assert spin_until(executor, lambda: stamp_ns(probe.states[-1]) == DT_NS)
    assert sim.status().ignored_commands == 0


def test_lockstep_republishes_until_first_command(executor, ros_context):
    sim, probe = make(executor, ros_context, {'lockstep_republish_period': 0.05})
    connect(executor, sim, probe)
    assert spin_until(executor, lambda: len(probe.states) >= 3, timeout=10.0)  # one a period
    assert all(stamp_ns(m) == 0 and list(m.effort) == [0.0] * 3 for m in probe.states)
    assert sim.status().step_count == 0


def test_bad_commands_rejected_whole(executor, ros_context):
    sim, probe = make(executor, ros_context, {'lockstep_sync_window': 0.0,
                                              'lockstep_republish_period': 0.1})
    connect(executor, sim, probe)
    good = [1.0, 2.0, -3.0]
    probe.send(good)
    assert spin_until(executor, lambda: sim.status().step_count == 1)
    q1 = sim.status().q

    bad = [[0.0, math.nan, 0.0], [math.inf, 0.0, 0.0], [0.0, 0.0, -math.inf], [1.0, 2.0], [],
           [1.0, 2.0, 3.0, 4.0]]
    for i, data in enumerate(bad):
        probe.send(data)
        assert spin_until(executor, lambda: sum(sim.status().rejected.values()) == i + 1), data
        if i == 0:
            assert 'data[1] is nan' in sim.status().last_rejection
        if i == 3:
            assert '2 entries, expected 3' in sim.status().last_rejection
            assert 'joint1, joint2, joint3' in sim.status().last_rejection
    assert sim.status().rejected == {'nonfinite': 3, 'wrong_length': 2, 'empty': 1}
    assert sim.status().step_count == 1  # nothing stepped
    np.testing.assert_array_equal(sim.status().q, q1)
    np.testing.assert_array_equal(sim.status().last_command, good)  # the last good command stays
    assert np.all(np.isfinite(sim.status().q)) and np.all(np.isfinite(sim.status().qd))

    # The stalled loop re-publishes the current state so a controller can answer again.
    before = len(probe.states)
    assert spin_until(executor, lambda: len(probe.states) > before, timeout=2.0)
    assert stamp_ns(probe.states[-1]) == DT_NS

    # Huge finite values are accepted and saturate in the plant.
    probe.send([1e9, -1e9, 1e9])
    assert spin_until(executor, lambda: sim.status().step_count == 2)
    assert spin_until(executor, lambda: stamp_ns(probe.states[-1]) == 2 * DT_NS)
    assert list(probe.states[-1].effort) == [10.0, -10.0, 10.0]
    np.testing.assert_array_equal(sim.status().applied_effort, [10.0, -10.0, 10.0])
    assert all(np.all(np.isfinite(m.position)) and np.all(np.isfinite(m.velocity))
               for m in probe.states)
    assert sim.status().rejected == {'nonfinite': 3, 'wrong_length': 2, 'empty': 1}


def test_duration_stops_stepping(executor, ros_context):
    t0 = time.monotonic()
    sim, probe = make(executor, ros_context, {'duration': 0.05, 'lockstep_sync_window': 0.0},
                      policy=lambda k, q, qd: [0.0, 0.0, 0.0])
    assert spin_until(executor, lambda: sim.status().done, timeout=10.0)
    elapsed = time.monotonic() - t0
    assert spin_until(executor, lambda: any(stamp_ns(m) == 5 * DT_NS for m in probe.states))
    spin_until(executor, lambda: False, timeout=0.2)  # nothing steps after the end
    assert sim.status().step_count == 5
    assert max(stamp_ns(m) for m in probe.states) == 5 * DT_NS
    assert sim.status().ignored_commands >= 1  # the answer to the final state does not step
    # 5 answered round trips after the last publish of state 0, within the test's own clock
    assert 0 < sim.status().episode_wall_time < elapsed


def test_episode_wall_time_is_nan_until_the_episode_ends(executor, ros_context):
    sim, probe = make(executor, ros_context, {'duration': 100.0, 'lockstep_sync_window': 0.0},
                      policy=lambda k, q, qd: [0.0, 0.0, 0.0])
    assert spin_until(executor, lambda: sim.status().step_count >= 3, timeout=10.0)
    assert math.isnan(sim.status().episode_wall_time)
    values = {kv.key: kv.value for kv in sim.diagnostic_status().values}
    assert values['episode_wall_time'] == 'nan'


# ------------------------------------------------------------------ realtime
def test_realtime_smoke(executor, ros_context):
    sim, probe = make(executor, ros_context, {'mode': 'realtime', 'publish_rate': 100.0,
                                              'command_timeout': 0.1})
    cmd = [0.5, 20.0, -M3G]  # joint 2 beyond the limit: saturates to 10
    applied = [0.5, 10.0, -M3G]
    sending = [True]
    probe.create_timer(0.02, lambda: sending[0] and probe.send(cmd))
    assert not sim.status().watchdog_ok  # no command yet
    assert sim.diagnostic_status().level == DiagnosticStatus.WARN
    connect(executor, sim, probe)
    assert spin_until(executor, lambda: list(probe.states[-1].effort) == applied, timeout=5.0)
    assert sim.status().watchdog_ok

    # One window of 1 s without a command timeout. This process runs the probe's 20 ms timer and
    # the simulator's ticker both: stalled for more than command_timeout (two cores under
    # load), it lets the watchdog zero the effort, rightly. Such a window is taken again. Each
    # starts at a state that applies the command again: a timeout counted just before the
    # window would otherwise leave its zero-effort states in it uncounted.
    for _ in range(5):
        timeouts = sim.status().command_timeouts
        n = len(probe.states)
        assert spin_until(executor, lambda: len(probe.states) > n
                          and list(probe.states[-1].effort) == applied, timeout=5.0)
        start = len(probe.states)
        spin_until(executor, lambda: False, timeout=1.0)
        window = probe.states[start:]
        if sim.status().command_timeouts == timeouts:
            break
    else:
        pytest.fail('a command timeout in each of 5 windows of 1 s')
    assert 40 <= len(window) <= 130, len(window)
    stamps = [stamp_ns(m) for m in window]
    assert all(b - a == DT_NS for a, b in zip(stamps, stamps[1:]))  # step 1/publish_rate
    assert all(list(m.effort) == applied for m in window)
    assert set(stamps[:-2]) <= set(probe.clocks)  # /clock with every state

    # A bad command does not replace the held one.
    probe.send([math.nan, 0.0, 0.0])
    assert spin_until(executor, lambda: sim.status().rejected['nonfinite'] == 1)
    spin_until(executor, lambda: False, timeout=0.1)
    assert list(probe.states[-1].effort) == applied

    # Commands stop: after command_timeout the effort is zero, counted once.
    sending[0] = False
    assert spin_until(executor, lambda: list(probe.states[-1].effort) == [0.0] * 3, timeout=2.0)
    spin_until(executor, lambda: False, timeout=0.3)
    assert list(probe.states[-1].effort) == [0.0] * 3
    assert sim.status().command_timeouts == timeouts + 1 and not sim.status().watchdog_ok

    # Commands start again: applied again.
    sending[0] = True
    assert spin_until(executor, lambda: list(probe.states[-1].effort) == applied, timeout=2.0)
    assert sim.status().watchdog_ok and sim.status().command_timeouts == timeouts + 1
    assert np.all(np.isfinite(sim.status().q))


def test_realtime_episode_waits_for_its_listeners(executor, ros_context):
    """Real time with wait_for_subscribers: no step until /joint_states has that many
    subscribers, so a listener that comes late still gets the episode from state 0 (the main
    job's recorder missed the first 1.3 s of real-time episodes on a loaded machine)."""
    sim = SimNode(context=ros_context, parameter_overrides=[
        Parameter('mode', value='realtime'), Parameter('publish_rate', value=100.0),
        Parameter('wait_for_subscribers', value=1)])
    executor.add_node(sim)
    spin_until(executor, lambda: False, timeout=0.3)  # nothing listens: nothing may step
    assert sim.status().step_count == 0
    probe = Probe(ros_context)
    executor.add_node(probe)
    assert spin_until(executor, lambda: sim.status().step_count > 10, timeout=10.0)
    assert spin_until(executor, lambda: len(probe.states) > 5)
    assert stamp_ns(probe.states[0]) == 0
    stamps = [stamp_ns(m) for m in probe.states]
    firsts = [b for a, b in zip(stamps, stamps[1:]) if b != a]
    assert firsts[:3] == [DT_NS, 2 * DT_NS, 3 * DT_NS]  # from state 0 on, none skipped


def test_realtime_steps_held_up_are_counted_as_skipped(executor, ros_context):
    """The executable's loop thread steps on a ticker: while the node is held up (its lock held
    here for 15 periods) deadlines pass without a step, and /diagnostics says how many."""
    sim = SimNode(context=ros_context, loop_thread=True, parameter_overrides=[
        Parameter('mode', value='realtime'), Parameter('publish_rate', value=100.0)])
    executor.add_node(sim)  # destroyed by the fixture, which closes the loop thread

    def skipped():
        return int({kv.key: kv.value for kv in sim.diagnostic_status().values}['steps_skipped'])
    assert spin_until(executor, lambda: sim.status().step_count > 5, timeout=5.0)
    before = skipped()
    with sim.lock:
        time.sleep(0.15)
    # 15 deadlines passed under the lock: one step for the newest, about 14 skipped (a loaded
    # machine may add a few of its own, never take any away). The step that waited for the lock
    # had found its deadline on time; the skips are counted at the deadline after it, so this
    # waits for the count itself, not for a step (a step taken right after the lock was released
    # can be that waiting one, with nothing counted yet).
    spin_until(executor, lambda: skipped() - before >= 12, timeout=2.0)
    assert skipped() - before >= 12, skipped() - before


# ------------------------------------------------------------------ parameters
def _set(executor, client, name, value):
    fut = client.set_parameters([Parameter(name, value=value)])
    return spin_future(executor, fut).results[0]


def test_parameters_through_the_parameter_services(executor, ros_context):
    sim, probe = make(executor, ros_context)
    client = AsyncParameterClient(probe, 'cylarm_sim')
    assert client.wait_for_services(timeout_sec=10.0)

    # Integer (array) values for doubles, as `ros2 param set` sends `[1, 2, 3]` and `1`.
    r = _set(executor, client, 'plant.m', [1, 2, 3])
    assert r.successful, r.reason
    assert sim.get_parameter('plant.m').type_ == Parameter.Type.DOUBLE_ARRAY
    np.testing.assert_array_equal(sim.config.params.m, [1.0, 2.0, 3.0])
    r = _set(executor, client, 'command_timeout', 1)
    assert r.successful, r.reason
    assert sim.get_parameter('command_timeout').value == 1.0

    rejected = {
        'plant.m_scale': ([2.0, 1.0, 1.0], 'plant.m_scale[0]'),
        'plant.J': ([1.0, 1.0], 'plant.J: expected 3 values'),
        'limits.effort': ([math.nan, 1.0, 1.0], 'limits.effort[0] = nan is not finite'),
        'limits.q_min': ([-1e9, 0.6, -0.1], 'broken constraint limits.q_min < limits.q_max'),
        'plant.m': ([0.0, 1.0, 1.0], 'plant.m[0]'),
        'command_timeout': (-1.0, 'command_timeout'),
        'substeps': (0, 'substeps'),
        'mode': ('realtime', 'mode'),
        'dt': (0.02, 'dt'),
        'joints': (['a', 'b', 'c'], 'joints'),
    }
    for name, (value, text) in rejected.items():
        before = sim.get_parameter(name).value
        r = _set(executor, client, name, value)
        assert not r.successful, name
        assert text in r.reason, (name, r.reason)
        assert sim.get_parameter(name).value == before or \
            list(sim.get_parameter(name).value) == list(before)
    for name in ('mode', 'dt', 'joints', 'publish_rate'):
        assert 'read-only' in _set(executor, client, name,
                                   sim.get_parameter(name).value).reason

    # Descriptors as `ros2 param describe` shows them.
    fut = client.describe_parameters(['dt', 'mode', 'plant.m_scale', 'substeps'])
    d = {x.name: x for x in spin_future(executor, fut).descriptors}
    assert d['dt'].read_only and d['mode'].read_only and not d['plant.m_scale'].read_only
    assert d['dt'].floating_point_range[0].from_value == pytest.approx(1e-6)
    assert d['substeps'].integer_range[0].from_value == 1
    assert '[0.5, 1.5] each' in d['plant.m_scale'].additional_constraints
    assert all(ros_params.descriptor(p).description for p in PARAMS)


def test_integer_overrides_and_invalid_overrides(ros_context):
    sim = SimNode(context=ros_context, cli_args=['--ros-args', '-p', 'plant.m:=[1, 2, 3]',
                                                 '-p', 'duration:=5'])
    try:
        assert list(sim.get_parameter('plant.m').value) == [1.0, 2.0, 3.0]
        assert sim.get_parameter('plant.m').type_ == Parameter.Type.DOUBLE_ARRAY
        assert sim.get_parameter('duration').value == 5.0
    finally:
        sim.destroy_node()
    for name, value in (('mode', 'fast'), ('limits.q_max', [1e9, -0.2, 0.5]),
                        ('plant.J_scale', [1.0, 1.0, 0.1])):
        with pytest.raises(ValueError, match=name.replace('.', r'\.')):
            SimNode(context=ros_context, parameter_overrides=[Parameter(name, value=value)])


def test_defaults_mirror_the_plant_defaults(ros_context):
    sim = SimNode(context=ros_context)
    try:
        cfg, ref = sim.config, plant.PlantConfig()
        np.testing.assert_array_equal(cfg.params.m, ref.params.m)
        np.testing.assert_array_equal(cfg.params.J, ref.params.J)
        np.testing.assert_array_equal(cfg.effort_limit, ref.effort_limit)
        np.testing.assert_array_equal(cfg.q_min, ref.q_min)  # -1e9 means no stop: -inf
        np.testing.assert_array_equal(cfg.q_max, ref.q_max)
        assert cfg.substeps == ref.substeps and cfg.disturbance_free
        assert {p.name for p in PARAMS} <= set(sim._parameters)
        assert BY_NAME['mode'].read_only and BY_NAME['joints'].read_only
    finally:
        sim.destroy_node()


def test_m_scale_change_takes_effect_next_step(executor, ros_context):
    sim, probe = make(executor, ros_context, {'lockstep_sync_window': 0.0})
    connect(executor, sim, probe)
    cmd = [0.3, 0.5, -2.0]
    probe.send(cmd)
    assert spin_until(executor, lambda: sim.status().step_count == 1)
    scale = [1.04, 0.96, 1.04]
    assert sim.set_parameters([Parameter('plant.m_scale', value=scale)])[0].successful
    probe.send(cmd)
    assert spin_until(executor, lambda: sim.status().step_count == 2)

    cfg = plant.PlantConfig()
    s1, _ = plant.step(plant.PlantState.initial(), cmd, DT, cfg)
    s2, _ = plant.step(s1, cmd, DT, cfg.with_uncertainty(scale, 1.0))
    s2_nominal, _ = plant.step(s1, cmd, DT, cfg)
    np.testing.assert_allclose(sim.status().q, s2.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sim.status().qd, s2.qd, rtol=0, atol=1e-12)
    assert np.abs(s2.qd - s2_nominal.qd).max() > 1e-4  # the scale made a difference


def test_live_plant_change_republishes_the_latched_robot_description(executor, ros_context):
    """A subscriber that joins after `ros2 param set plant.m` gets the URDF of the new masses."""
    import xml.etree.ElementTree as ET
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    sim, probe = make(executor, ros_context)
    m = [2.5, 1.25, 0.75]
    assert sim.set_parameters([Parameter('plant.m', value=m)])[0].successful
    got = []
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.create_subscription(String, '/robot_description', got.append, latched)
    assert spin_until(executor, lambda: got, timeout=10.0)
    masses = [float(link.find('inertial/mass').get('value'))
              for link in ET.fromstring(got[-1].data).iter('link')
              if link.find('inertial/mass') is not None]
    assert sorted(masses) == sorted(m)


def test_reset_service(executor, ros_context):
    sim, probe = make(executor, ros_context, {'lockstep_sync_window': 0.0,
                                              'limits.q_max': [1e9, 0.5, 0.01]})
    connect(executor, sim, probe)
    for i in range(30):  # joint 3 falls onto its stop at 0.01 m
        probe.send([0.2, 0.1, 0.0])
        assert spin_until(executor, lambda: sim.status().step_count == i + 1)
    probe.send([0.0, math.nan, 0.0])
    assert spin_until(executor, lambda: sim.status().rejected['nonfinite'] == 1)
    assert sim.status().endstop_hits.tolist() == [0, 0, 1] and sim.status().t > 0

    q0, qd0 = [0.1, 0.2, -0.05], [0.5, 0.0, 0.0]
    assert sim.set_parameters([Parameter('initial.q', value=q0),
                               Parameter('initial.qd', value=qd0)])[0].successful
    client = probe.create_client(Trigger, '/cylarm_sim/reset')
    assert client.wait_for_service(timeout_sec=10.0)
    res = spin_future(executor, client.call_async(Trigger.Request()))
    assert res.success, res.message
    assert sim.status().step_count == 0 and sim.status().t == 0.0 and not sim.status().done
    np.testing.assert_array_equal(sim.status().q, q0)
    np.testing.assert_array_equal(sim.status().qd, qd0)
    assert sim.status().endstop_hits.tolist() == [0, 0, 0]  # cleared
    assert sim.status().rejected['nonfinite'] == 1  # kept
    assert spin_until(executor, lambda: stamp_ns(probe.states[-1]) == 0)
    last = probe.states[-1]
    assert list(last.position) == q0 and list(last.effort) == [0.0] * 3
    # Stepping resumes from the reset state.
    probe.send([0.0, 0.0, 0.0])
    assert spin_until(executor, lambda: sim.status().step_count == 1)
    s1, _ = plant.step(plant.PlantState.initial(q0, qd0), [0.0] * 3, DT, sim.config)
    np.testing.assert_allclose(sim.status().q, s1.q, rtol=0, atol=1e-12)


# ------------------------------------------------------------------ diagnostics
def test_diagnostics(executor, ros_context):
    sim, probe = make(executor, ros_context, {'lockstep_sync_window': 0.0,
                                              'diagnostic_period': 0.2})
    connect(executor, sim, probe)
    for data in ([math.nan, 0.0, 0.0], [1.0], []):
        probe.send(data)
    assert spin_until(executor, lambda: sum(sim.status().rejected.values()) == 3)

    def find(pred):
        return next((s for s in probe.diagnostics if pred(s)), None)

    warn = lambda s: s.level == DiagnosticStatus.WARN  # noqa: E731
    assert spin_until(executor, lambda: find(warn), timeout=5.0)
    status = find(warn)
    values = {kv.key: kv.value for kv in status.values}
    required = {'mode', 'sim_time', 'rejected_nonfinite', 'rejected_wrong_length',
                'rejected_empty', 'watchdog', 'command_timeouts', 'endstop_hits.joint1',
                'endstop_hits.joint2', 'endstop_hits.joint3', 'real_time_factor'}
    assert required <= set(values)
    assert values['mode'] == 'lockstep' and values['watchdog'] == 'ok'
    assert (values['rejected_nonfinite'], values['rejected_wrong_length'],
            values['rejected_empty']) == ('1', '1', '1')
    assert 'rejected' in status.message
    # No new rejection in the next period: back to OK, counters kept.
    n = len(probe.diagnostics)
    assert spin_until(executor, lambda: len(probe.diagnostics) > n + 1, timeout=5.0)
    last = probe.diagnostics[-1]
    assert last.level == DiagnosticStatus.OK
    assert {kv.key: kv.value for kv in last.values}['rejected_nonfinite'] == '1'


# ------------------------------------------------------------------ process
def test_main_exits_cleanly_on_sigint(ros_domain):
    env = dict(os.environ, PYTHONUNBUFFERED='1')   # the installed package, as ros2 run starts it
    proc = subprocess.Popen([sys.executable, '-m', 'cylarm_sim_node.sim_node'], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 30.0
        lines = []
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if 'lockstep mode' in line:
                break
        assert any('lockstep mode' in x for x in lines), ''.join(lines)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, ''.join(lines) + out
    assert 'Traceback' not in out


# ------------------------------------------------------------------ engine:=mujoco
def test_lockstep_on_mujoco_matches_its_engine_step(executor, ros_context):
    """The same interface on MuJoCo: stamps, names, efforts, /clock; each state is the MuJoCo
    engine's step with the command the probe sent (the node adds nothing of its own)."""
    pytest.importorskip('mujoco')
    n = 60
    joints = ['base_yaw', 'radial', 'vertical']
    sim, probe = make(executor, ros_context, {'duration': n * DT, 'joints': joints,
                                              'engine': 'mujoco'}, policy=pd_policy)
    assert spin_until(executor, lambda: sim.status().done, timeout=20.0), sim.status().step_count
    spin_until(executor, lambda: False, timeout=0.1)
    from cylarm_sim_node import sim_settings
    values = dict(sim.params.values)
    plant_ = sim_settings.settings(values).plant  # a model of its own, built from the same values
    state = plant_.initial([0.0] * 3, [0.0] * 3)
    expected = {0: (state.q, np.zeros(3))}
    for k in range(n):
        state, applied = plant_.step(state, probe.sent[k * DT_NS], DT)
        expected[k + 1] = (state.q, applied)
    for msg in probe.states:
        k = stamp_ns(msg) // DT_NS
        assert list(msg.name) == joints
        np.testing.assert_allclose(msg.position, expected[k][0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(msg.effort, expected[k][1], rtol=0, atol=1e-12)
    assert {stamp_ns(m) // DT_NS for m in probe.states} == set(range(n + 1))
    assert expected[15][1][0] == 10.0  # saturated
    assert set(probe.clocks) == {k * DT_NS for k in range(n + 1)}
    values = {kv.key: kv.value for kv in sim.diagnostic_status().values}
    assert values['engine'] == 'mujoco' and values['done'] == 'true'


def test_mjcf_service_and_live_rebuild_on_mujoco(executor, ros_context):
    """~/mjcf gives the model in force; a live plant change rebuilds it (the next step runs the
    new plant, and the service says so)."""
    pytest.importorskip('mujoco')
    import xml.etree.ElementTree as ET
    from cylarm_sim_node import mjcf, sim_settings
    sim, probe = make(executor, ros_context, {'lockstep_sync_window': 0.0, 'engine': 'mujoco'})
    client = probe.create_client(Trigger, '/cylarm_sim/mjcf')
    assert client.wait_for_service(timeout_sec=10.0)

    def masses():
        res = spin_future(executor, client.call_async(Trigger.Request()))
        assert res.success
        root = ET.fromstring(res.message)
        return [float(i.get('mass')) for i in root.iter('inertial')]
    assert masses() == list(NOMINAL_MASSES)
    connect(executor, sim, probe)
    probe.send([0.3, 0.5, -2.0])
    assert spin_until(executor, lambda: sim.status().step_count == 1)
    state1, old_plant = sim._state, sim.settings.plant  # immutable: safe to keep
    scale = [1.0, 1.5, 1.2]
    assert sim.set_parameters([Parameter('plant.m_scale', value=scale)])[0].successful
    assert masses() == pytest.approx([0.46, 0.48, 0.384], rel=1e-15)
    probe.send([0.3, 0.5, -2.0])
    assert spin_until(executor, lambda: sim.status().step_count == 2)
    fresh = sim_settings.settings(dict(sim.params.values)).plant
    expected, _ = fresh.step(state1, [0.3, 0.5, -2.0], DT)
    old, _ = old_plant.step(state1, [0.3, 0.5, -2.0], DT)
    np.testing.assert_allclose(sim.status().qd, expected.qd, rtol=0, atol=1e-12)
    assert np.abs(sim.status().qd - old.qd).max() > 1e-3  # not the old plant
    # native: the service gives the model engine:=mujoco would run
    native = SimNode('cylarm_sim_native', context=ros_context)
    try:
        assert native.settings.engine == 'native'
        from cylarm_sim_node import engines
        assert engines.mjcf_of(native.settings.plant, native.params.values) == mjcf.mjcf_text()
    finally:
        native.destroy_node()


def test_live_plant_change_with_a_model_file_is_refused(executor, ros_context, tmp_path):
    pytest.importorskip('mujoco')
    from cylarm_sim_node import mjcf
    path = tmp_path / 'arm.xml'
    path.write_text(mjcf.mjcf_text())
    sim, probe = make(executor, ros_context, {'engine': 'mujoco', 'mujoco.model': str(path)})
    client = AsyncParameterClient(probe, 'cylarm_sim')
    assert client.wait_for_services(timeout_sec=10.0)
    r = _set(executor, client, 'plant.m', [1.0, 1.0, 1.0])
    assert not r.successful and f'the simulated arm is the model file {path}' in r.reason, r.reason
    assert list(sim.get_parameter('plant.m').value) == list(NOMINAL_MASSES)
    assert _set(executor, client, 'limits.effort', [5.0, 5.0, 5.0]).successful


@pytest.mark.parametrize('params, words', [
    ({'mujoco.model': '/nonexistent/arm.xml'}, "mujoco.model: no such file '/nonexistent/arm.xml'"),
    ({'joints': ['a', 'b', 'c']}, "no joint named 'a'"),
])
def test_bad_mujoco_models_are_refused_at_start(ros_context, tmp_path, params, words):
    pytest.importorskip('mujoco')
    from cylarm_sim_node import mjcf
    if 'joints' in params:  # a model of the default joints, for a simulator of other names
        path = tmp_path / 'arm.xml'
        path.write_text(mjcf.mjcf_text())
        params = dict(params, **{'mujoco.model': str(path)})
    with pytest.raises(ValueError, match=words):
        SimNode(context=ros_context, parameter_overrides=[
            Parameter(k, value=v) for k, v in dict(params, engine='mujoco').items()])


def test_mujoco_faults_leave_the_faithful_range_as_native_ones_do(executor, ros_context):
    """In-bounds extremes on MuJoCo: refused as outside the faithful range, held, nothing
    non-finite published, recovered by ~/reset after the plant is made followable."""
    pytest.importorskip('mujoco')
    sim, probe = make(executor, ros_context, {
        'engine': 'mujoco', 'lockstep_sync_window': 0.0, 'limits.effort': [1e6] * 3,
        'plant.J': [2e-9] * 3, 'plant.m': [2e-6] * 3})
    connect(executor, sim, probe)
    for i in range(50):
        k = sim.status().step_count
        probe.send([1e6, 1e6, -1e6])
        spin_until(executor, lambda: sim.status().step_count > k or sim.status().fault)
        if sim.status().fault:
            break
    s = sim.status()
    assert 'would leave the faithful range' in s.fault
    assert sim.diagnostic_status().level == DiagnosticStatus.ERROR
    assert all(np.all(np.isfinite(m.position)) and np.all(np.isfinite(m.velocity))
               for m in probe.states)
    assert sim.set_parameters([Parameter('plant.J', value=list(BY_NAME['plant.J'].default)),
                               Parameter('plant.m', value=list(NOMINAL_MASSES))])[0].successful
    client = probe.create_client(Trigger, '/cylarm_sim/reset')
    assert client.wait_for_service(timeout_sec=10.0)
    assert spin_future(executor, client.call_async(Trigger.Request())).success
    probe.send([0.0, 0.0, 0.0])
    assert spin_until(executor, lambda: sim.status().step_count == 1 and not sim.status().fault)


def test_engine_mujoco_without_mujoco_is_refused_with_the_install_command(ros_domain):
    """Without the package, the executable exits 2 with one line saying how to install it
    (the import is made to fail as it does where mujoco is not installed)."""
    env = dict(os.environ)
    code = ("import sys; sys.modules['mujoco'] = None; "
            "from cylarm_sim_node.sim_node import main; "
            "raise SystemExit(main(['sim_node', '--ros-args', '-p', 'engine:=mujoco']))")
    proc = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = [x for x in proc.stderr.splitlines() if x.strip()]
    assert lines == ['cylarm_sim: engine mujoco needs the mujoco package: pip install mujoco'], \
        proc.stderr
    assert 'Traceback' not in proc.stderr + proc.stdout
