"""The URDF of the arm against the simulator's parameters and dynamics.py.

The URDF is parsed with the standard library only; its kinematics are evaluated here (a chain
of translations and rotations about z), and M(q) and G from its masses, inertias and centres of
mass must equal dynamics.mass_diag and dynamics.gravity: the model and the physics cannot drift.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from conftest import spin_until
from cylarm_common import dynamics
from cylarm_sim_node import plant, robot_description
from cylarm_sim_node.sim_node import SimNode
from cylarm_sim_node.sim_schema import BY_NAME, NO_STOP

ROOT = Path(__file__).resolve().parents[1]
JOINTS = BY_NAME['joints'].default


def _vec(text):
    return np.array([float(x) for x in text.split()])


@pytest.fixture(scope='module')
def robot():
    return ET.fromstring(robot_description.urdf_text())


def _joint(robot, name):
    (j,) = [j for j in robot.findall('joint') if j.get('name') == name]
    return j


def _link(robot, name):
    (link,) = [link for link in robot.findall('link') if link.get('name') == name]
    return link


def test_joints_are_the_simulators(robot):
    names = [j.get('name') for j in robot.findall('joint')]
    assert [n for n in names if n in JOINTS] == list(JOINTS)
    j1, j2, j3 = (_joint(robot, n) for n in JOINTS)
    # joint 1: revolute about the vertical, no end stops (continuous) as the simulator's default
    assert plant.DEFAULT_Q_MIN[0] == -np.inf and BY_NAME['limits.q_min'].default[0] <= -NO_STOP
    assert j1.get('type') == 'continuous'
    np.testing.assert_array_equal(_vec(j1.find('axis').get('xyz')), [0, 0, 1])
    # joint 2 radial, joint 3 vertical with l_c3 positive downward
    assert j2.get('type') == j3.get('type') == 'prismatic'
    np.testing.assert_array_equal(_vec(j2.find('axis').get('xyz')), [1, 0, 0])
    np.testing.assert_array_equal(_vec(j3.find('axis').get('xyz')), [0, 0, -1])
    for i, j in enumerate((j1, j2, j3)):
        limit = j.find('limit')
        assert float(limit.get('effort')) == BY_NAME['limits.effort'].default[i] \
            == plant.DEFAULT_EFFORT_LIMIT[i]
        assert float(limit.get('velocity')) == robot_description.VELOCITY_LIMIT
        if i:
            assert float(limit.get('lower')) == BY_NAME['limits.q_min'].default[i] \
                == plant.DEFAULT_Q_MIN[i]
            assert float(limit.get('upper')) == BY_NAME['limits.q_max'].default[i] \
                == plant.DEFAULT_Q_MAX[i]
        else:
            assert limit.get('lower') is None and limit.get('upper') is None


def test_masses_inertias_and_link_lengths_are_table_2(robot):
    links = ('link1', 'link2', 'link3')
    for i, name in enumerate(links):
        inertial = _link(robot, name).find('inertial')
        assert float(inertial.find('mass').get('value')) == dynamics.NOMINAL_MASSES[i] \
            == BY_NAME['plant.m'].default[i]
        inertia = inertial.find('inertia')
        J = dynamics.NOMINAL_INERTIAS[i]
        assert J == BY_NAME['plant.J'].default[i]
        assert [float(inertia.get(k)) for k in ('ixx', 'iyy', 'izz')] == [J, J, J]
        assert [float(inertia.get(k)) for k in ('ixy', 'ixz', 'iyz')] == [0, 0, 0]
    massive = [link.get('name') for link in robot.findall('link') if link.find('inertial')
               is not None]
    assert sorted(massive) == list(links)
    L1, L2, L3 = dynamics.LINK_LENGTHS
    column = _link(robot, 'link1').find('visual/geometry/cylinder')
    assert float(column.get('length')) == L1
    np.testing.assert_array_equal(_vec(_joint(robot, JOINTS[1]).find('origin').get('xyz')),
                                  [0, 0, L1])
    arm = _link(robot, 'link2').find('visual/geometry/box')
    assert _vec(arm.get('size'))[0] == L2
    rod = _link(robot, 'link3').find('visual/geometry/cylinder')
    assert float(rod.get('length')) == L3


def _com_positions(robot, q):
    """World position of each massive link's centre of mass at joint positions q."""
    by_child = {j.find('child').get('link'): j for j in robot.findall('joint')}
    qmap = dict(zip(JOINTS, q))

    def position(j):
        mimic = j.find('mimic')
        if mimic is not None:
            return (float(mimic.get('multiplier')) * qmap[mimic.get('joint')]
                    + float(mimic.get('offset')))
        return qmap[j.get('name')]

    def frame(link):
        if link not in by_child:
            return np.eye(3), np.zeros(3)
        j = by_child[link]
        R, p = frame(j.find('parent').get('link'))
        origin = j.find('origin')
        assert _vec(origin.get('rpy')).tolist() == [0, 0, 0]
        p = p + R @ _vec(origin.get('xyz'))
        axis, x = _vec(j.find('axis').get('xyz')), position(j)
        if j.get('type') in ('revolute', 'continuous'):
            assert axis.tolist() == [0, 0, 1]
            c, s = np.cos(x), np.sin(x)
            R = R @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        else:
            p = p + R @ (axis * x)
        return R, p

    out = {}
    for link in robot.findall('link'):
        inertial = link.find('inertial')
        if inertial is not None:
            R, p = frame(link.get('name'))
            out[link.get('name')] = (p + R @ _vec(inertial.find('origin').get('xyz')),
                                     float(inertial.find('mass').get('value')),
                                     float(inertial.find('inertia').get('izz')))
    return out


@pytest.mark.parametrize('q', [(0.0, 0.0, 0.0), (0.7, 0.2, 0.1), (-2.0, 0.45, -0.05)])
def test_mass_matrix_and_gravity_of_the_urdf_are_those_of_dynamics(robot, q):
    """M = sum m Jv^T Jv + izz Jw^T Jw (every link turns with joint 1), G = dV/dq."""
    q = np.array(q)
    h = 1e-6
    M = np.zeros((3, 3))
    V = lambda qq: sum(m * dynamics.GRAVITY * p[2]  # noqa: E731
                       for p, m, _ in _com_positions(robot, qq).values())
    G = np.zeros(3)
    for name, (_, m, izz) in _com_positions(robot, q).items():
        Jv = np.stack([(_com_positions(robot, q + h * e)[name][0]
                        - _com_positions(robot, q - h * e)[name][0]) / (2 * h)
                       for e in np.eye(3)], axis=1)
        Jw = np.array([[0, 0, 0], [0, 0, 0], [1, 0, 0]])  # only joint 1 rotates, about z
        M += m * Jv.T @ Jv + izz * Jw.T @ Jw
    for i, e in enumerate(np.eye(3)):
        G[i] = (V(q + h * e) - V(q - h * e)) / (2 * h)
    np.testing.assert_allclose(M, np.diag(dynamics.mass_diag(q)), atol=1e-8)
    np.testing.assert_allclose(G, dynamics.gravity(), atol=1e-6)


def test_the_installed_static_urdf_is_the_generated_one():
    from ament_index_python.packages import get_package_share_directory
    text = robot_description.urdf_text()
    assert (ROOT / 'cylarm_sim_node' / 'urdf' / 'cylarm.urdf').read_text() == text, \
        'regenerate: python -m cylarm_sim_node.robot_description > cylarm_sim_node/urdf/cylarm.urdf'
    installed = Path(get_package_share_directory('cylarm_sim_node')) / 'urdf' / 'cylarm.urdf'
    assert installed.read_text() == text


def test_the_simulator_publishes_its_urdf_latched(executor, ros_context):
    """A subscriber that comes after the node (as robot_state_publisher's users do) gets it."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    sim = SimNode(context=ros_context, parameter_overrides=[
        Parameter('joints', value=['base_yaw', 'reach', 'lift']),
        Parameter('plant.m_scale', value=[1.0, 1.5, 1.0])])
    executor.add_node(sim)
    spin_until(executor, lambda: False, timeout=0.3)
    listener = Node('listener', context=ros_context)
    got = []
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    listener.create_subscription(String, '/robot_description', got.append, latched)
    executor.add_node(listener)
    assert spin_until(executor, lambda: got, timeout=10.0)
    robot = ET.fromstring(got[0].data)
    names = [j.get('name') for j in robot.findall('joint')]
    assert {'base_yaw', 'reach', 'lift'} <= set(names)
    m2 = float(_link(robot, 'link2').find('inertial/mass').get('value'))
    assert m2 == pytest.approx(1.5 * dynamics.NOMINAL_MASSES[1], rel=1e-15)
    (info,) = [i for i in listener.get_publishers_info_by_topic('/robot_description')]
    assert info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
    assert sim._description_pub.qos_profile.depth == 1  # depth is not on the graph


def _values(**changes):
    values = {p.name: p.default for p in BY_NAME.values()}
    values.update({k.replace('__', '.'): v for k, v in changes.items()})
    return values


def test_no_stops_give_free_joints_not_locked_ones():
    """URDF reads a <limit> without lower/upper as 0 and 0: a prismatic joint without stops
    must carry its travel as numbers (there is no continuous prismatic joint)."""
    robot = ET.fromstring(robot_description.urdf_text(_values(
        limits__q_min=[-NO_STOP] * 3, limits__q_max=[NO_STOP] * 3)))
    j1, j2, j3 = (_joint(robot, n) for n in JOINTS)
    assert j1.get('type') == 'continuous'
    for j in (j2, j3, _joint(robot, JOINTS[1] + '_carriage')):
        assert j.get('type') == 'prismatic'
        limit = j.find('limit')
        assert float(limit.get('lower')) == -NO_STOP and float(limit.get('upper')) == NO_STOP
    # one side without a stop: that side's number is the "no stop" bound, the other the stop
    robot = ET.fromstring(robot_description.urdf_text(_values(
        limits__q_min=[-NO_STOP, -NO_STOP, -0.1], limits__q_max=[1.0, 0.5, NO_STOP])))
    j1, j2, j3 = (_joint(robot, n) for n in JOINTS)
    assert j1.get('type') == 'revolute'
    assert [float(j1.find('limit').get(k)) for k in ('lower', 'upper')] == [-NO_STOP, 1.0]
    assert [float(j2.find('limit').get(k)) for k in ('lower', 'upper')] == [-NO_STOP, 0.5]
    assert [float(j3.find('limit').get(k)) for k in ('lower', 'upper')] == [-0.1, NO_STOP]


@pytest.mark.parametrize('joints', [['joint2_carriage', 'joint2', 'joint3'],
                                    ['a', 'b', 'b_carriage']])
def test_a_joint_named_like_the_carriage_is_refused(ros_context, joints):
    """The robot models add `<joints[1]>_carriage`: a user joint of that name would make two
    joints of one name (check_urdf: "joint ... is not unique")."""
    from cylarm_common import paramspec
    from cylarm_sim_node import sim_schema
    reasons = paramspec.validate(BY_NAME, sim_schema.CONSTRAINTS, _values(joints=joints))
    assert len(reasons) == 1 and reasons[0].startswith('joints: broken constraint') \
        and '_carriage' in reasons[0], reasons
    from rclpy.parameter import Parameter
    with pytest.raises(ValueError, match='joints: broken constraint'):
        SimNode(context=ros_context, parameter_overrides=[Parameter('joints', value=joints)])


@pytest.mark.parametrize('joints', [['joint1', 'joint2', 'joint3'], ['carriage', 'link1', 'x'],
                                    ['x_carriage', 'a', 'b']])
def test_joint_and_link_names_are_unique(joints):
    """Names the user may give (even those of the model's links) never duplicate a joint or a
    link: joints and links are separate name spaces in URDF."""
    robot = ET.fromstring(robot_description.urdf_text(_values(joints=joints)))
    joint_names = [j.get('name') for j in robot.findall('joint')]
    link_names = [link.get('name') for link in robot.findall('link')]
    assert len(set(joint_names)) == len(joint_names) == 4
    assert len(set(link_names)) == len(link_names) == 5
    assert set(joints) <= set(joint_names)
