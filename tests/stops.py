"""Stopping executables at chosen moments: a process whose output a thread collects, the events
a moment is counted from (its own signal handler installed, a line it printed), and what a clean
stop looks like. Every wait is on the event itself, with a generous bound."""
from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from concurrent.futures import ThreadPoolExecutor

BOUND = 120.0  # s: a generous bound on any one wait, never the normal path


def handler_installed(pid: int, sig: int = signal.SIGTERM) -> bool:
    """Whether process ``pid`` catches ``sig`` (Linux: SigCgt of /proc/PID/status); True once
    it has exited (nothing left to wait for)."""
    try:
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith('SigCgt:'):
                    return bool(int(line.split()[1], 16) & (1 << (sig - 1)))
    except FileNotFoundError:
        return True
    return False


def group_alive(pgid: int) -> list[str]:
    """The processes of group ``pgid`` that are still running (zombies, which their new parent
    reaps when it likes, do not count)."""
    out = subprocess.run(['ps', '-o', 'stat=,args=', '-g', str(pgid)], capture_output=True,
                         text=True, timeout=30).stdout
    return [line.strip() for line in out.splitlines() if line.strip()[:1] not in ('', 'Z')]


class Watched:
    """``argv`` run in its own session (so that its whole process group can be signalled, as a
    terminal's Ctrl-C does), stdout and stderr merged and collected line by line."""

    def __init__(self, argv, cwd=None, env=None):
        self.proc = subprocess.Popen(argv, cwd=cwd, env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True,
                                     start_new_session=True)
        self.lines: list[str] = []
        self._new = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stdout:
            with self._new:
                self.lines.append(line.rstrip('\n'))
                self._new.notify_all()
        with self._new:
            self._new.notify_all()

    def wait_handler(self, sig: int = signal.SIGTERM):
        """Until the program has installed its own handler of ``sig`` (before that, the
        interpreter's start, the signal's default action ends it: nothing of ours runs)."""
        deadline = time.monotonic() + BOUND
        while not handler_installed(self.proc.pid, sig):
            assert time.monotonic() < deadline, 'no signal handler installed'
            time.sleep(0.002)

    def wait_line(self, needle: str) -> bool:
        """Until a line containing ``needle`` was printed (True), or the output ended (False)."""
        deadline = time.monotonic() + BOUND
        with self._new:
            while not any(needle in ln for ln in self.lines):
                if not self._reader.is_alive():
                    return False
                assert time.monotonic() < deadline, f'no line with {needle!r}: {self.lines}'
                self._new.wait(0.1)
        return True

    def send(self, sig: int, group: bool = False):
        try:
            if group:
                os.killpg(self.proc.pid, sig)
            else:
                self.proc.send_signal(sig)
        except ProcessLookupError:  # it has ended already
            pass

    def finish(self) -> tuple[int, str]:
        """Its exit status and output, once it has ended."""
        try:
            rc = self.proc.wait(timeout=BOUND)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(f'did not end within {BOUND:g} s: {self.lines}') from None
        self._reader.join(timeout=BOUND)
        return rc, '\n'.join(self.lines)

    def kill(self):
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait()


def stopped_at(argv, sig: int, delay: float, after: str | None = None, cwd=None,
               env=None) -> tuple[int, str]:
    """Run ``argv`` and, ``delay`` s after its own SIGTERM handler is installed (or after it
    printed a line containing ``after``), send ``sig``: SIGINT to its whole process group, as a
    terminal's Ctrl-C, any other to the process alone, as a job scheduler does. Its exit status
    and output."""
    proc = Watched(argv, cwd=cwd, env=env)
    try:
        proc.wait_handler()
        if after is not None:
            assert proc.wait_line(after), '\n'.join(proc.lines)
        time.sleep(delay)
        proc.send(sig, group=sig == signal.SIGINT)
        return proc.finish()
    finally:
        proc.kill()


def at_moments(run, cases, workers: int = 3) -> list:
    """``run(*case)`` for every case, ``workers`` at once (so the moments vary all the more)."""
    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(lambda case: run(*case), cases))


def no_traceback(out: str) -> bool:
    """No Python traceback, no 'Exception ignored' and no rclpy/rcl error text in ``out``."""
    return not any(w in out for w in ('Traceback', 'Exception ignored', 'Error:', 'RCLError',
                                      'Warning:', 'terminate called'))


#: `python -c` program: module argv[1] as `python -m` runs it, with the remaining arguments.
RUN_MODULE = ('import runpy, sys\nsys.argv = sys.argv[1:]\n'
              "runpy.run_module(sys.argv[0], run_name='__main__', alter_sys=True)\n")

#: `python -c` program: runs module argv[1] as RUN_MODULE does, and prints at exit how many
#: times LLVM called back into Numba (a ctypes callback: a module's machine code compiled or
#: taken from the cache) while exits.NotedStop.raising() was in force.
#: A signal that arrives while LLVM works is handled in that callback, where the
#: KeyboardInterrupt raising() raises is printed and lost: a tool must load its kernels before.
LLVM_CALLBACKS_IN_RAISING = r'''
import atexit, sys
from contextlib import contextmanager
from numba.core import codegen
from cylarm_common import exits
inside, calls = [False], []
def counted(hook):
    def wrapper(cls, *args):
        if inside[0]:
            calls.append(hook.__name__)
        return hook(cls, *args)
    return classmethod(wrapper)
for name in ('_object_compiled_hook', '_object_getbuffer_hook'):
    setattr(codegen.CPUCodeLibrary, name, counted(getattr(codegen.CPUCodeLibrary, name).__func__))
raising = exits.NotedStop.raising
@contextmanager
def watched(self):
    with raising(self):
        inside[0] = True
        try:
            yield
        finally:
            inside[0] = False
exits.NotedStop.raising = watched
atexit.register(lambda: print(f'LLVM callbacks within raising(): {len(calls)}', file=sys.stderr))
''' + RUN_MODULE
