"""node_main.run, the `main` of both node executables, beyond its exit statuses (those are in
test_faults_processes.py): what it does to the process before the node spins, and how a node
ends on a signal at any moment of its life."""
from __future__ import annotations

import signal
import subprocess
import sys

import pytest

from stops import at_moments, no_traceback, stopped_at

# Runs node_main.run in a child interpreter (gc.freeze is process-wide: not in pytest's own) with
# a node whose first timer callback looks at the collector and shuts the context down.
_RUN = """
import gc, rclpy
from rclpy.node import Node
from cylarm_common import node_main
seen = {}
def make_node():
    node = Node('settle_probe')
    seen['tracked_when_built'] = any(o is node for o in gc.get_objects())
    def check():
        seen['tracked_when_spinning'] = any(o is node for o in gc.get_objects())
        seen['frozen'] = gc.get_freeze_count()
        rclpy.shutdown()
    node.create_timer(0.05, check)
    return node
rc = node_main.run(make_node, 'settle_probe', args=[])
print(rc, seen['tracked_when_built'], seen['tracked_when_spinning'], seen['frozen'])
"""


def test_start_up_objects_are_frozen_before_the_node_spins(ros_domain):
    """A full collection in the running node must not walk what start-up built: the node and
    everything alive at that point are in the permanent generation once it spins."""
    out = subprocess.run([sys.executable, '-c', _RUN], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    rc, built, spinning, frozen = out.stdout.split()
    assert rc == '0'
    assert built == 'True'  # the collector tracked the node before: the check below can fail
    assert spinning == 'False'
    assert int(frozen) > 10_000  # rclpy and numpy alone leave tens of thousands


#: (signal, event, s after it): 'start' is the executable's first handler installed (its
#: imports, rclpy's start and the node's build follow), 'line' the node's start line (it spins).
#: SIGTERM goes to the process as a job scheduler sends it, Ctrl-C to its group as a terminal.
NODE_MOMENTS = [(signal.SIGTERM, 'start', t) for t in (0.0, 0.6, 1.5)] + [
    (signal.SIGTERM, 'line', 0.2), (signal.SIGINT, 'start', 1.0), (signal.SIGINT, 'line', 0.0)]


@pytest.mark.parametrize('package, name', [('cylarm_sim_node', 'sim_node'),
                                           ('cylarm_controller_node', 'controller_node')])
def test_a_stop_at_any_moment_of_a_node_exits_0_without_a_traceback(package, name, ros_domain):
    """Every line a stopped node prints is one of its log lines: no traceback, no rcl error, no
    warning of a half-built node, and status 0."""
    from cylarm_tuner.ros_processes import executable
    argv = [executable(package, name)]
    ended = at_moments(lambda sig, event, delay: stopped_at(
        argv, sig, delay, after='] [cylarm_' if event == 'line' else None), NODE_MOMENTS)
    for k, (rc, out) in enumerate(ended):
        where = f'{NODE_MOMENTS[k]}:\n{out}'
        assert rc == 0 and no_traceback(out), where
        assert all(line.startswith('[INFO] [') for line in out.splitlines()), where


# node_main.run in a child interpreter with a signal sent to itself at one point of the start-up:
# at rclpy's start, at the executor's construction, or while the node is built.
_SIGNAL_AT = """
import os, signal, sys, time
import rclpy, rclpy.executors
from rclpy.node import Node
from cylarm_common import node_main
where, sig = sys.argv[1], getattr(signal, sys.argv[2])
def kick(fn):
    def wrapped(*a, **k):
        os.kill(os.getpid(), sig)
        time.sleep(0.3)  # a signal handler thread, if one is installed, has acted by now
        return fn(*a, **k)
    return wrapped
if where == 'rclpy.init':
    rclpy.init = kick(rclpy.init)
elif where == 'executor':
    node_main.SingleThreadedExecutor = kick(rclpy.executors.SingleThreadedExecutor)
print('rc', node_main.run(kick(lambda: Node('probe')) if where == 'node' else
                          lambda: Node('probe'), 'probe', args=[]), flush=True)
"""


@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM'])
@pytest.mark.parametrize('where', ['rclpy.init', 'executor', 'node'])
def test_a_signal_during_the_start_up_ends_the_node_cleanly(where, sig, ros_domain):
    out = subprocess.run([sys.executable, '-c', _SIGNAL_AT, where, sig], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0 and out.stdout == 'rc 0\n', out.stdout + out.stderr
    assert out.stderr == '', out.stderr
