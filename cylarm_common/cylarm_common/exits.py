"""How every cylarm executable ends: its exit statuses (README, "Exit status") and Ctrl-C or
SIGTERM noted rather than raised, so that a stop lands where the program can end cleanly.

Imports nothing heavy: an executable uses it before its own imports.
"""
from __future__ import annotations

import atexit
import ctypes
import os
import signal
import sys
from contextlib import contextmanager
from typing import NoReturn

EXIT_OK = 0  # done, or stopped by Ctrl-C / SIGTERM with the finished work kept
EXIT_FAILED = 1  # a run that failed (a lost cluster, a node that died): what is done is kept
EXIT_BAD_INPUT = 2  # an option, file or address that cannot be used: one line naming it
EXIT_PUSH_FAILED = 3  # a parameter set the live node did not take (the file is written)

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def exit_on_signals(message: str | None = None) -> None:
    """Until the program installs its own handlers, Ctrl-C or SIGTERM ends it at once with
    status 0 (and ``message`` on stderr), without the traceback of an interrupted import.

    For the first lines of an executable: nothing has been written yet, so nothing is lost.
    A signal the parent ignores (a background job of a shell, nohup) stays ignored.
    """
    def stop(signum, frame):
        if message:
            os.write(2, (message + '\n').encode())
        os._exit(EXIT_OK)
    for sig in STOP_SIGNALS:
        if signal.getsignal(sig) != signal.SIG_IGN:
            signal.signal(sig, stop)


def end(status: int) -> NoReturn:
    """Exit with ``status``, whatever comes while the process exits.

    The run is over, so a signal now has nothing left to stop: it ends the process at once with
    ``status``. The exit functions run (the libraries' and the program's: a cluster's, logging's,
    the loop threads'), then the process ends with os._exit(status), without the interpreter's
    own teardown: CPython ends a program with SIGINT (130) when a KeyboardInterrupt ever left
    code that an extension ran through its C API, even one the program then caught (a Ctrl-C
    during tune's first episode, now and then), and after its exit functions it puts the
    default actions back, so that a signal while it tears its modules down ends a finished
    program with 130 or 143."""
    def now(signum, frame):
        _flush()
        os._exit(status)
    for sig in STOP_SIGNALS:
        signal.signal(sig, now)
    try:
        atexit._run_exitfuncs()
    finally:
        _flush()
        os._exit(status)


def run_main(main) -> NoReturn:
    """An executable's last line: the status main() returns (or its SystemExit carries, as
    argparse's) through end(), so that a signal after the work is done cannot change it."""
    try:
        status = main()
    except SystemExit as exc:
        status = exc.code
    if status is None:
        status = EXIT_OK
    elif not isinstance(status, int):  # SystemExit('message'): as the interpreter does
        print(status, file=sys.stderr)
        status = EXIT_FAILED
    end(status)


def _flush():
    """Python's standard streams and C's (rcl writes its log lines through C stdio)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, RuntimeError, ValueError, AttributeError):  # closed, mid-write, None
            pass
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


class NotedStop:
    """Ctrl-C and SIGTERM set ``signum`` and raise nothing, while installed (a context
    manager, main thread only; the handlers found are put back on exit); within ``raising()``
    the first one raises KeyboardInterrupt.

    Noted, a signal never lands inside a library that a KeyboardInterrupt would leave broken
    (Dask's client, rclpy) or in the middle of writing a file: the program looks at
    ``requested`` where it can stop cleanly. The handler only assigns attributes: it takes no
    lock, so it cannot deadlock the thread it lands in.
    """

    def __init__(self):
        self.signum: int | None = None
        self._raise = False
        self._previous = None

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def _note(self, signum, frame):
        self.signum = signum
        if self._raise:
            self._raise = False  # one KeyboardInterrupt: the unwinding is not interrupted again
            raise KeyboardInterrupt

    @contextmanager
    def raising(self):
        """Within, the first signal (or one noted before) raises KeyboardInterrupt: for
        computations that stop by that exception and leave nothing half done (NumPy episodes,
        the WOA loop). At most one is raised, so the caller's except clause runs in peace."""
        self._raise = True
        try:
            if self.requested:
                self._raise = False
                raise KeyboardInterrupt
            yield
        finally:
            self._raise = False

    def __enter__(self) -> 'NotedStop':
        self._previous = {sig: signal.signal(sig, self._note) for sig in STOP_SIGNALS}
        return self

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


@contextmanager
def noted(stop: NotedStop | None = None):
    """`stop`, the caller's NotedStop, when there is one (it holds the signals already, and
    hears of a signal that comes while the block runs), else a NotedStop of the block's own."""
    if stop is not None:
        yield stop
        return
    with NotedStop() as own:
        yield own
