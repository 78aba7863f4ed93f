"""Fault injection against real nodes in one process (launch-free, private context and domain).

Each test asserts that the node is alive, that what it published is finite, and that the
reason it gave names the problem. Process-level faults (kill -9, SIGSTOP, signals, bad
command lines) are in test_faults_processes.py.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectoryPoint

from conftest import spin_future, spin_until
from cylarm_controller_node import schema
from cylarm_controller_node.controller_node import ControllerNode
from cylarm_common.interface import COMMAND_TOPIC, QOS, STATE_TOPIC, answer_label, stamp_ns
from cylarm_sim_node import sim_schema
from cylarm_sim_node.sim_node import SimNode
from cylarm_tuner.episode import Scenario, run_episode

JOINTS = ['joint1', 'joint2', 'joint3']


def _params(**values):
    return [Parameter(k, value=v) for k, v in values.items()]


class Watcher(Node):
    """Records states, commands and diagnostics; publishes commands, states and references."""

    def __init__(self, context, name='watcher'):
        super().__init__(name, context=context)
        self.states, self.commands, self.diagnostics = [], [], []
        self.create_subscription(JointState, STATE_TOPIC, self.states.append, QOS)
        self.create_subscription(Float64MultiArray, COMMAND_TOPIC, self.commands.append, QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: self.diagnostics.extend(m.status), QOS)
        self.cmd_pub = self.create_publisher(Float64MultiArray, COMMAND_TOPIC, QOS)
        self.state_pub = self.create_publisher(JointState, STATE_TOPIC, QOS)
        self.ref_pub = self.create_publisher(JointTrajectoryPoint, '/cylarm_controller/reference',
                                             QOS)

    def command(self, data, tag=None):
        msg = Float64MultiArray(data=[float(x) for x in data])
        if tag is not None:
            msg.layout.dim = [MultiArrayDimension(label=answer_label(tag), size=3, stride=3)]
        self.cmd_pub.publish(msg)

    def state(self, t, q, qd):
        msg = JointState(name=JOINTS, position=[float(x) for x in q],
                         velocity=[float(x) for x in qd])
        msg.header.stamp.sec = int(t)
        msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9))
        self.state_pub.publish(msg)

    def all_finite(self, states=True) -> bool:
        """Everything received is finite (`states=False`: the commands only, when this node
        published the states itself)."""
        return (not states or all(np.isfinite(m.position).all() and np.isfinite(m.velocity).all()
                                  and np.isfinite(m.effort).all() for m in self.states)
                ) and all(np.isfinite(m.data).all() for m in self.commands)

    def last_diag(self, name):
        found = [s for s in self.diagnostics if s.name == name]
        return found[-1] if found else None


def _client(executor, watcher, node):
    client = AsyncParameterClient(watcher, node)
    assert client.wait_for_services(timeout_sec=10.0)
    return client


def _set(executor, client, *params, atomic=False):
    if atomic:
        return [spin_future(executor, client.set_parameters_atomically(list(params))).result]
    return list(spin_future(executor, client.set_parameters(list(params))).results)


# ------------------------------------------------------------------ parameter requests
@pytest.mark.parametrize('which', ['sim', 'controller'])
def test_deletes_empty_and_undeclared_names_are_refused(executor, ros_context, which):
    node = SimNode(context=ros_context) if which == 'sim' else ControllerNode(context=ros_context)
    w = Watcher(ros_context)
    executor.add_node(node)
    executor.add_node(w)
    client = _client(executor, w, node.get_name())
    name = 'plant.m' if which == 'sim' else 'gains.kp'
    before = list(node.get_parameter(name).value)

    res = spin_future(executor, client.delete_parameters([name])).results[0]
    assert not res.successful and 'cannot be deleted' in res.reason, res.reason
    for bad in ('', 'no.such.parameter'):
        got = _set(executor, client, Parameter(bad, value=1.0))
        assert not got[0].successful and got[0].reason, bad
        got = _set(executor, client, Parameter(bad, value=1.0), atomic=True)
        assert not got[0].successful and got[0].reason, bad
    assert 'needs a name' in _set(executor, client, Parameter('', value=1.0))[0].reason
    # the node's own reason names the undeclared parameter, as `ros2 param set` and `load`
    # send it (one request per parameter) and as an atomic set does, beside a good one
    for atomic in (False, True):
        (got,) = _set(executor, client, Parameter(name, value=before),
                      Parameter('nope', value=1), atomic=True) if atomic else \
            _set(executor, client, Parameter('nope', value=1))
        assert not got.successful and 'nope: no such parameter' in got.reason, got.reason

    # Alive, the values unchanged, and what `ros2 param dump` reads is loadable again.
    assert list(node.get_parameter(name).value) == before
    listed = spin_future(executor, client.list_parameters([], 0)).result.names
    assert '' not in listed and 'no.such.parameter' not in listed and name in listed
    values = spin_future(executor, client.get_parameters(listed)).values
    assert len(values) == len(listed)


def test_simulator_extreme_initial_velocity_is_refused(executor, ros_context):
    sim = SimNode(context=ros_context)
    w = Watcher(ros_context)
    executor.add_node(sim)
    executor.add_node(w)
    client = _client(executor, w, 'cylarm_sim')
    res = _set(executor, client, Parameter('initial.qd', value=[1000.0, 0.0, 0.0]))[0]
    assert not res.successful and 'faithfully' in res.reason, res.reason
    # Within the faithful range (lambda h = 0.3 at 10 ms) it is accepted.
    assert _set(executor, client, Parameter('initial.qd', value=[30.0, 0.0, 0.0]))[0].successful
    # More substeps widen the range: 1000 rad/s needs lambda h = 1000 * 0.01 / 25 = 0.4.
    res = _set(executor, client, Parameter('substeps', value=25),
               Parameter('initial.qd', value=[1000.0, 0.0, 0.0]), atomic=True)[0]
    assert res.successful, res.reason


# In-bounds extremes per family: whatever happens, nothing non-finite is published and a state
# leaving the faithful range is reported, held and cleared by ~/reset.
SIM_EXTREMES = {
    'plant': {'plant.m': [2e-6] * 3, 'plant.J': [2e-9] * 3},
    'limits': {'limits.effort': [1e6] * 3, 'limits.q_min': [-1e9] * 3,
               'limits.q_max': [1e9] * 3},
    'disturbance': {'disturbance.sine_amplitude': [1e4] * 3,
                    'disturbance.sine_omega': [1e5] * 3,
                    'disturbance.step_magnitude': [-1e4] * 3},
}


@pytest.mark.parametrize('family', sorted(SIM_EXTREMES))
def test_simulator_in_bounds_extremes_hold_and_recover(executor, ros_context, family):
    sim = SimNode(context=ros_context, parameter_overrides=_params(
        lockstep_sync_window=0.0, diagnostic_period=0.05, **SIM_EXTREMES[family]))
    w = Watcher(ros_context)
    executor.add_node(sim)
    executor.add_node(w)
    assert spin_until(executor, lambda: w.states and w.cmd_pub.get_subscription_count())

    def answer_every_state(limit):
        n = 0
        while n < limit and not sim.status().done and not sim.status().fault:
            k = sim.status().step_count
            w.command([1e6, 1e6, -1e6], tag=stamp_ns(w.states[-1].header.stamp))
            spin_until(executor, lambda: sim.status().step_count > k or sim.status().fault,
                       timeout=1.0)
            n += 1

    answer_every_state(200)
    s = sim.status()
    assert s.fault, f'{family}: 200 saturated steps stayed in range'
    assert 'faithful range' in s.fault
    # the first diagnostic that names the fault (one from before it can be an ERROR too: a
    # publisher of the previous test still on the graph makes two command sources for a moment)
    spin_until(executor, lambda: (d := w.last_diag('cylarm_sim')) is not None
               and 'faithful range' in d.message, timeout=5.0)
    diag = w.last_diag('cylarm_sim')
    assert diag.level == DiagnosticStatus.ERROR and 'faithful range' in diag.message, diag
    held = sim.status().step_count
    w.command([0.0, 0.0, 0.0], tag=stamp_ns(w.states[-1].header.stamp))
    spin_until(executor, lambda: False, timeout=0.2)
    assert sim.status().step_count == held  # no more steps until ~/reset
    assert w.all_finite()

    # Back to plant parameters it can follow, then ~/reset: stepping resumes.
    client = _client(executor, w, 'cylarm_sim')
    defaults = [Parameter(n, value=sim_schema.BY_NAME[n].default) for n in SIM_EXTREMES[family]]
    assert _set(executor, client, *defaults, atomic=True)[0].successful
    reset = w.create_client(Trigger, '/cylarm_sim/reset')
    assert reset.wait_for_service(timeout_sec=5.0)
    assert spin_future(executor, reset.call_async(Trigger.Request())).success
    s = sim.status()
    assert not s.fault and s.step_count == 0
    w.command([0.0, 0.0, 0.0], tag=0)
    assert spin_until(executor, lambda: sim.status().step_count == 1, timeout=2.0)
    assert w.all_finite()


@pytest.mark.parametrize('params, words', [
    ({'gains.kd': [1e-308, 0.5, 0.3]}, 'Kp/Kd'),
    ({'switching.function': 'sat', 'switching.phi': [1e-320, 0.05, 0.05]}, 'numerically sound'),
    ({'gains.ki': [1e4] * 3, 'gains.kd': [1e-3] * 3}, 'Ki/Kd'),
])
def test_controller_refuses_laws_that_are_not_numerically_sound(executor, ros_context, params,
                                                                words):
    ctl = ControllerNode(context=ros_context)
    w = Watcher(ros_context)
    executor.add_node(ctl)
    executor.add_node(w)
    client = _client(executor, w, 'cylarm_controller')
    before = ctl.values
    res = _set(executor, client, *_params(**params), atomic=True)[0]
    assert not res.successful and words in res.reason, res.reason
    assert ctl.values == before


def _reference_of(ctl) -> list | None:
    """The positions of the ~/reference the controller holds (None: the built-in one)."""
    ref = ctl._external_ref
    return None if ref is None else list(ref[0])


def test_controller_never_publishes_non_finite_commands(executor, ros_context):
    ctl = ControllerNode(context=ros_context)
    w = Watcher(ros_context)
    executor.add_node(ctl)
    executor.add_node(w)
    assert spin_until(executor, lambda: w.state_pub.get_subscription_count()
                      and w.count_publishers(COMMAND_TOPIC) >= 2)
    t = 0.0
    cases = [((0.0, 0.2, 0.1), (0.0, 0.0, 0.0))] * 3 + [
        ((math.nan, 0.2, 0.1), (0.0, 0.0, 0.0)),  # non-finite: no command at all
        ((1e300, 0.2, 0.1), (0.0, 0.0, 0.0)),  # extreme but finite
        ((0.0, 1e200, 0.1), (1e200, 0.0, 0.0)),  # overflows in the Coriolis term
        ((0.0, 0.2, 0.1), (0.0, 0.0, -1e308))]
    for q, qd in cases:
        n = len(w.commands)
        w.state(t, q, qd)
        spin_until(executor, lambda: len(w.commands) > n, timeout=1.0)
        t += 0.01
    # Extreme references through ~/reference.
    for positions in ([1e300, 0.0, 0.0], [1e308, -1e308, 1e308]):
        w.ref_pub.publish(JointTrajectoryPoint(positions=positions))
        assert spin_until(executor, lambda: _reference_of(ctl) == positions, timeout=10.0)
        n = len(w.commands)
        w.state(t, (0.0, 0.2, 0.1), (0.0, 0.0, 0.0))
        assert spin_until(executor, lambda: len(w.commands) > n, timeout=1.0)
        t += 0.01
    assert len(w.commands) == len(cases) - 1 + 2, [m.layout.dim[0].label if m.layout.dim
                                                   else None for m in w.commands]
    assert w.all_finite(states=False)
    assert ctl.nonfinite_outputs >= 1
    # Published by the diagnostics timer: the period that saw the non-finite output says so
    # (asking diagnostic_status() here instead would start a new period, or find one begun).
    assert spin_until(executor, lambda: any(
        d.name == 'cylarm_controller' and d.level == DiagnosticStatus.ERROR
        and 'non-finite' in d.message for d in w.diagnostics), timeout=10.0), [
            d.message for d in w.diagnostics if d.name == 'cylarm_controller']
    # And it goes on: a normal state after a normal reference gives a normal command.
    w.ref_pub.publish(JointTrajectoryPoint(positions=[0.1, 0.2, 0.1]))
    assert spin_until(executor, lambda: _reference_of(ctl) == [0.1, 0.2, 0.1], timeout=10.0)
    n = len(w.commands)
    w.state(t, (0.0, 0.2, 0.1), (0.0, 0.0, 0.0))
    assert spin_until(executor, lambda: len(w.commands) > n, timeout=1.0)
    assert np.any(np.array(w.commands[-1].data) != 0.0)


def test_state_timeout_below_the_period(executor, ros_context):
    """Too small a state_timeout from the command line is widened to two periods with a warning;
    set live below the measured period it is refused."""
    ctl = ControllerNode(context=ros_context, parameter_overrides=_params(state_timeout=0.005))
    w = Watcher(ros_context)
    executor.add_node(ctl)
    executor.add_node(w)
    assert spin_until(executor, lambda: w.state_pub.get_subscription_count()
                      and w.count_publishers(COMMAND_TOPIC) >= 2)
    for k in range(30):
        n = len(w.commands)
        w.state(0.01 * k, (0.0, 0.2, 0.1), (0.0, 0.0, 0.0))
        spin_until(executor, lambda: len(w.commands) > n, timeout=1.0)
    assert len(w.commands) == 30
    assert ctl.restarts <= 1, ctl.restarts  # at most the second state, before the period is known
    client = _client(executor, w, 'cylarm_controller')
    res = _set(executor, client, Parameter('state_timeout', value=0.008))[0]
    assert not res.successful and 'state period' in res.reason, res.reason
    assert _set(executor, client, Parameter('state_timeout', value=0.05))[0].successful


# ------------------------------------------------------------------ lock-step command sources
class Injector(Node):
    """A second command source: untagged commands on a timer, as `ros2 topic pub` sends them."""

    def __init__(self, context):
        super().__init__('injector', context=context)
        self.pub = self.create_publisher(Float64MultiArray, COMMAND_TOPIC, QOS)
        self.sent = 0
        self.create_timer(0.02, self._send)

    def _send(self):
        self.pub.publish(Float64MultiArray(data=[5.0, -5.0, 5.0]))
        self.sent += 1


@pytest.mark.parametrize('extra', ['injected_commands', 'second_controller'])
def test_lockstep_is_one_step_per_state_whatever_else_publishes(executor, ros_context, extra):
    duration = 1.0
    w = Watcher(ros_context)
    ctl = ControllerNode(context=ros_context, parameter_overrides=_params(variant='smc'))
    sim = SimNode(context=ros_context, parameter_overrides=_params(
        duration=duration, wait_for_subscribers=3 if extra == "second_controller" else 2,
        diagnostic_period=0.1))
    other = (Injector(ros_context) if extra == 'injected_commands' else
             ControllerNode(context=ros_context, namespace='second',
                            parameter_overrides=_params(variant='smc')))
    for n in (w, ctl, other, sim):
        executor.add_node(n)
    assert spin_until(executor, lambda: sim.status().done, timeout=60.0), sim.status().t
    K = int(round(duration / 0.01))
    assert spin_until(executor, lambda: len({stamp_ns(m.header.stamp) for m in w.states}) > K
                      and 'publishers on' in getattr(w.last_diag('cylarm_sim'), 'message', ''),
                      timeout=10.0)
    rows, last = [], None
    for m in w.states:
        t = stamp_ns(m.header.stamp)
        if last is None or t > last:
            rows.append(np.array(m.position))
            last = t
    assert sim.status().step_count == K and len(rows) == K + 1
    s = sim.status()
    if extra == 'injected_commands':  # the controller alone stepped the simulator
        ref = run_episode(schema.controller_params(schema.defaults('smc')),
                          Scenario(duration=duration))
        np.testing.assert_allclose(np.array(rows)[:-1], ref.q, rtol=0, atol=1e-9)
        assert other.sent > 0 and s.ignored['untagged'] > 0
    else:
        assert s.ignored['stale'] >= K - 1  # the second answer to every state steps nothing
    assert s.command_publishers >= 2
    diag = w.last_diag('cylarm_sim')
    assert diag is not None and diag.level == DiagnosticStatus.ERROR, diag
    assert 'publishers on /effort_controller/commands' in diag.message
    assert w.all_finite()
