"""Record topics into an MCAP bag, as `ros2 bag record` does (see bag.py for the layout).

    ros2 run cylarm_tuner record --out FILE.mcap [--topics /a /b ...] [--duration S]

Without --topics every topic seen on the graph is recorded (new ones as they appear). Each
subscription takes QoS that matches every publisher of its topic: reliable only if all of them
are reliable, transient local only if all of them are (so /robot_description's latched string is
recorded too), and, when reliable, KEEP_ALL history: a recorder that falls behind a fast
publisher, however far, drops nothing it was sent (docs/design.md §10; best effort: depth 1000,
or the publishers' if deeper). Ctrl-C, SIGTERM (at any moment) or the
end of --duration (counted once every named topic has sent a message) close the file cleanly
(exit 0); a killed recorder loses at most the chunk in progress. A file that cannot take more
(disk full) ends the recording with one line and exit 1; its complete chunks stay readable.
Bad options exit 2 with one line naming the problem, before anything is recorded.
"""
from __future__ import annotations

if __name__ == '__main__':  # an executable: a signal during the imports ends it at once
    from cylarm_common.exits import exit_on_signals
    exit_on_signals('record: interrupted while starting; nothing recorded')

import math
import sys
import time
from pathlib import Path

from ..bag import BagError, BagWriter, check_output
from ..cli import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, OneLineParser, on_signals
from .recorder import Recorder

#: s: --duration counts from the moment every named topic has sent a message, or this long
#: after the first message if one never does (after the start if no message comes at all).
START_LIMIT = 10.0



def _parser():
    ap = OneLineParser(prog='record', description=__doc__.splitlines()[0],
                       epilog='Exit status: 0 done or interrupted (the bag is closed), 1 the '
                              'bag could not be written to the end (its complete chunks stay '
                              'readable), 2 bad options.')
    ap.add_argument('--out', required=True, help='bag file to write (must end in .mcap)')
    ap.add_argument('--topics', nargs='+', default=None,
                    help='topics to record (default: all, as they appear)')
    ap.add_argument('--duration', type=float, default=None,
                    help='stop this many seconds after every named topic has sent its first '
                         f'message (at most {START_LIMIT:g} s after the first message of any, '
                         'or after the start if none comes; default: until Ctrl-C / SIGTERM)')
    ap.add_argument('--overwrite', action='store_true', help='replace an existing file')
    return ap


def _fail(message: str, status: int = EXIT_BAD_INPUT) -> int:
    print(f'record: error: {message}', file=sys.stderr)
    return status


def parse_args(argv):
    args = _parser().parse_args(argv)
    if args.duration is not None and not 0 < args.duration < math.inf:
        raise SystemExit(_fail(f'--duration must be a finite number > 0 s, got '
                               f'{args.duration:g}'))
    for t in args.topics or ():
        if not t.startswith('/') or ' ' in t:
            raise SystemExit(_fail(f'--topics: {t!r} is not an absolute topic name'))
    return args


def _open(args) -> BagWriter:
    """The bag, created now: opening the file is the test that it can be written."""
    check_output(args.out)
    if Path(args.out).exists() and not args.overwrite:
        raise BagError(f'{args.out} exists (pass --overwrite to replace it)')
    return BagWriter(args.out, custom_data={'recorder': 'cylarm_tuner record'})


def _summary(writer: BagWriter, rec) -> str:
    n = sum(t.count for t in writer.topics.values())
    line = f'record: {n} messages on {len(writer.topics)} topics in {writer.path}'
    missing = [] if rec is None else rec.missing()
    if missing:
        line += f"; no message on {', '.join(missing)} (not in the bag)"
    return line


def main(argv=None) -> int:
    """Exit status: 0 done or interrupted, 1 the bag could not be written, 2 bad options."""
    # From here on Ctrl-C and SIGTERM only ask to stop: the loop ends, the bag is closed.
    stop = []
    on_signals(lambda signum, _frame: stop.append(signum))
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from cylarm_common.node_main import one_line

    ros_argv = sys.argv[1:] if argv is None else list(argv)
    try:
        user_argv = rclpy.utilities.remove_ros_args(['record'] + ros_argv)[1:]
    except RuntimeError as exc:  # rcl cannot parse the --ros-args
        return _fail(one_line(exc))
    args = parse_args(user_argv)
    try:
        writer = _open(args)
    except BagError as exc:
        return _fail(str(exc))
    try:
        rclpy.init(args=['record'] + ros_argv, signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as exc:  # rcl refused what it was given: nothing was recorded
        writer.close()
        writer.path.unlink(missing_ok=True)
        return _fail(one_line(exc))
    failure = node = ex = rec = None
    try:
        node = Node('cylarm_record')
        rec = Recorder(node, writer, args.topics)
        rec.start_discovery()
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        since = time.monotonic()  # the start, then the first message
        first = end = None
        while not stop and (end is None or time.monotonic() < end):
            ex.spin_once(timeout_sec=0.05)
            if end is None and args.duration is not None:
                # Topics are matched one by one, up to seconds apart: the duration counts
                # once every named topic is flowing, or START_LIMIT s after the first
                # message (after the start, if none comes).
                now = time.monotonic()
                if writer.topics and first is None:
                    first = since = now
                if (first is not None and not rec.missing()) or now - since > START_LIMIT:
                    end = now + args.duration
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except BagError as exc:  # the file cannot take more (disk full, file size limit)
        failure = exc
    finally:
        try:
            writer.close()
        except BagError as exc:
            failure = failure or exc
        if ex is not None:
            ex.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    if failure is not None:
        return _fail(f'{failure}; {_summary(writer, rec)[len("record: "):]}', EXIT_FAILED)
    print(_summary(writer, rec), file=sys.stderr)
    return EXIT_OK


if __name__ == '__main__':
    from cylarm_common.exits import run_main
    run_main(main)
