"""The controller node through ROS: parameters as `ros2 param` sets them, topics, watchdog.

Launch-free: the node under test and a test client node share one executor on a private
context (tests/conftest.py). Expected commands come from laws.update, the math the node wraps.
"""
from __future__ import annotations


import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectoryPoint

from conftest import spin_future, spin_until
from cylarm_common import ros_params
from cylarm_controller_node import laws, schema
from cylarm_controller_node.controller_node import STATUS_ROWS, ControllerNode
from cylarm_common.interface import QOS

JOINTS = ['joint1', 'joint2', 'joint3']
Q = np.array([0.1, 0.15, 0.05])
QD = np.array([0.02, -0.01, 0.03])


class Harness:
    """Publishes joint states to the controller and collects its commands and status."""

    def __init__(self, executor, context, **node_kwargs):
        self.ex = executor
        self.ctl = ControllerNode(context=context, **node_kwargs)
        self.client = Node('test_client', context=context)
        self.commands, self.status = [], []
        self.client.create_subscription(Float64MultiArray, '/effort_controller/commands',
                                        lambda m: self.commands.append(np.array(m.data)), QOS)
        self.client.create_subscription(Float64MultiArray, '/cylarm_controller/status',
                                        lambda m: self.status.append(m), QOS)
        self.pub = self.client.create_publisher(JointState, '/joint_states', QOS)
        self.ref_pub = self.client.create_publisher(JointTrajectoryPoint,
                                                    '/cylarm_controller/reference', QOS)
        executor.add_node(self.ctl)
        executor.add_node(self.client)
        self.params = AsyncParameterClient(self.client, '/cylarm_controller')
        assert self.params.wait_for_services(timeout_sec=5.0)
        assert spin_until(executor, lambda: self.pub.get_subscription_count() > 0)
        assert spin_until(executor, lambda: self.client.count_publishers(
            '/effort_controller/commands') > 0)

    def send(self, t, q=Q, qd=QD, names=JOINTS, order=None):
        """Publish one state (optionally in a shuffled order) and wait for the reply, if any."""
        order = list(range(3)) if order is None else order
        msg = JointState()
        msg.header.stamp.sec = int(t)
        msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9))
        msg.name = [names[i] for i in order]
        msg.position = [float(q[i]) for i in order]
        msg.velocity = [float(qd[i]) for i in order]
        n = len(self.commands)
        self.pub.publish(msg)
        spin_until(self.ex, lambda: len(self.commands) > n, timeout=2.0)
        return self.commands[-1] if len(self.commands) > n else None

    def set(self, *params, atomic=False):
        if atomic:
            future = self.params.set_parameters_atomically(list(params))
            return [spin_future(self.ex, future).result]
        return list(spin_future(self.ex, self.params.set_parameters(list(params))).results)

    def get(self, name):
        return spin_future(self.ex, self.params.get_parameters([name])).values[0]


def expected_commands(values, times, q=Q, qd=QD):
    """What laws.update commands for the same states, from a fresh controller."""
    ctrl = schema.controller_params(values)
    ref = schema.reference_of(values)
    state = laws.ControllerState.initial()
    out = []
    for t in times:
        r, rd, rdd = ref(t - times[0])
        o, state = laws.update(ctrl, state, t, q, qd, r, rd, rdd)
        out.append(o.u)
    return out


@pytest.fixture
def h(executor, ros_context):
    return Harness(executor, ros_context)


def test_commands_follow_the_law_and_status_layout(h):
    times = [0.0, 0.01, 0.02, 0.03]
    got = [h.send(t) for t in times]
    want = expected_commands(schema.defaults(), times)
    np.testing.assert_allclose(np.array(got), np.array(want), rtol=0, atol=1e-12)
    assert spin_until(h.ex, lambda: len(h.status) >= len(times))
    st = h.status[-1]
    assert [d.size for d in st.layout.dim] == [len(STATUS_ROWS), 3, 1]
    # each status names the state it answers, in the label the command uses
    assert [m.layout.dim[2].label for m in h.status[-len(times):]] == [
        f'answers_stamp_ns={round(t * 1e9)}' for t in times]
    table = np.array(st.data).reshape(len(STATUS_ROWS), 3)
    np.testing.assert_allclose(table[STATUS_ROWS.index('u')], want[-1], atol=1e-12)


def test_live_set_integer_array_changes_next_command(h):
    h.send(0.0)
    res = h.set(Parameter('gains.kp', Parameter.Type.INTEGER_ARRAY, [7, 8, 6]))
    assert res[0].successful, res[0].reason
    assert h.get('gains.kp').double_array_value.tolist() == [7.0, 8.0, 6.0]
    got = h.send(0.01)
    values = dict(schema.defaults(), **{'gains.kp': [7.0, 8.0, 6.0]})
    # The integral state carries over: reproduce it with the old gains up to t = 0, then new.
    old = schema.controller_params(schema.defaults())
    new = schema.controller_params(values)
    ref = schema.reference_of(values)
    s = laws.ControllerState.initial()
    _, s = laws.update(old, s, 0.0, Q, QD, *ref(0.0))
    o, _ = laws.update(new, s, 0.01, Q, QD, *ref(0.01))
    np.testing.assert_allclose(got, o.u, atol=1e-12)
    res = h.set(Parameter('variant', Parameter.Type.STRING, 'smc'))
    assert res[0].successful
    assert h.ctl.values['variant'] == 'smc'


@pytest.mark.parametrize('param, words', [
    (Parameter('gains.kp', Parameter.Type.DOUBLE_ARRAY, [1.0, 2.0]), ['gains.kp', '3 values']),
    (Parameter('gains.kd', Parameter.Type.DOUBLE_ARRAY, [0.2, -0.5, 0.3]),
     ['gains.kd[1]', 'bounds']),
    (Parameter('gains.ki', Parameter.Type.DOUBLE_ARRAY, [1.0, float('nan'), 1.0]),
     ['gains.ki[1]', 'finite']),
    (Parameter('smc.kr', Parameter.Type.DOUBLE_ARRAY, [1.0, float('inf'), 1.0]),
     ['smc.kr[1]', 'finite']),
    (Parameter('fuzzy.e_sets.sigma_lower', Parameter.Type.DOUBLE, 0.5),
     ['fuzzy.e_sets.sigma_lower', 'sigma_lower < sigma_upper']),
    (Parameter('fuzzy.kr_sets.lower', Parameter.Type.DOUBLE_ARRAY, [0.0, 0.5, 0.4, 0.7, 0.9]),
     ['fuzzy.kr_sets.lower', 'ordered']),
    (Parameter('variant', Parameter.Type.STRING, 'pid'), ['variant', 'pid', 'smc']),
    (Parameter('gains.kp', Parameter.Type.STRING, 'fast'), ['gains.kp', 'expected']),
    (Parameter('switching.function', Parameter.Type.DOUBLE, 1.0), ['switching.function', 'string']),
    (Parameter('joints', Parameter.Type.STRING_ARRAY, ['a', 'b', 'c']), ['joints', 'read-only']),
])
def test_invalid_values_rejected_with_reason_and_nothing_changes(h, param, words):
    before = {p.name: ros_params.plain(h.ctl.get_parameter(p.name).value) for p in schema.PARAMS}
    u_before = h.send(0.0)
    res = h.set(param)
    assert not res[0].successful
    for w in words:
        assert w in res[0].reason, res[0].reason
    after = {p.name: ros_params.plain(h.ctl.get_parameter(p.name).value) for p in schema.PARAMS}
    assert after == before
    assert h.ctl.values == before
    # Still commanding with the old law: a fresh controller at the same states agrees.
    u_next = h.send(0.01)
    want = expected_commands(schema.defaults(), [0.0, 0.01])
    np.testing.assert_allclose([u_before, u_next], want, atol=1e-12)


def test_atomic_set_with_one_bad_entry_applies_nothing(h):
    before = h.ctl.values
    res = h.set(Parameter('gains.kp', Parameter.Type.DOUBLE_ARRAY, [1.0, 1.0, 1.0]),
                Parameter('gains.ki', Parameter.Type.DOUBLE_ARRAY, [2.0, 2.0, 2.0]),
                Parameter('gains.kd', Parameter.Type.DOUBLE_ARRAY, [0.0, 1.0, 1.0]), atomic=True)
    assert not res[0].successful and 'gains.kd[0]' in res[0].reason
    assert h.ctl.values == before
    res = h.set(Parameter('fuzzy.e_sets.sigma_lower', Parameter.Type.DOUBLE, 0.5),
                Parameter('fuzzy.e_sets.sigma_upper', Parameter.Type.DOUBLE, 0.6), atomic=True)
    assert res[0].successful, res[0].reason  # each alone would break the constraint
    assert h.ctl.values['fuzzy.e_sets.sigma_lower'] == 0.5


def test_shuffled_joint_order_and_missing_joint(h):
    times = [0.0, 0.01]
    got = [h.send(t, order=[2, 0, 1]) for t in times]
    np.testing.assert_allclose(got, expected_commands(schema.defaults(), times), atol=1e-12)
    n = len(h.commands)
    assert h.send(0.02, names=['joint1', 'joint2', 'elbow']) is None
    assert len(h.commands) == n


def test_bad_joint_states_give_no_command(h):
    assert h.send(0.0, q=np.array([0.0, float('nan'), 0.0])) is None
    msg = JointState(name=JOINTS, position=[0.0, 0.0, 0.0])  # no velocities
    n = len(h.commands)
    h.pub.publish(msg)
    spin_until(h.ex, lambda: len(h.commands) > n, timeout=0.3)
    assert len(h.commands) == n


def test_watchdog_and_no_windup_after_pause(executor, ros_context):
    h = Harness(executor, ros_context,
                parameter_overrides=[Parameter('state_timeout', Parameter.Type.DOUBLE, 0.2)])
    for k in range(20):
        h.send(0.01 * k)
    assert spin_until(h.ex, lambda: h.ctl.timed_out, timeout=2.0)
    # States resume 5 s later (a pause): the integral restarts instead of jumping by 5 s * e.
    t1 = 5.0
    u1 = h.send(t1)
    fresh = laws.ControllerState.initial()
    values = schema.defaults()
    # The reference keeps its time origin (the first state, t = 0): only the integral restarts.
    o, _ = laws.update(schema.controller_params(values), fresh, t1, Q, QD,
                       *schema.reference_of(values)(t1))
    np.testing.assert_allclose(u1, o.u, atol=1e-12)
    assert not h.ctl.timed_out


def test_reset_service_and_reference_topic(h):
    h.send(0.0)
    h.send(0.01)
    cli = h.client.create_client(Trigger, '/cylarm_controller/reset')
    assert cli.wait_for_service(timeout_sec=5.0)
    res = spin_future(h.ex, cli.call_async(Trigger.Request()))
    assert res.success
    want = expected_commands(schema.defaults(), [0.5])[0]
    np.testing.assert_allclose(h.send(0.5), want, atol=1e-12)
    # An external reference point overrides the built-in generator.
    r = np.array([0.2, 0.1, 0.0])
    h.ref_pub.publish(JointTrajectoryPoint(positions=r.tolist()))
    spin_until(h.ex, lambda: h.ctl._external_ref is not None, timeout=2.0)
    u = h.send(0.51)
    ctrl = schema.controller_params(schema.defaults())
    s = laws.ControllerState.initial()
    _, s = laws.update(ctrl, s, 0.5, Q, QD, *schema.reference_of(schema.defaults())(0.0))
    o, _ = laws.update(ctrl, s, 0.51, Q, QD, r, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(u, o.u, atol=1e-12)


def test_params_file_with_integers_loads(executor, ros_context, tmp_path):
    values = dict(schema.defaults('smc'))
    values['gains.kp'] = [7, 8, 6]
    values['state_timeout'] = 1
    path = tmp_path / 'ctl.yaml'
    path.write_text(schema.dump_params(values))
    node = ControllerNode(context=ros_context, cli_args=['--ros-args', '--params-file', str(path)])
    try:
        assert node.values['variant'] == 'smc'
        assert node.values['gains.kp'] == [7.0, 8.0, 6.0]
        assert node.values['state_timeout'] == 1.0
    finally:
        node.destroy_node()


def test_invalid_params_file_is_a_clear_error(ros_context, tmp_path):
    values = dict(schema.defaults())
    values['fuzzy.kr_sets.upper'] = [0.1, 0.3, 0.2, 0.8, 1.0]
    path = tmp_path / 'bad.yaml'
    path.write_text(schema.dump_params(values))
    with pytest.raises(ValueError, match='fuzzy.kr_sets.upper'):
        ControllerNode(context=ros_context, cli_args=['--ros-args', '--params-file', str(path)])


def test_descriptors_equal_the_schema(h):
    names = [p.name for p in schema.PARAMS]
    listed = spin_future(h.ex, h.params.list_parameters()).result.names
    assert set(names) <= set(listed)
    descs = spin_future(h.ex, h.params.describe_parameters(names)).descriptors
    for p, d in zip(schema.PARAMS, descs):
        assert d.name == p.name
        assert d.read_only == p.read_only
        assert d.description.startswith(p.description)
        if p.type == 'double' and p.lower is not None:
            assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (
                p.lower, p.upper)
        value = ros_params.plain(h.ctl.get_parameter(p.name).value)
        assert value == p.default or p.name == 'variant'


def test_a_refused_set_leaves_the_described_type_alone(h):
    """rclpy sets a dynamically typed descriptor's type to the request's before the node's
    checks run: a refused string for a double array must not make `describe` say string."""
    from rcl_interfaces.msg import ParameterType
    res = h.set(Parameter('gains.kd', Parameter.Type.STRING, '[7, 8.5, 6]'))
    assert not res[0].successful and 'gains.kd' in res[0].reason
    d = spin_future(h.ex, h.params.describe_parameters(['gains.kd'])).descriptors[0]
    assert d.type == ParameterType.PARAMETER_DOUBLE_ARRAY
    assert h.ctl.get_parameter('gains.kd').type_ == Parameter.Type.DOUBLE_ARRAY


def test_rclpy_own_parameters_stay_settable(h):
    """use_sim_time is rclpy's, not the schema's: setting it (as `ros2 param load` of a dump
    does) must not be refused as an unknown parameter."""
    res = h.set(Parameter('use_sim_time', Parameter.Type.BOOL, False))
    assert res[0].successful, res[0].reason
