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

The caller's Ctrl-C never reaches the embedded cluster's workers (they are started with SIGINT
blocked), ``map`` stops at the caller's ``stop()`` instead of by an exception inside Dask, and
every wait on the other processes is bounded (``Engine``'s docstring).
"""
from __future__ import annotations

import logging
import os
import signal
import time
import uuid
from typing import Any, Callable, Iterator

DEFAULT_WORKERS = min(2, os.cpu_count() or 1)
CONNECT_TIMEOUT = 10.0  # s: a scheduler answers within this, or it is not one
NO_WORKER_TIMEOUT = 60.0  # s a cluster may be without any worker before it counts as lost
START_TIMEOUT = 120.0  # s for the embedded cluster's worker processes to start (2 loaded cores)
POLL = 0.1  # s between looks at the caller's stop() while tasks run


class SchedulerUnreachable(ConnectionError):
    """The scheduler address is malformed or no Dask scheduler answers there."""


class Stopped(Exception):
    """The caller's ``stop()`` became true while tasks were still to finish."""


class ClusterFailed(ConnectionError):
    """The embedded cluster did not start, or a cluster stopped answering or has had no worker
    for too long mid-map: str() says which, as a sentence."""


def handshake(address: str, timeout: float = CONNECT_TIMEOUT, stop=lambda: False):
    """Connect to ``address`` and complete Dask's handshake within ``timeout`` s, or raise
    SchedulerUnreachable (ValueError for a malformed address); Stopped as soon as ``stop()``
    is true (looked at every 0.1 s).

    distributed's ``connect`` bounds the TCP connection but then waits without end for the
    peer's handshake, so a port that accepts and stays silent (an HTTP server, any other
    program) would hang ``Client()`` for ever: this first contact is bounded as a whole."""
    import asyncio

    from distributed.comm import connect

    async def attempt():
        task = asyncio.ensure_future(asyncio.wait_for(connect(address, timeout=timeout),
                                                      timeout))
        while not task.done():
            await asyncio.wait({task}, timeout=0.1)
            if stop() and not task.done():
                task.cancel()
                raise Stopped
        task.result().abort()

    try:
        asyncio.run(attempt())
    except (OSError, asyncio.TimeoutError):  # refused, reset, silent: nobody answered
        raise SchedulerUnreachable(f'no Dask scheduler answered at {address} within '
                                   f'{timeout:g} s') from None


#: Attempts at a client's connection to a shared scheduler (see _client).
CONNECT_ATTEMPTS = 5
CONNECT_PAUSE = 0.1  # s before the second attempt, doubled before each further one (_client)


def _client(scheduler: str, timeout: float):
    """A Client of ``scheduler``, connected again when distributed's own handshake fails.

    The client asserts that the scheduler's first batch of messages is its "stream-start"
    alone, but the scheduler sends a client's messages in batches 2 ms apart and broadcasts
    some to every client: when any other client of a shared cluster cancels futures ("cancelled-
    keys", a stopped campaign does) within those 2 ms, the new client's first batch holds both
    and Client() raises AssertionError (reproduced with a client cancelling in a loop: 2 of 40
    connections). The connection is then made again, after closing the client that failed,
    and after a pause that doubles from CONNECT_PAUSE: a stopped campaign's cancellations can
    come as a burst (a clean-clone run saw five immediate attempts fail in a row)."""
    for attempt in range(CONNECT_ATTEMPTS):
        try:
            return _closing_client_class()(scheduler, timeout=timeout)
        except AssertionError:
            if attempt == CONNECT_ATTEMPTS - 1:
                raise SchedulerUnreachable(
                    f'the scheduler at {scheduler} did not complete the handshake of Dask '
                    f'in {CONNECT_ATTEMPTS} attempts') from None
            time.sleep(CONNECT_PAUSE * 2 ** attempt)


def _closing_client_class():
    """distributed's Client, closing itself when its start fails. Left to the garbage
    collector, a half-started client is closed by its __del__ at any later moment, in any
    thread: collected in the thread a new client's loop runner was starting, it waited for the
    runner's lock, which the new client held while it waited for that thread (a deadlock of the
    test with a client cancelling in a loop, seen once in a clean-clone run)."""
    from distributed import Client

    class ClosingClient(Client):
        def start(self, **kwargs):
            try:
                return super().start(**kwargs)
            except AssertionError:
                self.close()
                raise
    return ClosingClient


class Engine:
    """A Dask client on an embedded local cluster (no address) or on ``scheduler``.

    Every wait on the other processes is bounded: START_TIMEOUT for the embedded cluster's
    workers to start, ``connect_timeout`` (s) for the first answer of ``scheduler``, for the
    scheduler's answers while ``map`` waits for results and for closing; ``no_worker_timeout``
    (s) for a cluster left without any worker (a task takes as long as it takes: it is not
    bounded)."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None,
                 connect_timeout: float = CONNECT_TIMEOUT,
                 no_worker_timeout: float = NO_WORKER_TIMEOUT, stop=lambda: False):
        from distributed import Client, LocalCluster

        self.address = scheduler
        self.cluster = None
        self.timeout, self.no_worker_timeout = connect_timeout, no_worker_timeout
        if scheduler is None:
            n = DEFAULT_WORKERS if workers is None else max(1, int(workers))
            # The worker processes inherit the signal mask of Dask's threads that start them,
            # and those threads the mask of this one: with SIGINT blocked while the cluster is
            # built, a terminal's Ctrl-C, which goes to the whole process group, reaches this
            # process only (which stops and closes its workers), never a worker mid-import or
            # mid-task. This thread gets its mask back at once; a signal that came in between
            # is delivered then. multiprocessing's resource tracker is started first: started
            # later, from a Dask thread, it would unblock SIGINT in that thread.
            from multiprocessing import resource_tracker
            resource_tracker.ensure_running()
            mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
            try:
                # silence_logs: a stop cancels running tasks, which Dask reports as warnings,
                # and a worker whose heartbeat meets the closing scheduler logs an error with
                # its traceback: the caller says in one line what happened (a task's own error
                # is raised in this process). The scheduler's HTTP endpoint on a free port, so
                # that campaigns never collide.
                # death_timeout: a nanny waits this long for its worker's start (Dask: no end).
                self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                            dashboard_address=':0', death_timeout=START_TIMEOUT,
                                            silence_logs=logging.CRITICAL)
                self.client = Client(self.cluster, timeout=connect_timeout)
            except (RuntimeError, TimeoutError, OSError) as exc:  # a worker that did not start
                raise ClusterFailed(f'the embedded cluster did not start ({type(exc).__name__}: '
                                    f'{exc})') from None
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        else:
            try:
                handshake(scheduler, connect_timeout, stop)
                self.client = _client(scheduler, connect_timeout)
            except (OSError, ValueError, TypeError) as exc:  # malformed, silent, no scheduler
                raise SchedulerUnreachable(str(exc)) from None

    @property
    def where(self) -> str:
        n = len(ask(self.client, self.client.scheduler.identity, self.timeout)['workers'])
        kind = 'embedded local cluster' if self.cluster is not None else f'cluster {self.address}'
        return f"{kind}, {n} worker{'s' if n != 1 else ''}"

    def running(self) -> int:
        """Tasks a worker is computing right now: those the scheduler has handed to workers,
        at most one per worker thread (a worker may hold one more in its queue)."""
        try:
            workers = ask(self.client, self.client.scheduler.identity, self.timeout)['workers']
            threads = sum(int(w.get('nthreads', 1)) for w in workers.values())
            processing = ask(self.client, self.client.scheduler.processing, self.timeout)
            return min(threads, sum(len(v) for v in processing.values()))
        except Exception:  # a progress figure must never stop the work (map notices a loss)
            return 0

    def map(self, fn: Callable, tasks: dict[str, tuple],
            stop: Callable[[], bool] = lambda: False) -> Iterator[tuple[str, Any]]:
        """Run ``fn(*args)`` for every ``key: args`` of ``tasks``; yield (key, result) as each
        finishes (in completion order). An exception of a task is raised here; Stopped once
        ``stop()`` is true with tasks left (looked at every POLL s), ClusterFailed when the
        scheduler does not answer within the timeout. Unfinished tasks are cancelled."""
        from distributed import as_completed

        run = uuid.uuid4().hex[:8]  # a scheduler may still remember keys of an earlier run
        futures = {self.client.submit(fn, *args, key=f'{key}-{run}'): key
                   for key, args in tasks.items()}
        pending = as_completed(list(futures))
        alive = Liveness(self.client, self.timeout, self.no_worker_timeout)
        try:
            while not pending.is_empty():
                if stop():
                    raise Stopped
                if not pending.has_ready():
                    alive.check()
                    time.sleep(POLL)
                    continue
                fut = next(pending)
                yield futures[fut], _result(fut)
        except ClusterFailed:
            raise  # nobody to cancel with: closing the client releases its tasks
        except BaseException:  # a stop, a failed task, the caller's own error (GeneratorExit)
            if not pending.is_empty():
                self.client.cancel(list(futures))  # one request for all
            raise

    def close(self):
        try:
            self.client.close(timeout=self.timeout)
        finally:
            if self.cluster is not None:
                self.cluster.close(timeout=self.timeout)

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        try:
            self.close()
        except (OSError, TimeoutError):
            if kind is None:
                raise
            # closing a cluster that already failed: the error that ended the work is the one
            # to tell


def _result(fut):
    """A finished task's result. Fetching it can fail when the scheduler is lost between the
    task's end and the fetch ("Timed out trying to connect", an OSError): that is the cluster
    going away, not the task failing (a task's own exception comes with status 'error')."""
    try:
        return fut.result()
    except (OSError, TimeoutError) as exc:
        if fut.status == 'error':
            raise
        raise ClusterFailed(f'the cluster went away (the result of a finished task could not '
                            f'be fetched: {exc})') from None


def ask(client, request, timeout: float, **kwargs):
    """One request to the scheduler (``client.scheduler.<name>``), answered within ``timeout``
    s or ClusterFailed: the client's own calls (``scheduler_info``, ``processing``) wait for
    ever on a scheduler that stopped answering."""
    try:
        return client.sync(request, callback_timeout=timeout, **kwargs)
    except (OSError, TimeoutError) as exc:
        raise ClusterFailed(f'the cluster went away (the scheduler did not answer within '
                            f'{timeout:g} s: {type(exc).__name__})') from None


class Liveness:
    """Whether the cluster still works for us: its scheduler answers within ``timeout`` s
    (asked every ``every`` s), and it has had a worker within the last ``no_worker`` s (tasks
    of a cluster without workers wait for ever)."""

    def __init__(self, client, timeout: float, no_worker: float, every: float = 5.0):
        self.client, self.timeout, self.no_worker = client, timeout, no_worker
        self.every = min(every, timeout, no_worker)
        self.asked = self.worker_seen = time.monotonic()

    def check(self):
        now = time.monotonic()
        if now - self.asked < self.every:
            return
        self.asked = now
        info = ask(self.client, self.client.scheduler.identity, self.timeout, n_workers=0)
        if info.get('n_workers'):
            self.worker_seen = now
        elif now - self.worker_seen > self.no_worker:
            raise ClusterFailed(f'the cluster went away (no worker for {self.no_worker:g} s)')
