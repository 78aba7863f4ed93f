"""Where a round trip between two processes goes: rclpy messages against serialized bytes.

    python bench/bench_pingpong.py [--trips 3000] [--repeats 3]

Two processes ping-pong a JointState and a Float64MultiArray through loops like the nodes'
loop threads (one wait set: the subscription and a guard condition). Each side measures the
wall time and its own thread's CPU time in wait, take and publish per trip, in three ways:
rclpy message objects (what an ordinary callback gets), serialized bytes (what the nodes' loop
threads take and publish, cylarm_common/cdr.py), and serialized bytes with the subscription's
QoS-event handler in every wait (as the loop threads did before they polled it). The three
are run in turn --repeats times; figures are medians over the repeats. Prints figures only.
"""
from __future__ import annotations

import argparse
import contextlib
import subprocess
import sys
import time

import numpy as np

MODES = ('messages', 'bytes', 'bytes+event')


def side(role: str, mode: str, trips: int) -> dict:
    """One end of the ping-pong; returns per-trip wall and CPU of each phase [us]."""
    import rclpy
    from rclpy.guard_condition import GuardCondition
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.node import Node
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from cylarm_common import node_main
    from cylarm_common.interface import QOS

    rclpy.init()
    node = Node(f'pingpong_{role}')
    types = (JointState, Float64MultiArray) if role == 'ping' else (Float64MultiArray, JointState)
    topics = ('/pingpong_state', '/pingpong_command')
    out_topic, in_topic = topics if role == 'ping' else topics[::-1]
    pub = node.create_publisher(types[0], out_topic, QOS)
    events = node_main.subscription_events(node, in_topic) if mode == 'bytes+event' else None
    raw = mode != 'messages'
    sub = node.create_subscription(types[1], in_topic, lambda m: None, QOS, raw=raw,
                                   event_callbacks=events)
    out = (JointState(name=['joint1', 'joint2', 'joint3'], position=[0.1] * 3,
                      velocity=[0.0] * 3, effort=[0.0] * 3) if role == 'ping'
           else Float64MultiArray(data=[0.0] * 3))
    if raw:
        out = serialize_message(out)
    handlers = list(sub.event_handlers)
    stop = GuardCondition(None, None, node.context)
    wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, len(handlers), node.context.handle)
    acc = {k: [0, 0] for k in ('wait', 'take', 'publish')}
    handle = sub.handle

    def timed(name, f, *args):
        w0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        result = f(*args)
        acc[name][0] += time.perf_counter_ns() - w0
        acc[name][1] += time.thread_time_ns() - c0
        return result

    def wait(timeout_ns=2_000_000_000):
        wait_set.clear_entities()
        wait_set.add_subscription(handle)
        wait_set.add_guard_condition(stop.handle)
        for h in handlers:
            h.add_to_wait_set(wait_set)
        wait_set.wait(timeout_ns)
        for h in handlers:
            h.is_ready(wait_set)

    def take():
        return handle.take_message(sub.msg_type, raw)

    warm = 200
    done = 0   # messages taken and answered
    start = None
    with contextlib.ExitStack() as held:
        for h in (handle, stop.handle, *handlers):
            held.enter_context(h)
        if role == 'ping':   # publish until the echo answers: both directions are matched
            while take() is None:
                pub.publish(out)
                wait(50_000_000)
            while take() is not None:
                pass
            time.sleep(0.2)
            pub.publish(out)
        idle_since = time.monotonic()
        while done < trips + warm if role == 'ping' else time.monotonic() - idle_since < 1.0:
            timed('wait', wait, 200_000_000)
            while timed('take', take) is not None:
                idle_since = time.monotonic()
                timed('publish', pub.publish, out)
                done += 1
                if done == warm:
                    for v in acc.values():
                        v[0] = v[1] = 0
                    start = time.perf_counter_ns()
                elif done == trips + warm:
                    end = time.perf_counter_ns()
    n = max(done - warm, 1)
    if role == 'ping':
        n = trips
    wall = (end - start) / trips / 1e3 if role == 'ping' else float('nan')
    node.destroy_node()
    rclpy.shutdown()
    return {'trip_us': wall, **{f'{k}_{w}': v[i] / n / 1e3
                                for k, v in acc.items() for i, w in enumerate(('wall', 'cpu'))}}


def run(mode: str, trips: int) -> list[dict]:
    """Both ends as processes of their own; their figures, ping first."""
    procs = [subprocess.Popen([sys.executable, __file__, '--side', role, '--mode', mode,
                               '--trips', str(trips)], stdout=subprocess.PIPE, text=True)
             for role in ('echo', 'ping')]
    try:
        outs = [p.communicate(timeout=120)[0] for p in procs[::-1]]
    finally:
        for p in procs:
            p.kill()
    return [{k: float(v) for k, v in (kv.split('=') for kv in out.split())} for out in outs]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--trips', type=int, default=3000)
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--side', choices=('ping', 'echo'), help=argparse.SUPPRESS)
    ap.add_argument('--mode', choices=MODES, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.side:
        res = side(args.side, args.mode, args.trips)
        print(' '.join(f'{k}={v:.3f}' for k, v in res.items()))
        return
    from cylarm_tuner.ros_processes import private_domain
    with private_domain():
        runs = {m: [] for m in MODES}
        for _ in range(max(args.repeats, 1)):
            for mode in MODES:
                runs[mode].append(run(mode, args.trips))
    print(f'ping-pong JointState -> Float64MultiArray between 2 processes, {args.trips} trips, '
          f'median of {args.repeats} runs (2 cores); per trip, CPU of each side\'s loop thread:')
    for mode, rs in runs.items():
        med = {who: {k: float(np.median([r[i][k] for r in rs])) for k in rs[0][i]}
               for i, who in enumerate(('ping', 'echo'))}
        p, e = med['ping'], med['echo']
        print(f"  {mode:12s} round trip {p['trip_us']:4.0f} us | ping (takes commands): take "
              f"{p['take_cpu']:4.1f}, publish {p['publish_cpu']:4.1f}, wait {p['wait_cpu']:4.1f} us"
              f" | echo (takes states): take {e['take_cpu']:4.1f}, publish "
              f"{e['publish_cpu']:4.1f}, wait {e['wait_cpu']:4.1f} us")


if __name__ == '__main__':
    main()
