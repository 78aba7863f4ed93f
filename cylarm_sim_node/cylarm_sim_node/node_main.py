"""The `main` of a cylarm node executable: spin until Ctrl-C, exit 2 on a configuration error."""
from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor


def run(make_node, name: str, config_errors: tuple = (ValueError,), args=None) -> int:
    """Build the node with `make_node()`, spin it, shut down cleanly; the exit status.

    A configuration error (an invalid parameter file or -p value) is printed with the node's
    name and gives status 2; Ctrl-C and an external shutdown give 0.
    """
    rclpy.init(args=args)
    node = None
    try:
        # The executor first: a Ctrl-C while it is being built leaves a half-made object whose
        # finaliser complains; once the node has logged its start line, Ctrl-C lands in spin.
        executor = SingleThreadedExecutor()
        node = make_node()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except config_errors as exc:
        print(f'{name}: {exc}', flush=True)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        try:
            rclpy.try_shutdown()
        except RuntimeError:  # rclpy's SIGINT handler shut the context down in between
            pass
    return 0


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
