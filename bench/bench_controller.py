"""One controller update (batch 1, 3 joints, type reduction included) per variant, and the
controller node's joint-state callback, against same-run baselines: the NumPy implementation
the kernels replaced (tests/numpy_oracle) and, with --baseline DIR, another revision of the
code. Informational: nothing asserts a speed.

    ./cylarm bench     (or: python bench/bench_controller.py [--baseline DIR] [--repeats 3])

Timed per call, the best of 200 windows of 200 calls (on a machine shared with other work, the
fastest window is the one least disturbed): `laws.update`, `laws.Controller.step`, and two
forms of the state callback for t2fsmc:
- 'callback' as earlier releases timed it, without the executor: sensor_msgs/JointState
  fields in, finite check, the reference at t as the node takes it (reference.rows where the
  code has it, else reference.at and its rows), Controller.step, std_msgs/Float64MultiArray
  data filled (not published);
- 'node callback': a serialized JointState delivered by the node's loop
  (`LoopSubscription.deliver`; `_on_state_cdr` in earlier revisions), through the joint-order
  and finite checks, the reference, the law and the serialized command, with the
  publishers replaced by stand-ins (nothing published: rclpy's publish is measured by
  bench_pingpong.py).

--baseline DIR: a checkout of another revision (for example `git worktree add /tmp/base main`):
each tree is measured in processes of its own, with its packages first on PYTHONPATH, in turn,
--repeats times; the figures are the medians of the repeats.
"""
from __future__ import annotations

import math
import os
import sys
import timeit

import trees

VARIANTS = ('smc', 't1fsmc', 't2fsmc')


def best_us(fn, number=200, repeat=200):
    return 1e6 * min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def measure() -> dict:
    """The figures of the code first on the path, {name: us per call}."""
    import numpy as np
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from cylarm_common import cdr
    from cylarm_controller_node import laws, schema
    from cylarm_controller_node.controller_node import ControllerNode

    rng = np.random.default_rng(0)
    q, qd = np.array([0.1, 0.2, 0.05]), np.array([0.05, -0.02, 0.01])
    r, rd, rdd = q + rng.normal(0, 0.01, 3), qd + rng.normal(0, 0.05, 3), np.zeros(3)
    state = laws.ControllerState(z=np.zeros(3), t_prev=0.0)
    out = {}
    for v in VARIANTS:
        p = schema.controller_params(schema.defaults(v))
        ctrl = laws.Controller(p)
        out[f'laws.update {v}'] = best_us(lambda: laws.update(p, state, 0.01, q, qd, r, rd, rdd))
        out[f'Controller.step {v}'] = best_us(lambda: ctrl.step(0.01, q, qd, r, rd, rdd))

    values = schema.defaults('t2fsmc')
    ref, p = schema.reference_of(values), schema.controller_params(values)
    msg = JointState(name=['joint1', 'joint2', 'joint3'], position=[0.1, 0.2, 0.05],
                     velocity=[0.05, -0.02, 0.01])
    msg.header.stamp.sec, msg.header.stamp.nanosec = 3, 10_000_000
    cmd = Float64MultiArray()

    if hasattr(laws.Controller, 'step_reference'):   # the node's path since 2026-12-25
        ctrl = laws.Controller(p, reference=ref)

        def callback():
            pos, vel = msg.position, msg.velocity
            if not math.isfinite(sum(pos) + sum(vel)):
                return
            t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            u = ctrl.step_reference(t, t - 3.0, np.frombuffer(pos), np.frombuffer(vel))
            cmd.data = u[0].tolist()
    else:   # earlier revisions: the reference's rows, then the law
        ctrl = laws.Controller(p)
        rows_at = getattr(ref, 'rows', None) or (lambda t: tuple(ref.at(t)))

        def callback():
            pos, vel = msg.position, msg.velocity
            if not math.isfinite(sum(pos) + sum(vel)):
                return
            t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            r, r_dot, r_ddot = rows_at(t - 3.0)
            u = ctrl.step(t, np.frombuffer(pos), np.frombuffer(vel), r, r_dot, r_ddot)
            cmd.data = u[0].tolist()
    out['callback t2fsmc'] = best_us(callback)

    rclpy.init()
    try:
        try:
            node = ControllerNode(loop_thread=True)   # its loop thread waits: nothing publishes
        except TypeError:   # a baseline revision without loop threads
            node = ControllerNode()
        loop = getattr(node, '_loop', None)
        deliver = loop.deliver if hasattr(loop, 'deliver') else node._on_state_cdr

        class StandIn:   # a publisher that keeps the message instead of publishing it
            def publish(self, m):
                self.message = m

            def get_subscription_count(self):
                return 0
        node._cmd_pub = node._status_pub = StandIn()
        writer = cdr.JointStateWriter(('joint1', 'joint2', 'joint3'))
        states = [writer.pack(3_000_000_000 + 10_000_000 * k, (0.1, 0.2, 0.05),
                              (0.05, -0.02, 0.01), (0.0, 0.0, 0.0)) for k in range(40002)]
        it = iter(states)   # stamps 10 ms apart, as a simulator's
        deliver(next(it))
        out['node callback t2fsmc'] = best_us(lambda: deliver(next(it)))
        node.destroy_node()
    finally:
        rclpy.shutdown()
    return out


def oracle_figures() -> dict:
    import numpy as np
    sys.path.insert(0, os.path.join(trees.HERE, 'tests'))
    import numpy_oracle
    from numpy_oracle import laws as oracle_laws
    from cylarm_controller_node import laws, schema
    q, qd = np.array([0.1, 0.2, 0.05]), np.array([0.05, -0.02, 0.01])
    state = laws.ControllerState(z=np.zeros(3), t_prev=0.0)
    out = {}
    for v in VARIANTS:
        old = numpy_oracle.controller_params(schema.defaults(v))
        out[f'laws.update {v}'] = best_us(
            lambda: oracle_laws.update(old, state, 0.01, q, qd, q, qd, np.zeros(3)), repeat=20)
    return out


def main():
    args, med, oracle = trees.against_oracle(
        __file__, __doc__, measure, oracle_figures,
        'per call, the median over the processes per tree of the best window in each')
    mine = med['this tree']
    for name, value in mine.items():
        line = f'  {name:24s} {value:7.2f} us'
        if args.baseline:
            before = med['baseline'].get(name, float('nan'))
            line += f'   baseline {before:7.2f} us ({before / value:.2f}x)'
        if name in oracle:
            line += f'   NumPy oracle {oracle[name]:6.1f} us'
        print(line)
    print(f'load average {os.getloadavg()[0]:.1f} at the end')


if __name__ == '__main__':
    main()
