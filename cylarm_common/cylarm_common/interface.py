"""The interface both nodes, the tuner and bench/ share: topic names, QoS, joint names and the
lock-step correlation tag. msgs_docs/README.md documents each of them.
"""
from __future__ import annotations

from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

STATE_TOPIC = '/joint_states'
COMMAND_TOPIC = '/effort_controller/commands'
CLOCK_TOPIC = '/clock'
DIAGNOSTICS_TOPIC = '/diagnostics'
#: The controller's ~/status under its node name (cylarm_controller_node.schema.NODE_NAME).
STATUS_TOPIC = '/cylarm_controller/status'
#: The simulator's URDF (latched: robot_state_publisher's convention).
ROBOT_DESCRIPTION_TOPIC = '/robot_description'
#: ROS's own topics that every node publishes (the recorder and the parameter CLI meet them).
PARAMETER_EVENTS_TOPIC = '/parameter_events'
ROSOUT_TOPIC = '/rosout'
DEFAULT_JOINTS = ('joint1', 'joint2', 'joint3')
#: Reliable: in lock-step a lost state or command would stall the loop. The loop's
#: subscriptions keep 10 messages (a peer wants the newest state or command, not a backlog).
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: The loop's publishers keep their last 1000 messages for retransmission: a reliable
#: subscriber whose process stalls (a recorder on a loaded machine) gets what it missed when it
#: resumes, if it was not more than 1000 messages behind. KEEP_LAST never blocks a publisher.
#: (docs/design.md §10)
PUBLISH_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
#: The lock-step simulator's states: kept until every reliable subscriber has them. Lock-step
#: has no deadline to miss, and a state lost to a recorder is lost to the episode's record.
LOCKSTEP_STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                                reliability=ReliabilityPolicy.RELIABLE)
#: Subscriptions that must keep every message while the subscriber is busy (recorders): a
#: KEEP_LAST queue of any depth drops the oldest once a fast loop gets that far ahead.
RECORDING_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                           reliability=ReliabilityPolicy.RELIABLE)

#: A command answering the state stamped `ns` nanoseconds carries layout.dim[0].label
#: 'answers_stamp_ns=<ns>' (msgs_docs/README.md, "Lock-step correlation"); the controller's
#: status carries the same label in its last dimension (layout.dim[2]).
ANSWER_TAG = 'answers_stamp_ns='


def stamp_ns(stamp) -> int:
    """A builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def answer_label(ns: int) -> str:
    return f'{ANSWER_TAG}{ns}'


def answered_stamp(label: str | None) -> int | None:
    """The state stamp (ns) a command's first dimension label says it answers (label None: the
    command has no dimension); None if untagged, -1 if the tag is malformed (it then answers no
    state)."""
    if label is None or not label.startswith(ANSWER_TAG):
        return None
    try:
        return int(label[len(ANSWER_TAG):])
    except ValueError:
        return -1


def tagged_stamp(dims) -> int | None:
    """The state stamp (ns) the first answer-tagged dimension of a layout names (a command's
    dim[0], a status's dim[2]); None if no dimension is tagged, -1 if the tag is malformed."""
    for d in dims:
        if d.label.startswith(ANSWER_TAG):
            return answered_stamp(d.label)
    return None
