"""The one way the tuner runs work in parallel: tasks on a Dask distributed cluster.

``Engine()`` starts an embedded ``distributed.LocalCluster`` on this machine (worker processes,
one thread each: the episodes are NumPy code that holds the GIL, so threads would not run side
by side; the workers are started by Dask's default spawn method, so no forked OpenMP runtime
is inherited) and closes it at the end. ``Engine('tcp://host:8786')`` runs on an existing
cluster (a ``dask scheduler`` with ``dask worker tcp://host:8786`` processes on any machines
that have this package installed) and leaves it running.

Tasks are plain functions of plain arguments; results come back to this process, which alone
writes files, so a remote worker needs no shared file system and a result never depends on
where it ran. A worker that dies mid-task costs that task only: the scheduler reruns it on
another worker (Dask's ``distributed.scheduler.allowed-failures`` deaths per task, 3 by
default, before it gives up on that task).
"""
from __future__ import annotations

import logging
import os
import uuid
from typing import Any, Callable, Iterator

DEFAULT_WORKERS = min(2, os.cpu_count() or 1)


class SchedulerUnreachable(ConnectionError):
    """The scheduler address is malformed or nobody answers there."""


class Engine:
    """A Dask client on an embedded local cluster (no address) or on ``scheduler``."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None,
                 connect_timeout: float = 10.0):
        from distributed import Client, LocalCluster

        self.address = scheduler
        self.cluster = None
        if scheduler is None:
            n = DEFAULT_WORKERS if workers is None else max(1, int(workers))
            # silence_logs: a stop cancels running tasks, which Dask reports as warnings;
            # the scheduler's HTTP endpoint on a free port, so that campaigns never collide
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                        dashboard_address=':0', silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(scheduler, timeout=connect_timeout)
            except (OSError, ValueError, TypeError) as exc:  # bad address, nobody listening
                raise SchedulerUnreachable(str(exc)) from None

    @property
    def where(self) -> str:
        n = len(self.client.scheduler_info().get('workers', {}))
        kind = 'embedded local cluster' if self.cluster is not None else f'cluster {self.address}'
        return f"{kind}, {n} worker{'s' if n != 1 else ''}"

    def running(self) -> int:
        """Tasks a worker is computing right now: those the scheduler has handed to workers,
        at most one per worker thread (a worker may hold one more in its queue)."""
        try:
            workers = self.client.scheduler_info().get('workers', {})
            threads = sum(int(w.get('nthreads', 1)) for w in workers.values())
            return min(threads, sum(len(v) for v in self.client.processing().values()))
        except Exception:  # a progress figure must never stop the work
            return 0

    def map(self, fn: Callable, tasks: dict[str, tuple]) -> Iterator[tuple[str, Any]]:
        """Run ``fn(*args)`` for every ``key: args`` of ``tasks``; yield (key, result) as each
        finishes (in completion order). An exception of a task is raised here."""
        from distributed import as_completed

        run = uuid.uuid4().hex[:8]  # a scheduler may still remember keys of an earlier run
        futures = {self.client.submit(fn, *args, key=f'{key}-{run}'): key
                   for key, args in tasks.items()}
        try:
            for fut in as_completed(list(futures)):
                yield futures[fut], fut.result()
        finally:
            for fut in futures:
                fut.cancel()

    def close(self):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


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
