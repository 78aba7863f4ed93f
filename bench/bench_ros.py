"""The loop through ROS, with separate processes as `ros2 run` starts them.

    python bench/bench_ros.py [--parts lockstep,realtime[,soak]] [--realtime-seconds 60]
                              [--repeats 5] [--rates 100,1000] [--blocks 4]
                              [--soak-seconds 600] [--engines native,mujoco]

1. Lock-step: one 20 s paper episode (2000 periods) with simulator and controller alone on the
   loop, wall time from the last publish of state 0 to the end as the simulator reports it
   (its /diagnostics `episode_wall_time`), against the floor: 2000 bare rclpy round trips
   (JointState -> Float64MultiArray) between this process and an echo process. A second
   episode with a recorder on /joint_states (a third process on the loop's topic) is timed by
   that recorder, from the first state to the last, as earlier releases measured. Floor and
   episodes are measured `--repeats` times in turn; the ratios are of the medians.
2. Real time at 100 Hz and 1 kHz: the fraction of periods whose command arrived before the next
   step, the steps the simulator itself skipped (held up past a deadline), and the
   state-to-command latency (median, p99, max), as the simulator measures them, for
   the controller and for a bare echo node in its place; the difference of the medians is the
   controller's added latency. The seconds of each peer are split into `--blocks` runs that
   alternate controller and echo (ABBA order), so a slow minute of the machine falls on both
   peers, not on one.
3. Soak: resident memory of the simulator and controller processes after a warm-up and then at
   ten points of a long real-time run (growth that levels off is the allocator, a leak keeps
   climbing).
With `--engines native,mujoco` the lock-step episodes and the real-time runs are measured for
each engine of the simulator (`-p engine:=...`) in turn, against the same floor.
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

from cylarm_common.interface import QOS, RECORDING_QOS
from cylarm_tuner.ros_processes import executable, private_domain, stop_processes as stop

HERE = os.path.dirname(os.path.abspath(__file__))
ECHO = [sys.executable, os.path.join(HERE, 'echo_node.py')]


def start(cmd):
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def cpu_seconds(pid) -> float:
    """User + system CPU time of process `pid` so far [s]."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def rss_mib(pid) -> float:
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    return float('nan')


class Probe:
    """Timestamps every state (and with `commands` every command) arriving in this process.

    Deep queues (the recorder's QoS): a probe that falls behind the loop must not lose states.
    """

    def __init__(self, ctx, commands=True):
        self.node = Node('bench_probe', context=ctx)
        self.states, self.commands = [], []
        self.node.create_subscription(JointState, '/joint_states',
                                      lambda m: self.states.append(time.perf_counter()),
                                      RECORDING_QOS)
        if commands:
            self.node.create_subscription(
                Float64MultiArray, '/effort_controller/commands',
                lambda m: self.commands.append(time.perf_counter()), RECORDING_QOS)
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


def sim(*params, engine='native'):
    """The simulator's command line with `-p` parameters `params` and `engine`."""
    cmd = [executable('cylarm_sim_node', 'sim_node'), '--ros-args', '-p', f'engine:={engine}']
    for p in params:
        cmd += ['-p', p]
    return cmd


def lockstep_episode_alone(ctx, engine='native'):
    """Wall time of the episode as the simulator reports it; nothing else on the loop."""
    probe = DiagnosticsProbe(ctx)
    procs = [start([executable('cylarm_controller_node', 'controller_node')]),
             start(sim('duration:=20.0', 'wait_for_subscribers:=1', engine=engine))]
    try:
        end = time.perf_counter() + 120.0
        while time.perf_counter() < end and not (probe.rows and probe.rows[-1]['done'] == 'true'):
            probe.spin_for(0.1)
    finally:
        stop(procs)
        probe.close()
    assert probe.rows and probe.rows[-1]['done'] == 'true', 'the episode did not finish'
    return float(probe.rows[-1]['episode_wall_time'])


def lockstep_episode(ctx, engine='native'):
    """Wall time of the episode as a recorder on /joint_states sees it."""
    probe = Probe(ctx, commands=False)
    procs = [start([executable('cylarm_controller_node', 'controller_node')]),
             start(sim('duration:=20.0', 'wait_for_subscribers:=2', engine=engine))]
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


class DiagnosticsProbe:
    """Collects the simulator's /diagnostics key-values (1 Hz): nothing on the hot topics."""

    def __init__(self, ctx):
        from diagnostic_msgs.msg import DiagnosticArray
        self.node = Node('bench_diagnostics', context=ctx)
        self.rows = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on, QOS)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)

    def _on(self, msg):
        for st in msg.status:
            if st.name == 'cylarm_sim':
                self.rows.append({kv.key: kv.value for kv in st.values})

    def spin_for(self, seconds):
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            self.ex.spin_once(timeout_sec=0.05)

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()


def realtime(ctx, rate, seconds, peer, engine='native'):
    """The simulator in real time with `peer` ('controller' or 'echo') answering its states.

    The simulator itself counts whether each state was answered before its next step and how
    long the answer took (its /diagnostics), so no extra process listens on the loop.
    """
    probe = DiagnosticsProbe(ctx)
    peer_cmd = ([executable('cylarm_controller_node', 'controller_node')] if peer == 'controller'
                else ECHO)
    procs = [start(peer_cmd),
             start(sim('mode:=realtime', f'publish_rate:={rate}', engine=engine))]
    try:
        probe.spin_for(5.0)  # discovery and warm-up
        n0 = len(probe.rows)
        cpu0, t0 = [cpu_seconds(p.pid) for p in procs], time.perf_counter()
        probe.spin_for(seconds)
        rows = probe.rows[max(n0 - 1, 0):]
        cpu = [(cpu_seconds(p.pid) - c) / (time.perf_counter() - t0) for p, c in zip(procs, cpu0)]
    finally:
        stop(procs)
        probe.close()
    first, last = rows[0], rows[-1]
    answered = int(last['periods_answered']) - int(first['periods_answered'])
    missed = int(last['periods_missed']) - int(first['periods_missed'])
    skipped = int(last['steps_skipped']) - int(first['steps_skipped'])
    med = [float(r['answer_latency_median_us']) for r in rows[1:]]
    p99 = [float(r['answer_latency_p99_us']) for r in rows[1:]]
    worst = [float(r['answer_latency_max_us']) for r in rows[1:]]
    rtf = [float(r['real_time_factor']) for r in rows[1:]]
    return {'answered': answered, 'missed': missed, 'skipped': skipped, 'median_us': med,
            'p99_us': p99, 'worst_us': worst, 'rtf': rtf,
            'cpu_peer': [cpu[0]], 'cpu_sim': [cpu[1]]}


def realtime_blocks(ctx, rate, seconds, blocks, engine='native'):
    """`realtime` for both peers in `blocks` alternating runs of seconds/blocks each (ABBA),
    pooled per peer: periods summed, latency medians over all 1 s windows."""
    runs = {'controller': [], 'echo': []}
    for b in range(blocks):
        order = ('controller', 'echo') if b % 2 == 0 else ('echo', 'controller')
        for peer in order:
            runs[peer].append(realtime(ctx, rate, seconds / blocks, peer, engine))
    res = {}
    for peer, rs in runs.items():
        answered = sum(r['answered'] for r in rs)
        missed = sum(r['missed'] for r in rs)
        skipped = sum(r['skipped'] for r in rs)
        pooled = {k: [x for r in rs for x in r[k]]
                  for k in ('median_us', 'p99_us', 'rtf', 'cpu_peer', 'cpu_sim')}
        res[peer] = {'periods': answered + missed, 'skipped': skipped,
                     'in_time': answered / max(answered + missed, 1),
                     'block_in_time': [r['answered'] / max(r['answered'] + r['missed'], 1)
                                       for r in rs],
                     'max_us': float(np.nanmax([x for r in rs for x in r['worst_us']])),
                     **{k: float(np.nanmedian(v)) for k, v in pooled.items()}}
    return res


def soak(ctx, seconds, rate=100.0, samples=10):
    """RSS (MiB) of [controller, sim] after a warm-up and then `samples` times over `seconds`."""
    probe = Probe(ctx)
    procs = [start([executable('cylarm_controller_node', 'controller_node')]),
             start([executable('cylarm_sim_node', 'sim_node'), '--ros-args', '-p',
                    'mode:=realtime', '-p', f'publish_rate:={rate}'])]
    series = []
    try:
        assert probe.spin_until(lambda: len(probe.commands) > 0, timeout=30.0)
        probe.spin_for(10.0)
        series.append([rss_mib(p.pid) for p in procs])
        for _ in range(samples):
            # The probe keeps listening but drops what it records, so its memory stays flat.
            end = time.perf_counter() + seconds / samples
            while time.perf_counter() < end:
                probe.spin_for(5.0)
                probe.states.clear()
                probe.commands.clear()
            series.append([rss_mib(p.pid) for p in procs])
    finally:
        stop(procs)
        probe.ex.shutdown()
        probe.node.destroy_node()
    return np.array(series)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--parts', default='lockstep,realtime',
                    help='comma list of lockstep, realtime, soak')
    ap.add_argument('--realtime-seconds', type=float, default=60.0,
                    help='seconds per peer and rate, over all blocks')
    ap.add_argument('--repeats', type=int, default=5,
                    help='lock-step: floor and episodes measured this many times in turn')
    ap.add_argument('--rates', default='100,1000', help='comma list of real-time rates [Hz]')
    ap.add_argument('--blocks', type=int, default=4,
                    help='alternating controller/echo runs per rate (1: one run each)')
    ap.add_argument('--soak-seconds', type=float, default=600.0)
    ap.add_argument('--engines', default='native',
                    help="comma list of the simulator's engines to measure (native, mujoco)")
    args = ap.parse_args()
    with private_domain():
        bench(args, set(args.parts.split(',')))


def bench(args, parts):
    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    try:
        engines = args.engines.split(',')
        if 'lockstep' in parts:
            floor = []
            alone = {e: [] for e in engines}
            recorded = {e: [] for e in engines}
            for i in range(max(args.repeats, 1)):
                rtt = bare_round_trip(ctx)
                floor.append(rtt.sum())
                line = (f'  run {i + 1}: floor {floor[-1]:.2f} s (round trip median '
                        f'{1e6 * np.median(rtt):.0f} us, p99 '
                        f'{1e6 * np.percentile(rtt, 99):.0f} us)')
                for e in engines:
                    alone[e].append(lockstep_episode_alone(ctx, e))
                    recorded[e].append(lockstep_episode(ctx, e))
                    line += (f', {e}: episode {alone[e][-1]:.2f} s, with a recorder '
                             f'{recorded[e][-1]:.2f} s')
                print(line, flush=True)
            f = float(np.median(floor))
            print(f'bare rclpy round trip (2 processes), 2000 of them: median {f:.2f} s over '
                  f'{len(floor)} runs', flush=True)
            for e in engines:
                a, r = float(np.median(alone[e])), float(np.median(recorded[e]))
                print(f'lock-step 20 s paper episode through ROS (2000 periods), engine {e}: '
                      f'median {a:.2f} s wall, {a / f:.2f}x the bare round-trip floor (per run '
                      + ' '.join(f'{x / y:.2f}' for x, y in zip(alone[e], floor)) + ')',
                      flush=True)
                print(f'  the same with a recorder on /joint_states (3 processes on 2 cores): '
                      f'median {r:.2f} s wall, {r / f:.2f}x the floor', flush=True)
        rates = [float(r) for r in args.rates.split(',')] if 'realtime' in parts else []
        for engine, rate in [(e, r) for e in engines for r in rates]:
            res = realtime_blocks(ctx, rate, args.realtime_seconds, max(args.blocks, 1),
                                  engine)
            c, e = res['controller'], res['echo']
            print(f'engine {engine}, real time {rate:g} Hz, {args.realtime_seconds:g} s '
                  f"(real-time factor {c['rtf']:.3f}): controller answered in time "
                  f"{100 * c['in_time']:.2f} % of "
                  f"{c['periods']} periods ({c['skipped']} steps skipped by the simulator), "
                  f"state-to-command latency median {c['median_us']:.0f} us, p99 "
                  f"{c['p99_us']:.0f} us, max {c['max_us']:.0f} us; "
                  f"bare echo in time {100 * e['in_time']:.2f} % ({e['skipped']} skipped), median "
                  f"{e['median_us']:.0f} us, p99 {e['p99_us']:.0f} us, max {e['max_us']:.0f} us. "
                  'Latencies as the simulator measures them: median and p99 are medians over '
                  '1 s windows of the window figure, max the largest of all.', flush=True)
            print(f"  CPU (share of one core): controller {100 * c['cpu_peer']:.0f} %, simulator "
                  f"with it {100 * c['cpu_sim']:.0f} %; echo {100 * e['cpu_peer']:.0f} %, "
                  f"simulator with it {100 * e['cpu_sim']:.0f} %", flush=True)
            if len(c['block_in_time']) > 1:
                print(f"  in time per block ({len(c['block_in_time'])} x "
                      f"{args.realtime_seconds / len(c['block_in_time']):g} s, ABBA): controller "
                      + ' '.join(f'{100 * x:.2f}' for x in c['block_in_time']) + ' %, echo '
                      + ' '.join(f'{100 * x:.2f}' for x in e['block_in_time']) + ' %', flush=True)
            print(f'controller vs echo at {rate:g} Hz: in time '
                  f"{100 * (c['in_time'] - e['in_time']):+.2f} percentage points, added median "
                  f"latency {c['median_us'] - e['median_us']:+.0f} us", flush=True)
        if 'soak' in parts:
            rss = soak(ctx, args.soak_seconds)
            for name, col in (('sim', 1), ('controller', 0)):
                half = rss[len(rss) // 2:, col]
                print(f'soak {args.soak_seconds:g} s real time at 100 Hz, {name} RSS (MiB) every '
                      f'{args.soak_seconds / (len(rss) - 1):g} s: '
                      + ' '.join(f'{x:.1f}' for x in rss[:, col])
                      + f'; second half {half.min():.1f}..{half.max():.1f}', flush=True)
    finally:
        rclpy.shutdown(context=ctx)


if __name__ == '__main__':
    main()
