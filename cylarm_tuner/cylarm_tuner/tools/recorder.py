"""Recording topics into a bag as ``ros2 bag record`` does: a subscription per topic with QoS
that matches every publisher of it (reliable and KEEP_ALL only if they all are reliable,
transient local only if they all are), every message written as received (bag.BagWriter).
The record executable (record.py) and the main job (closed_loop) record with it.
"""
from __future__ import annotations

import time

from ..bag import BagError, BagWriter, message_class

DISCOVERY_PERIOD = 0.1  # s, how often new topics and publishers are looked for


QUEUE_DEPTH = 1000  # messages a subscription holds while the recorder is busy


def subscription_qos(offered):
    """QoS that receives from every publisher in `offered` (their rclpy QoSProfiles)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                    for q in offered)
    depth = max([QUEUE_DEPTH] + [int(q.depth) for q in offered])
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if reliable else HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class Recorder:
    """Subscribes to topics on `node` and writes every message, as received, to `writer`.

    `topics=None` records every topic that appears; otherwise those named, each once it has a
    publisher (its type and QoS come from the graph): call `discover()` periodically
    (`start_discovery` makes a timer for it). `subscribe(topic, type, qos)` subscribes at once
    to a topic whose type is known, before any publisher exists (so no message is missed).
    A topic's channel is written at its first message, with the QoS its publishers offer then.
    """

    def __init__(self, node, writer: BagWriter, topics=None, clock=time.time_ns, log=True):
        self.node = node
        self._log = log
        self.writer = writer
        self.topics = None if topics is None else list(topics)
        self.subscriptions = {}
        self._types = {}
        self._clock = clock

    def start_discovery(self, period: float = DISCOVERY_PERIOD):
        from rclpy.clock import Clock, ClockType
        self.discover()
        return self.node.create_timer(period, self.discover,
                                      clock=Clock(clock_type=ClockType.STEADY_TIME))

    def discover(self):
        from cylarm_common.interface import ROSOUT_TOPIC  # imports rclpy: not for --help
        wanted = self.topics
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.subscriptions or (wanted is not None and topic not in wanted):
                continue
            if wanted is None and topic == ROSOUT_TOPIC:  # logs aside, as rosbag2 does by default
                continue
            offered = [i.qos_profile for i in self.node.get_publishers_info_by_topic(topic)]
            if offered:
                self.subscribe(topic, types[0], subscription_qos(offered))

    def subscribe(self, topic: str, type_name: str, qos, also=None):
        """Record `topic` from now on; `also(data)` (optional) sees each message's bytes after
        they are written."""
        try:
            cls = message_class(type_name)
        except BagError as exc:
            self.node.get_logger().warning(f'{topic}: not recorded ({exc})')
            return None
        self._types[topic] = type_name
        self.subscriptions[topic] = self.node.create_subscription(
            cls, topic, lambda data, t=topic: self._on_message(t, data, also), qos, raw=True)
        if self._log:
            self.node.get_logger().info(f'recording {topic} ({type_name})')
        return self.subscriptions[topic]

    def _on_message(self, topic, data: bytes, also=None):
        now = self._clock()
        if topic not in self.writer.topics:
            infos = self.node.get_publishers_info_by_topic(topic)
            self.writer.add_topic(topic, self._types[topic], [i.qos_profile for i in infos],
                                  str(infos[0].topic_type_hash) if infos else '')
        self.writer.write(topic, data, now)
        if also is not None:
            also(data)

    def missing(self) -> list[str]:
        return [] if self.topics is None else [t for t in self.topics
                                               if t not in self.writer.topics]
