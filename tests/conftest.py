"""Shared fixtures: a private ROS domain per test run, a private rclpy context per test."""
from __future__ import annotations

import atexit
import contextlib
import os
import signal
import time

import pytest

# A suite started in the background by a script (a shell without job control runs background
# jobs with SIGINT ignored) would pass that on to every node and tool it starts, and they keep an
# inherited SIG_IGN, as a program started with nohup must: the tests that stop them with Ctrl-C
# then wait for ever. The tests act as a terminal does, so SIGINT is caught here, and what they
# start gets the default action.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# Discovery stays on this machine; set before any rclpy import initialises the middleware.
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


# The closed loop's Fast DDS profile for every process of the run (ros_processes): a node a
# test starts finds the test's participant, made earlier, within 0.1 s, not at its next
# announcement up to 3 s later.
from cylarm_tuner.ros_processes import use_discovery_profile  # noqa: E402

use_discovery_profile()

#: Module-scoped fixtures that take many seconds of both cores to build (a kernel warm-up, a
#: quick report): the tests using one share a pytest-xdist group, so that one worker builds it
#: once, instead of every worker that gets one of those tests building its own.
SHARED_FIXTURES = ('warmed', 'quick_run')


def pytest_collection_modifyitems(items):
    for item in items:
        used = [name for name in SHARED_FIXTURES if name in getattr(item, 'fixturenames', ())]
        if used:
            item.add_marker(pytest.mark.xdist_group(f'{item.module.__name__}.{used[0]}'))


@pytest.fixture(scope='session')
def ros_domain():
    """A ROS domain id no other process on this machine holds, for the whole test run.

    Exported as ROS_DOMAIN_ID so that node processes started by tests join the same domain.
    """
    from domain_coordinator import domain_id
    with domain_id() as d:
        old = os.environ.get('ROS_DOMAIN_ID')
        os.environ['ROS_DOMAIN_ID'] = str(d)
        yield d
        if old is None:
            os.environ.pop('ROS_DOMAIN_ID', None)
        else:
            os.environ['ROS_DOMAIN_ID'] = old


@pytest.fixture
def ros_context(ros_domain):
    """A private, initialised rclpy Context, shut down after the test."""
    import rclpy
    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx, domain_id=ros_domain)
    yield ctx
    if ctx.ok():
        rclpy.shutdown(context=ctx)


@pytest.fixture
def executor(ros_context):
    """A single-threaded executor on the private context; nodes added to it are destroyed after."""
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ros_context)
    yield ex
    for node in list(ex.get_nodes()):
        ex.remove_node(node)
        node.destroy_node()
    ex.shutdown()


def spin_until(executor, predicate, timeout: float = 5.0, step: float = 0.01) -> bool:
    """Spin `executor` until predicate() is true or `timeout` s pass; returns predicate()."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return bool(predicate())
        executor.spin_once(timeout_sec=step)
    return True


def spin_future(executor, future, timeout: float = 5.0):
    """Spin until `future` is done; fail the test (rather than return silently) on timeout."""
    executor.spin_until_future_complete(future, timeout_sec=timeout)
    assert future.done(), f'no answer within {timeout} s'
    return future.result()


def node_process(package: str, name: str, *args: str):
    """A node executable started as `ros2 run package name args...` does. Its output goes to a
    file of its own (`p.log`), which `how_it_is(p)` shows when a test finds the node silent."""
    import subprocess
    import tempfile

    from cylarm_tuner.ros_processes import executable
    log = tempfile.NamedTemporaryFile(prefix=f'{name}.', suffix='.log', delete=False)
    p = subprocess.Popen([executable(package, name), *args], stdout=log, stderr=subprocess.STDOUT)
    log.close()
    p.log = log.name
    atexit.register(_remove, log.name)
    return p


def _remove(path):
    with contextlib.suppress(OSError):
        os.unlink(path)


def how_it_is(p, lines: int = 12) -> str:
    """For a failure message: whether node process `p` runs, and the end of its output."""
    state = 'running' if p.poll() is None else f'exited with status {p.returncode}'
    try:
        with open(p.log, errors='replace') as f:
            tail = f.read().splitlines()[-lines:]
    except (AttributeError, OSError) as e:
        tail = [f'(no output: {e})']
    return f"pid {p.pid} {state}; its output ends:\n" + '\n'.join(tail)


def catches_sigterm(pid: int, timeout: float = 60.0) -> bool:
    """Until process `pid` has a SIGTERM handler: the first line of the tool's own code has
    run (before it, the interpreter starting up ends on any signal as every program does)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with open(f'/proc/{pid}/status') as f:
            caught = next(int(line.split()[1], 16) for line in f if line.startswith('SigCgt'))
        if caught >> (signal.SIGTERM - 1) & 1:
            return True
        time.sleep(0.002)
    return False


def stop_as_a_user_would(p, sig):
    """SIGINT to the process group of `p` (a terminal's Ctrl-C; `p` started with
    start_new_session), or `sig` to `p` alone (a job scheduler's SIGTERM)."""
    if sig == signal.SIGINT:
        os.killpg(p.pid, sig)
    else:
        p.send_signal(sig)
