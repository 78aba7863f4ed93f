"""Dask clusters of separate processes, for the tests and the benchmarks (bench/)."""
from __future__ import annotations

import os


class SeparateProcesses:
    """A cluster of separate processes on this machine, started with Dask's own commands
    (``dask scheduler`` and ``dask worker ADDRESS``, as on other machines), for tests and
    benchmarks: ``with SeparateProcesses(2) as address: Engine(address) ...``."""

    def __init__(self, workers: int = 2, log_dir=None, start_timeout: float = 90.0):
        self.workers, self.log_dir, self.start_timeout = workers, log_dir, start_timeout
        self.procs = []
        self.address = None

    def _spawn(self, args, name):
        import subprocess
        log = subprocess.DEVNULL if self.log_dir is None else open(
            os.path.join(self.log_dir, f'{name}.log'), 'w')
        self.procs.append(subprocess.Popen([self._dask()] + args, stdout=log,
                                           stderr=subprocess.STDOUT))

    @staticmethod
    def _dask() -> str:
        import shutil
        import sys
        exe = shutil.which('dask', path=os.path.dirname(sys.executable)) or shutil.which('dask')
        if exe is None:
            raise FileNotFoundError('the dask command (package distributed) is not installed')
        return exe

    def __enter__(self) -> str:
        import socket
        import time

        from distributed import Client
        with socket.socket() as s:
            s.bind(('127.0.0.1', 0))
            port = s.getsockname()[1]
        self.address = f'tcp://127.0.0.1:{port}'
        try:
            self._spawn(['scheduler', '--host', '127.0.0.1', '--port', str(port),
                         '--no-dashboard', '--dashboard-address', ':0'], 'scheduler')
            for k in range(self.workers):
                self._spawn(['worker', self.address, '--nthreads', '1', '--nworkers', '1',
                             '--no-dashboard', '--name', f'w{k}'], f'worker{k}')
            deadline = time.monotonic() + self.start_timeout
            while True:
                try:
                    with Client(self.address, timeout=5) as c:
                        if self.workers:
                            c.wait_for_workers(self.workers,
                                               timeout=max(1.0, deadline - time.monotonic()))
                    return self.address
                except OSError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.5)
        except BaseException:
            self.__exit__()
            raise

    def __exit__(self, *exc):
        import subprocess
        import time

        from distributed import Client
        try:  # the cluster's own shutdown (scheduler and workers) is faster than SIGTERMs
            with Client(self.address, timeout=5) as c:
                c.shutdown()
        except Exception:
            pass
        deadline = time.monotonic() + 5
        for p in self.procs[::-1]:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.terminate()  # e.g. workers whose scheduler is gone
        for p in self.procs[::-1]:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self.procs = []
