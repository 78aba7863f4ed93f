"""Node start-up with a warm kernel cache: from the start of the process to its first message,
as `ros2 run` starts the nodes, against a same-run baseline. Informational only.

    python bench/bench_startup.py [--repeats 5] [--baseline DIR]

Per repeat, in a private ROS domain: the simulator (lock-step mode) is started and timed to the
first /joint_states this process receives; then the controller is started and timed to its
first command (the simulator re-publishes state 0 until a command answers it). Both are then
stopped with SIGINT. The time includes the interpreter, the imports, loading the kernels from
the cache, the node's construction and DDS discovery; the CPU time the node process had used by
then is printed beside it (on a machine shared with other work, wall time also counts the
waits for a core).

The packages of this tree (or, alternating with it, those of --baseline DIR, a checkout of
another revision) go first on PYTHONPATH; each tree's kernels are compiled into its cache
before the first timed start. Medians of the repeats.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from cylarm_common.interface import COMMAND_TOPIC, STATE_TOPIC
from cylarm_tuner.closed_loop import RECORDING_QOS, executable, private_domain, stop_processes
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


def one_start(ctx, env) -> tuple:
    """(simulator to first state, controller to first command) [s] of wall time, and the CPU
    time each process had used by then [s]."""
    probe = Probe(ctx)
    procs = []
    try:
        t0 = time.perf_counter()
        procs.append(subprocess.Popen([executable('cylarm_sim_node', 'sim_node')], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        sim = probe.wait_for(STATE_TOPIC) - t0
        sim_cpu = cpu_seconds(procs[0].pid)
        t1 = time.perf_counter()
        procs.append(subprocess.Popen([executable('cylarm_controller_node', 'controller_node')],
                                      env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        controller = probe.wait_for(COMMAND_TOPIC) - t1
        controller_cpu = cpu_seconds(procs[1].pid)
    finally:
        stop_processes(procs)
        probe.ex.shutdown()
        probe.node.destroy_node()
    return sim, controller, sim_cpu, controller_cpu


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
        sim, ctrl, sim_cpu, ctrl_cpu = zip(*runs)
        med = statistics.median
        print(f'{label}: simulator to first state {med(sim):.2f} s ({min(sim):.2f}-'
              f'{max(sim):.2f}, CPU {med(sim_cpu):.2f} s), controller to first command '
              f'{med(ctrl):.2f} s ({min(ctrl):.2f}-{max(ctrl):.2f}, CPU {med(ctrl_cpu):.2f} s)')
    print(f'load average {os.getloadavg()[0]:.1f} at the end')


if __name__ == '__main__':
    main()
