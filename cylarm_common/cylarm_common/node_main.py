"""The `main` of a cylarm node executable: spin until Ctrl-C or SIGTERM (exit 0), exit 2 with
one line naming the problem on a configuration or argument error, never a traceback (exit
statuses: cylarm_common.exits, README "Exit status")."""
from __future__ import annotations

import gc
import re
import sys
import time

import rclpy
import yaml
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions, install_signal_handlers

from .exits import EXIT_BAD_INPUT, EXIT_OK, NotedStop

CONFIG_ERROR = EXIT_BAD_INPUT
#: What a bad -p value or parameter file raises while the node is built.
CONFIG_ERRORS = (ValueError, ParameterException)


def _params_file_problem(args) -> str | None:
    """Why a --params-file of `args` cannot be loaded (checked before rcl prints its own)."""
    args = list(sys.argv if args is None else args)
    for i, arg in enumerate(args):
        if arg == '--params-file':
            if i + 1 == len(args):
                return '--params-file needs a file name'
            path = args[i + 1]
            try:
                with open(path) as f:
                    doc = yaml.safe_load(f)
            except (OSError, yaml.YAMLError) as exc:
                return f'--params-file {path}: {" ".join(str(exc).split())}'
            if not isinstance(doc, dict):
                return f'--params-file {path}: not a ROS parameter file (no node sections)'
    return None


def one_line(exc) -> str:
    """An rcl error without its source locations, on one line."""
    return ' '.join(re.sub(r', at /\S+:\d+', '', str(exc)).split())


def _shut_down_soon(wait: float = 2.0) -> bool:
    """True once rclpy's default context is shut down, waiting up to `wait` s for it."""
    deadline = time.monotonic() + wait
    while rclpy.ok():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def settle_heap() -> None:
    """Collect once, then move every object start-up left alive into the permanent generation.

    Python's full (generation 2) collection walks every tracked object in the process, and a
    node's imports (numba, numpy, rclpy) leave over a hundred thousand of them: when such a
    collection came due in a running loop it stopped the node for several periods of a 100 Hz
    loop (README, "Where a real-time period was lost"). Frozen objects are skipped by every later
    collection, which then walks only what the running node allocates. Called once the node is
    built, before it spins: the collection here is the last to walk what start-up built.
    """
    gc.collect()
    gc.freeze()


def run(make_node, name: str, config_errors: tuple = CONFIG_ERRORS, args=None) -> int:
    """Build the node with `make_node()`, spin it, shut down cleanly; the exit status.

    A configuration error (an unreadable parameter file, bad arguments, an invalid -p value or
    parameter file entry) is printed on one line with the node's name and gives status 2;
    Ctrl-C, SIGTERM and an external shutdown give 0, also when they land in a callback.

    The signals are noted (exits.NotedStop), and raise one KeyboardInterrupt only while the
    node spins (at once, if one came during the start): a KeyboardInterrupt in rclpy's start or
    in the building of an executor or node leaves half-made objects whose finalisers complain.
    rclpy's own handlers, which wake the executor and shut the context down before they chain
    to ours, are installed once the node is built: during the build, a context shut down under
    the half-made node makes rclpy warn. The shut-down afterwards is not interrupted again.
    """
    problem = _params_file_problem(args)
    if problem is not None:
        print(f'{name}: {problem}', file=sys.stderr, flush=True)
        return CONFIG_ERROR
    node = None
    status = EXIT_OK
    with NotedStop() as stop:
        try:
            try:
                rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
            except RuntimeError as exc:  # rclpy's RCLError: arguments rcl cannot parse
                print(f'{name}: {one_line(exc)}', file=sys.stderr, flush=True)
                return CONFIG_ERROR
            executor = SingleThreadedExecutor()
            node = make_node()
            executor.add_node(node)
            settle_heap()
            install_signal_handlers(SignalHandlerOptions.ALL)
            with stop.raising():
                executor.spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except config_errors as exc:
            print(f'{name}: {one_line(exc)}', file=sys.stderr, flush=True)
            status = CONFIG_ERROR
        except RuntimeError:
            # A signal landing inside rclpy's C++ code surfaces as RuntimeError (RCLError on a
            # context being shut down, or pybind11 failing on the pending KeyboardInterrupt);
            # rclpy's signal handler thread then shuts the context down. Anything else is a
            # bug.
            if not _shut_down_soon():
                raise
        finally:
            try:
                if node is not None:
                    node.destroy_node()
                rclpy.try_shutdown()
            except RuntimeError:  # shut down in between by rclpy's signal handler
                pass
    return status


# rclpy gives every publisher and subscription default QoS-event handlers, and its executor
# walks all of them on every wake-up: that walk, not the control math, bounds the lock-step
# rate. The loop's endpoints keep one handler, the one a user needs: a QoS mismatch warning.
def publisher_events():
    """No QoS-event handlers: the loop's subscribers report a mismatch."""
    from rclpy.event_handler import PublisherEventCallbacks
    return PublisherEventCallbacks(use_default_callbacks=False)


def subscription_events(node, topic: str):
    """Only the incompatible-QoS handler, with a warning that names the topic."""
    from rclpy.event_handler import SubscriptionEventCallbacks

    def incompatible(event):
        node.get_logger().warning(
            f'{topic}: a publisher offers a QoS incompatible with this subscription '
            f'(policy {event.last_policy_kind}); no messages will arrive from it')
    return SubscriptionEventCallbacks(incompatible_qos=incompatible, use_default_callbacks=False)
