"""What the tools' command lines share: one-line argument errors and a quiet end when the
reader of their output goes away. Imports nothing heavy, so an executable can use it first."""
from __future__ import annotations

import argparse
import math
import os
import signal
import sys

from cylarm_common.exits import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK  # noqa: F401 (README, "Exit status")

#: A tool whose reader went away ends as one killed by SIGPIPE does.
EXIT_BROKEN_PIPE = 128 + int(signal.SIGPIPE)


class OneLineParser(argparse.ArgumentParser):
    """An argument error is one line naming the problem, exit status 2 (not the usage); with
    ``see_help`` the line ends by pointing at ``--help`` (tune, campaign, report)."""

    def __init__(self, *args, see_help: bool = False, **kwargs):
        super().__init__(*args, **kwargs)
        self.see_help = see_help

    def error(self, message):
        hint = f' (see {self.prog} --help)' if self.see_help else ''
        self.exit(EXIT_BAD_INPUT, f'{self.prog}: error: {message}{hint}\n')


def positive_seconds(text: str) -> float:
    """An argparse type: a finite time > 0 in seconds (a timeout: nan, inf or <= 0 would wait
    for ever or not at all)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number of seconds') from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f'{text} s: a timeout must be finite and > 0')
    return v


def finite_at_least(lower: float = -math.inf):
    """An argparse type: a finite number >= `lower` (nan and inf are refused)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
        if not (math.isfinite(value) and value >= lower):
            bound = f' >= {lower:g}' if math.isfinite(lower) else ''
            raise argparse.ArgumentTypeError(f'{text!r} is not a finite number{bound}')
        return value
    return parse


def broken_pipe() -> int:
    """After a BrokenPipeError on stdout: point stdout at /dev/null, so that the interpreter's
    last flush does not fail too, and give the status of a tool ended by SIGPIPE."""
    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return EXIT_BROKEN_PIPE


def on_signals(handler) -> None:
    """`handler` for Ctrl-C (SIGINT) and SIGTERM, except where the signal is ignored (a job
    started in the background by a shell, nohup): that stays as the parent meant it."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(sig) != signal.SIG_IGN:
            signal.signal(sig, handler)
