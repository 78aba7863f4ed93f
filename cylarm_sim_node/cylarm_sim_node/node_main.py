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
