"""Record topics into an MCAP bag, as `ros2 bag record` does (see bag.py for the layout).

    ros2 run cylarm_tuner record --out FILE.mcap [--topics /a /b ...] [--duration S]

Without --topics every topic seen on the graph is recorded (new ones as they appear). Each
subscription takes QoS that matches every publisher of its topic: reliable only if all of them
are reliable, transient local only if all of them are (so /robot_description's latched string is
recorded too), and a deep queue (depth 1000, or the publishers' if deeper: a recorder that falls
behind a fast publisher for a moment loses nothing). Ctrl-C, SIGTERM or the end of --duration
close the file cleanly (exit 0); a killed recorder loses at most the chunk in progress.
Bad options exit 2 with one line naming the problem, before anything is recorded.
"""
from __future__ import annotations

import argparse
import signal
import sys
import time

from .bag import BagError, BagWriter, check_output, message_class

DISCOVERY_PERIOD = 0.1  # s, how often new topics and publishers are looked for
QUEUE_DEPTH = 1000  # messages a subscription holds while the recorder is busy


def subscription_qos(offered):
    """QoS that receives from every publisher in `offered` (their rclpy QoSProfiles)."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                    for q in offered)
    depth = max([QUEUE_DEPTH] + [int(q.depth) for q in offered])
    return QoSProfile(
        depth=depth,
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
        wanted = self.topics
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.subscriptions or (wanted is not None and topic not in wanted):
                continue
            if wanted is None and topic == '/rosout':  # logs aside, as rosbag2 does by default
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


class _OneLineParser(argparse.ArgumentParser):
    """Bad options: one line naming the problem, exit 2."""

    def error(self, message):
        raise SystemExit(_fail(message))


def _parser():
    ap = _OneLineParser(prog='record', description=__doc__.splitlines()[0])
    ap.add_argument('--out', required=True, help='bag file to write (must end in .mcap)')
    ap.add_argument('--topics', nargs='+', default=None,
                    help='topics to record (default: all, as they appear)')
    ap.add_argument('--duration', type=float, default=None,
                    help='stop after this many seconds (default: until Ctrl-C / SIGTERM)')
    ap.add_argument('--overwrite', action='store_true', help='replace an existing file')
    return ap


def _fail(message: str) -> int:
    print(f'record: error: {message}', file=sys.stderr)
    return 2


def parse_args(argv):
    args = _parser().parse_args(argv)
    if args.duration is not None and not args.duration > 0:
        raise SystemExit(_fail(f'--duration must be > 0 s, got {args.duration:g}'))
    for t in args.topics or ():
        if not t.startswith('/') or ' ' in t:
            raise SystemExit(_fail(f'--topics: {t!r} is not an absolute topic name'))
    return args


def main(argv=None) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    ros_argv = sys.argv[1:] if argv is None else list(argv)
    user_argv = rclpy.utilities.remove_ros_args(['record'] + ros_argv)[1:]
    args = parse_args(user_argv)
    try:
        check_output(args.out)
        from pathlib import Path
        if Path(args.out).exists() and not args.overwrite:
            raise BagError(f'{args.out} exists (pass --overwrite to replace it)')
    except BagError as exc:
        return _fail(str(exc))

    stop = []
    rclpy.init(args=['record'] + ros_argv, signal_handler_options=SignalHandlerOptions.NO)
    # Ctrl-C and SIGTERM end the spin loop; the file is closed below, never from a handler.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    node = Node('cylarm_record')
    writer = BagWriter(args.out, custom_data={'recorder': 'cylarm_tuner record'})
    rec = Recorder(node, writer, args.topics)
    rec.start_discovery()
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    end = None if args.duration is None else time.monotonic() + args.duration
    try:
        while not stop and (end is None or time.monotonic() < end):
            ex.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        writer.close()
        n = sum(t.count for t in writer.topics.values())
        print(f'record: {n} messages on {len(writer.topics)} topics in {args.out}',
              file=sys.stderr)
        for t in rec.missing():
            print(f'record: no message on {t}; not in the bag', file=sys.stderr)
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
