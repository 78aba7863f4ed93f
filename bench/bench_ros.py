"""The loop through ROS, with separate processes as `ros2 run` starts them.

    python bench/bench_ros.py [--realtime-seconds 60] [--soak-seconds 600] [--skip-soak]

1. Lock-step: one 20 s paper episode (2000 periods), wall time from the first state to the
   last as seen by a recorder, against the floor: 2000 bare rclpy round trips
   (JointState -> Float64MultiArray) between this process and an echo process.
2. Real time at 100 Hz and 1 kHz: the fraction of periods whose command arrived before the next
   state, and the state-to-command latency (median, p99) seen by this process, for the
   controller and for a bare echo node in its place; the difference of the medians is the
   controller's added latency.
3. Soak: resident memory of the simulator and controller processes after a warm-up and at the
   end of a long real-time run.
Prints figures only; nothing here asserts a speed.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from cylarm_controller_node.controller_node import QOS
from cylarm_tuner.closed_loop import executable, stop_processes as stop

HERE = os.path.dirname(os.path.abspath(__file__))
ECHO = [sys.executable, os.path.join(HERE, 'echo_node.py')]


def start(cmd):
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def rss_mib(pid) -> float:
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    return float('nan')


class Probe:
    """Timestamps every state and command arriving in this process."""

    def __init__(self, ctx):
        self.node = Node('bench_probe', context=ctx)
        self.states, self.commands = [], []
        self.node.create_subscription(JointState, '/joint_states',
                                      lambda m: self.states.append(time.perf_counter()), QOS)
        self.node.create_subscription(Float64MultiArray, '/effort_controller/commands',
                                      lambda m: self.commands.append(time.perf_counter()), QOS)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)

    def spin_for(self, seconds):
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            self.ex.spin_once(timeout_sec=0.01)

    def spin_until(self, predicate, timeout):
        end = time.perf_counter() + timeout
        while not predicate() and time.perf_counter() < end:
            self.ex.spin_once(timeout_sec=0.01)
        return predicate()


def bare_round_trip(ctx, n=2000):
    """n JointState -> Float64MultiArray round trips with the echo process."""
    node = Node('bench_pinger', context=ctx)
    got = []
    node.create_subscription(Float64MultiArray, '/effort_controller/commands',
                             lambda m: got.append(time.perf_counter()), QOS)
    pub = node.create_publisher(JointState, '/joint_states', QOS)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    echo = start(ECHO)
    msg = JointState(name=['joint1', 'joint2', 'joint3'], position=[0.0] * 3,
                     velocity=[0.0] * 3, effort=[0.0] * 3)
    try:
        while not got:  # discovery
            pub.publish(msg)
            ex.spin_once(timeout_sec=0.05)
        time.sleep(0.2)
        ex.spin_once(timeout_sec=0.01)
        rtt = []
        for _ in range(n):
            k = len(got)
            t0 = time.perf_counter()
            pub.publish(msg)
            while len(got) == k:
                ex.spin_once(timeout_sec=1.0)
            rtt.append(got[-1] - t0)
    finally:
        stop([echo])
        ex.shutdown()
        node.destroy_node()
    return np.array(rtt)


def lockstep_episode(ctx):
    probe = Probe(ctx)
    procs = [start([executable('cylarm_controller_node', 'controller_node')]),
             start([executable('cylarm_sim_node', 'sim_node'), '--ros-args', '-p',
                    'duration:=20.0', '-p', 'wait_for_subscribers:=2'])]
    try:
        # 2001 distinct states plus the start-up handshake's repeats of state 0
        assert probe.spin_until(lambda: len(probe.states) >= 2001, timeout=120.0)
        probe.spin_for(0.3)
    finally:
        stop(procs)
        probe.ex.shutdown()
        probe.node.destroy_node()
    s = np.array(probe.states)
    return s[-1] - s[-2001]  # first state of the episode proper to the last


def realtime(ctx, rate, seconds, peer):
    """Run the simulator in real time with `peer` ('controller' or 'echo') answering."""
    probe = Probe(ctx)
    peer_cmd = ([executable('cylarm_controller_node', 'controller_node')] if peer == 'controller'
                else ECHO)
    procs = [start(peer_cmd),
             start([executable('cylarm_sim_node', 'sim_node'), '--ros-args', '-p',
                    'mode:=realtime', '-p', f'publish_rate:={rate}'])]
    try:
        assert probe.spin_until(lambda: len(probe.commands) > 0, timeout=30.0)
        probe.spin_for(1.0)  # warm-up
        n_s, n_c = len(probe.states), len(probe.commands)
        probe.spin_for(seconds)
        states = np.array(probe.states[n_s:])
        commands = np.array(probe.commands[n_c:])
    finally:
        stop(procs)
        probe.ex.shutdown()
        probe.node.destroy_node()
    # For each state, the first command after it and before the next state answers it.
    idx = np.searchsorted(commands, states[:-1])
    ok = idx < len(commands)
    answer = np.where(ok, commands[np.minimum(idx, len(commands) - 1)], np.inf)
    in_time = answer < states[1:]
    latency = (answer - states[:-1])[in_time]
    return {'periods': len(states) - 1, 'in_time': float(in_time.mean()),
            'median_us': 1e6 * float(np.median(latency)),
            'p99_us': 1e6 * float(np.percentile(latency, 99))}


def soak(ctx, seconds, rate=100.0):
    probe = Probe(ctx)
    procs = [start([executable('cylarm_controller_node', 'controller_node')]),
             start([executable('cylarm_sim_node', 'sim_node'), '--ros-args', '-p',
                    'mode:=realtime', '-p', f'publish_rate:={rate}'])]
    try:
        assert probe.spin_until(lambda: len(probe.commands) > 0, timeout=30.0)
        probe.spin_for(10.0)
        before = [rss_mib(p.pid) for p in procs]
        # The probe keeps listening, but drops what it records, so its own memory stays flat.
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            probe.spin_for(5.0)
            probe.states.clear()
            probe.commands.clear()
        after = [rss_mib(p.pid) for p in procs]
    finally:
        stop(procs)
        probe.ex.shutdown()
        probe.node.destroy_node()
    return before, after


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--realtime-seconds', type=float, default=60.0)
    ap.add_argument('--soak-seconds', type=float, default=600.0)
    ap.add_argument('--skip-soak', action='store_true')
    args = ap.parse_args()
    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    try:
        rtt = bare_round_trip(ctx)
        print(f'bare rclpy round trip (2 processes, {len(rtt)} samples): median '
              f'{1e6 * np.median(rtt):.0f} us, p99 {1e6 * np.percentile(rtt, 99):.0f} us; '
              f'2000 of them: {rtt.sum():.2f} s', flush=True)
        wall = lockstep_episode(ctx)
        print(f'lock-step 20 s paper episode through ROS (2000 periods): {wall:.2f} s wall, '
              f'{wall / rtt.sum():.1f}x the bare round-trip floor', flush=True)
        for rate in (100.0, 1000.0):
            res = {peer: realtime(ctx, rate, args.realtime_seconds, peer)
                   for peer in ('controller', 'echo')}
            c, e = res['controller'], res['echo']
            print(f'real time {rate:g} Hz, {args.realtime_seconds:g} s: controller in time '
                  f"{100 * c['in_time']:.2f} % of {c['periods']} periods, latency median "
                  f"{c['median_us']:.0f} us, p99 {c['p99_us']:.0f} us; bare echo in time "
                  f"{100 * e['in_time']:.2f} %, median {e['median_us']:.0f} us, p99 "
                  f"{e['p99_us']:.0f} us; controller adds {c['median_us'] - e['median_us']:.0f}"
                  ' us (median)', flush=True)
        if not args.skip_soak:
            before, after = soak(ctx, args.soak_seconds)
            print(f'soak {args.soak_seconds:g} s real time at 100 Hz: RSS sim {before[1]:.1f} -> '
                  f'{after[1]:.1f} MiB, controller {before[0]:.1f} -> {after[0]:.1f} MiB',
                  flush=True)
    finally:
        rclpy.shutdown(context=ctx)


if __name__ == '__main__':
    main()
