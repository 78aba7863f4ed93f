"""The arm as a robot model: URDF text from the simulator's parameters, and /robot_description.

    python -m cylarm_sim_node.robot_description > cylarm.urdf     # the defaults' URDF

The model is the one dynamics.py integrates (paper Eq. 1-4, Table 2):

- joint 1 (theta1) revolute about the vertical axis z of base_link, continuous when the
  simulator has no end stops on it; link 1 is the column, of height LINK_LENGTHS[0];
- joint 2 (l_c2) prismatic, radial (x of link 1) at the top of the column: l_c2 places the
  centre of mass of link 2 (the radial arm, length LINK_LENGTHS[1]);
- link 3 rides at radius 2 l_c2 (hence a = m2 + 4 m3 in M(q)): a passive joint
  ``<joint2>_carriage`` mimics joint 2 (multiplier 1), adding another l_c2 (no joint of the
  simulator may have that name: a constraint of sim_schema);
- joint 3 (l_c3) prismatic, vertical, axis 0 0 -1 (l_c3 positive downward, V = -m3 g l_c3);
  link 3 is the vertical rod, length LINK_LENGTHS[2].

Every link's centre of mass is its frame origin, and izz is J_i of Table 2 (the inertia about
the vertical axis, the only rotation the arm has; ixx = iyy = izz keeps the tensor physical).
With these, M(q) from the URDF is dynamics.mass_diag (tests/test_urdf.py checks it). Joint
limits are the simulator's end stops and effort limit; the simulator has no velocity limit,
URDF requires one: VELOCITY_LIMIT. Joint names are the simulator's `joints`.

The simulator publishes the text at start on /robot_description (std_msgs/String, reliable,
transient local, depth 1), as robot_state_publisher does, and again after every accepted live
change of a `plant.*` or `limits.*` parameter (PREFIXES), so a late joiner gets the model the
simulator runs; robot_state_publisher (with a `robot_description` parameter from it) + RViz,
or Foxglove, can draw the arm from /joint_states. A static copy for those without the node is
installed as share/cylarm_sim_node/urdf/cylarm.urdf (tests keep it equal to the defaults' text).

A general engine cannot simulate this URDF as written: MuJoCo refuses the massless `carriage`
link and has no meaning for `mimic`, and a carriage with mass but without the coupling would
be a fourth free joint. The engine model is mjcf.py's MJCF (the same arm, link 3's carriage as
an equality constraint between joints).
"""
from __future__ import annotations

from xml.sax.saxutils import quoteattr

from cylarm_common.dynamics import LINK_LENGTHS
from cylarm_common.interface import ROBOT_DESCRIPTION_TOPIC

from .sim_schema import NO_STOP, PARAMS, carriage_joint  # NO_STOP: at or beyond it, no end stop

ROBOT_NAME = 'cylarm'
VELOCITY_LIMIT = 100.0  # rad/s or m/s: URDF requires one; the simulator has none
# Visual sizes only (they carry no mass): the column and rod radius, the arm's cross-section.
RADIUS = 0.025
ARM_SECTION = 0.04
BASE_SIZE = (0.2, 0.2, 0.02)
COLOURS = {'grey': '0.6 0.6 0.6 1', 'blue': '0.2 0.4 0.8 1', 'orange': '0.9 0.5 0.1 1'}


def _f(x: float) -> str:
    return repr(float(x))


def _inertial(mass: float, J: float, indent: str, xyz: str = '0 0 0') -> str:
    i = _f(J)
    return (f'{indent}<inertial>\n'
            f'{indent}  <origin xyz="{xyz}" rpy="0 0 0"/>\n'
            f'{indent}  <mass value="{_f(mass)}"/>\n'
            f'{indent}  <inertia ixx="{i}" ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{i}"/>\n'
            f'{indent}</inertial>\n')


def _visual(geometry: str, colour: str, xyz: str = '0 0 0') -> str:
    return (f'    <visual>\n      <origin xyz="{xyz}" rpy="0 0 0"/>\n'
            f'      <geometry>{geometry}</geometry>\n'
            f'      <material name="{colour}"/>\n    </visual>\n')


def _limit(lower: float, upper: float, effort: float, revolute: bool) -> tuple[bool, str]:
    """(no stops at all, the <limit/>). A joint without stops on either side is `continuous`
    if revolute; a prismatic joint has no such type and URDF reads a missing lower/upper as 0
    (a locked joint), so its limits are always numbers, a missing stop at -+NO_STOP."""
    if revolute and lower <= -NO_STOP and upper >= NO_STOP:
        return True, f'<limit effort="{_f(effort)}" velocity="{_f(VELOCITY_LIMIT)}"/>'
    return False, (f'<limit lower="{_f(max(lower, -NO_STOP))}" upper="{_f(min(upper, NO_STOP))}" '
                   f'effort="{_f(effort)}" velocity="{_f(VELOCITY_LIMIT)}"/>')


def urdf_text(values: dict | None = None) -> str:
    """The URDF of the arm for a dict of the simulator's parameter values (default: defaults)."""
    if values is None:
        values = {p.name: p.default for p in PARAMS}
    j1, j2, j3 = values['joints']
    m = [a * s for a, s in zip(values['plant.m'], values['plant.m_scale'])]
    J = [a * s for a, s in zip(values['plant.J'], values['plant.J_scale'])]
    lo, hi, eff = values['limits.q_min'], values['limits.q_max'], values['limits.effort']
    L1, L2, L3 = LINK_LENGTHS
    free1, limit1 = _limit(lo[0], hi[0], eff[0], revolute=True)
    type1 = 'continuous' if free1 else 'revolute'
    _, limit2 = _limit(lo[1], hi[1], eff[1], revolute=False)
    _, limit3 = _limit(lo[2], hi[2], eff[2], revolute=False)
    # the carriage follows joint 2 over the same travel; it carries no effort of its own
    _, limit_c = _limit(lo[1], hi[1], 0.0, revolute=False)
    bx, by, bz = BASE_SIZE
    materials = ''.join(f'  <material name="{n}"><color rgba="{c}"/></material>\n'
                        for n, c in COLOURS.items())
    return (
        '<?xml version="1.0"?>\n'
        f'<!-- Generated by cylarm_sim_node.robot_description from the simulator parameters -->\n'
        f'<robot name="{ROBOT_NAME}">\n'
        f'{materials}'
        '  <link name="base_link">\n'
        + _visual(f'<box size="{_f(bx)} {_f(by)} {_f(bz)}"/>', 'grey', f'0 0 {_f(-bz / 2)}')
        + '  </link>\n'
        f'  <joint name={quoteattr(j1)} type="{type1}">\n'
        '    <parent link="base_link"/>\n    <child link="link1"/>\n'
        '    <origin xyz="0 0 0" rpy="0 0 0"/>\n    <axis xyz="0 0 1"/>\n'
        f'    {limit1}\n  </joint>\n'
        '  <link name="link1">\n'
        + _inertial(m[0], J[0], '    ', f'0 0 {_f(L1 / 2)}')
        + _visual(f'<cylinder radius="{_f(RADIUS)}" length="{_f(L1)}"/>', 'grey',
                  f'0 0 {_f(L1 / 2)}')
        + '  </link>\n'
        f'  <joint name={quoteattr(j2)} type="prismatic">\n'
        '    <parent link="link1"/>\n    <child link="link2"/>\n'
        f'    <origin xyz="0 0 {_f(L1)}" rpy="0 0 0"/>\n    <axis xyz="1 0 0"/>\n'
        f'    {limit2}\n  </joint>\n'
        '  <link name="link2">\n'
        + _inertial(m[1], J[1], '    ')
        + _visual(f'<box size="{_f(L2)} {_f(ARM_SECTION)} {_f(ARM_SECTION)}"/>', 'blue')
        + '  </link>\n'
        f'  <joint name={quoteattr(carriage_joint(j2))} type="prismatic">\n'
        '    <parent link="link2"/>\n    <child link="carriage"/>\n'
        '    <origin xyz="0 0 0" rpy="0 0 0"/>\n    <axis xyz="1 0 0"/>\n'
        f'    {limit_c}\n'
        f'    <mimic joint={quoteattr(j2)} multiplier="1.0" offset="0.0"/>\n  </joint>\n'
        '  <link name="carriage"/>\n'
        f'  <joint name={quoteattr(j3)} type="prismatic">\n'
        '    <parent link="carriage"/>\n    <child link="link3"/>\n'
        '    <origin xyz="0 0 0" rpy="0 0 0"/>\n    <axis xyz="0 0 -1"/>\n'
        f'    {limit3}\n  </joint>\n'
        '  <link name="link3">\n'
        + _inertial(m[2], J[2], '    ')
        + _visual(f'<cylinder radius="{_f(RADIUS)}" length="{_f(L3)}"/>', 'orange')
        + '  </link>\n'
        '</robot>\n')


#: Parameters the URDF depends on (besides the read-only joint names), by prefix.
PREFIXES = ('plant.', 'limits.')


def advertise(node, values: dict):
    """Publish the URDF of `values` on /robot_description, latched; returns the publisher."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = node.create_publisher(String, ROBOT_DESCRIPTION_TOPIC, qos)
    publish(pub, values)
    return pub


def publish(pub, values: dict) -> None:
    """Publish the URDF of `values` on `pub` (again after a live change of the plant or limits:
    the latched message is the one late joiners get)."""
    from std_msgs.msg import String
    pub.publish(String(data=urdf_text(values)))


if __name__ == '__main__':
    print(urdf_text(), end='')
