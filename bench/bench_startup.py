"""Node start-up with a warm kernel cache: from the start of the process to its first message,
as `ros2 run` starts the nodes, against a same-run baseline. Informational only.

    python bench/bench_startup.py [--repeats 5] [--baseline DIR]

Per repeat, in a private ROS domain: the simulator (lock-step mode) is started and timed to the
first /joint_states this process receives; then the controller is started and timed to its
first command (the simulator re-publishes state 0 until a command answers it). Both are then
stopped with SIGINT. Each node is also timed to its start line (logged when it is built, its
loop thread running: ready; or to its first message when that came first), which leaves out
DDS discovery. The times include the interpreter,
the imports, loading the kernels from the cache and the node's construction; the CPU time the
node process had used by its first message is printed beside them (on a machine shared with
other work, wall time also counts the waits for a core).

The packages of this tree (or, alternating with it, those of --baseline DIR, a checkout of
another revision) go first on PYTHONPATH; each tree's kernels are compiled into its cache
before the first timed start. Medians of the repeats.
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from cylarm_common.interface import COMMAND_TOPIC, STATE_TOPIC
from cylarm_common.interface import RECORDING_QOS
from cylarm_tuner.ros_processes import executable, private_domain, stop_processes
from trees import HERE, environment


class Probe:
    """Timestamps the first state and the first command arriving in this process."""

    def __init__(self, ctx):
        self.node = Node('startup_probe', context=ctx)
        self.first = {}
        for topic, kind in ((STATE_TOPIC, JointState), (COMMAND_TOPIC, Float64MultiArray)):
            self.node.create_subscription(
                kind, topic, lambda m, t=topic: self.first.setdefault(t, time.perf_counter()),
                RECORDING_QOS)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)

    def wait_for(self, topic, timeout=60.0) -> float:
        end = time.perf_counter() + timeout
        while topic not in self.first:
            if time.perf_counter() > end:
                raise TimeoutError(f'nothing on {topic} within {timeout:g} s')
            self.ex.spin_once(timeout_sec=0.002)
        return self.first[topic]


def cpu_seconds(pid) -> float:
    """User + system CPU time of process `pid` so far [s]."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


START_LINE = re.compile(r'\[INFO\] \[(\d+\.\d+)\] \[cylarm_(?:sim|controller)\]')


def ready_after(log, started: float) -> float:
    """Seconds from `started` (epoch) to the node's first logged line (rclpy stamps it)."""
    log.seek(0)
    found = START_LINE.search(log.read())
    return float(found.group(1)) - started if found else float('nan')


def one_start(ctx, env) -> dict:
    """Wall times [s] from each node's start to its first message and to its start line, and
    the CPU time [s] it had used by its first message."""
    probe = Probe(ctx)
    procs, out, logs = [], {}, []
    with tempfile.TemporaryFile('w+') as sim_log, tempfile.TemporaryFile('w+') as ctrl_log:
        try:
            for name, (package, exe), topic, log in (
                    ('simulator', ('cylarm_sim_node', 'sim_node'), STATE_TOPIC, sim_log),
                    ('controller', ('cylarm_controller_node', 'controller_node'), COMMAND_TOPIC,
                     ctrl_log)):
                started, t0 = time.time(), time.perf_counter()
                procs.append(subprocess.Popen([executable(package, exe)], env=env, stdout=log,
                                              stderr=subprocess.STDOUT))
                out[f'{name} first'] = probe.wait_for(topic) - t0
                out[f'{name} cpu'] = cpu_seconds(procs[-1].pid)
                logs.append((name, log, started))
        finally:
            stop_processes(procs)
            probe.ex.shutdown()
            probe.node.destroy_node()
        for name, log, started in logs:     # read once the nodes have exited
            # no start line: the first message came before it, and the stop cut it off
            ready = ready_after(log, started)
            out[f'{name} ready'] = out[f'{name} first'] if ready != ready else ready
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--repeats', type=int, default=5)
    ap.add_argument('--baseline', metavar='DIR', help='a checkout of the revision to compare')
    args = ap.parse_args()
    trees = ([('baseline', args.baseline)] if args.baseline else []) + [('this tree', HERE)]
    for _, tree in trees:   # compile (or load) every kernel first: the starts are warm
        subprocess.run([sys.executable, '-m', 'cylarm_tuner.warmup'], env=environment(tree),
                       check=True, timeout=1800, stderr=subprocess.DEVNULL)
    print(f'load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs, '
          f'medians of {args.repeats}')
    times = {label: [] for label, _ in trees}
    with private_domain():
        ctx = rclpy.Context()
        rclpy.init(context=ctx)
        try:
            for _ in range(args.repeats):
                for label, tree in trees:
                    times[label].append(one_start(ctx, environment(tree)))
        finally:
            rclpy.shutdown(context=ctx)
    for label, runs in times.items():
        print(f'{label}:')
        for name, what in (('simulator', 'first state'), ('controller', 'first command')):
            first, ready, cpu = ([r[f'{name} {k}'] for r in runs]
                                 for k in ('first', 'ready', 'cpu'))
            print(f'  {name:10s} ready {statistics.median(ready):.2f} s ({min(ready):.2f}-'
                  f'{max(ready):.2f}), {what} {statistics.median(first):.2f} s ({min(first):.2f}-'
                  f'{max(first):.2f}), CPU by then {statistics.median(cpu):.2f} s')
    print(f'load average {os.getloadavg()[0]:.1f} at the end')


if __name__ == '__main__':
    main()
