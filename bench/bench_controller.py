"""One controller update (batch 1, 3 joints, type reduction included) per variant, and the
controller node's joint-state callback with its message conversion, against a same-run baseline:
the NumPy implementation the kernels replaced (tests/numpy_oracle). Informational: nothing
asserts a speed.

    ./cylarm bench     (or: python bench/bench_controller.py)

The callback is timed as the node runs it, without the executor: sensor_msgs/JointState in
(names, stamp, position, velocity), checks, reference at t, law, std_msgs/Float64MultiArray out
(data filled, not published). 'node today' is the path controller_node._on_state takes
(laws.update, reference(t)); 'fast path' is laws.Controller.step with reference.at(t).
"""
import math
import os
import statistics
import sys
import timeit

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from cylarm_controller_node import laws, schema

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'tests'))
import numpy_oracle  # noqa: E402
from numpy_oracle import laws as oracle_laws  # noqa: E402


def median_us(fn, number=2000, repeat=21):
    return 1e6 * statistics.median(timeit.repeat(fn, number=number, repeat=repeat)) / number


def joint_state():
    msg = JointState()
    msg.name = ['joint1', 'joint2', 'joint3']
    msg.position = [0.1, 0.2, 0.05]
    msg.velocity = [0.05, -0.02, 0.01]
    msg.header.stamp.sec, msg.header.stamp.nanosec = 3, 10_000_000
    return msg


def node_today(p, ref, idx, cmd):
    """controller_node._on_state's arithmetic and conversions with laws.update."""
    state = laws.ControllerState(z=np.zeros(3), t_prev=3.0)

    def callback(msg):
        nonlocal state
        q = np.asarray(msg.position)[idx]
        qd = np.asarray(msg.velocity)[idx]
        if not np.isfinite(q.sum() + qd.sum()):
            return
        t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        r, r_dot, r_ddot = ref(t - 3.0)
        out, state = laws.update(p, state, t, q, qd, r, r_dot, r_ddot)
        cmd.data = out.u.tolist()
    return callback


def fast_path(p, ref, cmd):
    """The same callback on laws.Controller and reference.at (joints already in order)."""
    ctrl = laws.Controller(p)

    def callback(msg):
        pos, vel = msg.position, msg.velocity
        if not math.isfinite(sum(pos) + sum(vel)):
            return
        t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        r = ref.at(t - 3.0)
        out = ctrl.step(t, np.frombuffer(pos), np.frombuffer(vel), r[0], r[1], r[2])
        cmd.data = out[0].tolist()
    return callback


def main():
    rng = np.random.default_rng(0)
    q, qd = np.array([0.1, 0.2, 0.05]), np.array([0.05, -0.02, 0.01])
    r, rd, rdd = q + rng.normal(0, 0.01, 3), qd + rng.normal(0, 0.05, 3), np.zeros(3)
    state = laws.ControllerState(z=np.zeros(3), t_prev=0.0)
    print('controller update, batch 1, 3 joints (median per call): compiled laws.update | '
          'laws.Controller.step | NumPy oracle')
    for v in laws.VARIANTS[:3]:
        values = schema.defaults(v)
        p = schema.controller_params(values)
        ctrl = laws.Controller(p)
        old = numpy_oracle.controller_params(values)
        new_us = median_us(lambda: laws.update(p, state, 0.01, q, qd, r, rd, rdd))
        step_us = median_us(lambda: ctrl.step(0.01, q, qd, r, rd, rdd))
        old_us = median_us(lambda: oracle_laws.update(old, state, 0.01, q, qd, r, rd, rdd),
                           number=200)
        print(f'  {v:8s} {new_us:6.2f} us | {step_us:5.2f} us | {old_us:6.1f} us '
              f'({old_us / new_us:.0f}x)')
    values = schema.defaults('t2fsmc')
    p, ref = schema.controller_params(values), schema.reference_of(values)
    msg, cmd = joint_state(), Float64MultiArray()
    today = node_today(p, ref, np.array([0, 1, 2]), cmd)
    fast = fast_path(p, ref, cmd)
    fast(msg)
    u_fast = list(cmd.data)
    today(msg)
    assert np.allclose(u_fast, cmd.data, rtol=1e-12, atol=1e-12)
    print(f'joint-state callback, t2fsmc, JointState -> Float64MultiArray: node today '
          f'{median_us(lambda: today(msg)):.1f} us, fast path {median_us(lambda: fast(msg)):.1f} us')


if __name__ == '__main__':
    main()
