"""Quiet start-up of a node executable; imports nothing heavy, so it can run first."""
import os
import signal


def exit_on_signals() -> None:
    """Until node_main.run hands the signals to rclpy, Ctrl-C or SIGTERM exits 0 at once,
    without the traceback of an interrupted import."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: os._exit(0))


def default_signals() -> None:
    """The handlers rclpy expects to find (and chain to) when it installs its own."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
