"""ROS 2 node `cylarm_controller`: runs the selected sliding-mode law on /joint_states.

    ros2 run cylarm_controller_node controller_node [--ros-args --params-file FILE]

A thin adapter: parameters come from the schema (through ros_params.SchemaParameters), the
law is laws.Controller (batch 1, the compiled kernels.law), the reference is the schema's
built-in generator or the latest ~/reference point. Run as an executable, /joint_states is served
from a thread of its own (loop_thread.LoopSubscription) with everything else on the executor;
one lock keeps the two apart. States are taken and commands published as serialized bytes
(cdr.py), so no rclpy message object is built per period. Topics, units, QoS, the lock-step
answer tag, the safe command and the diagnostics are documented in msgs_docs/.
"""
from __future__ import annotations

if __name__ == '__main__':  # an executable: a signal during the imports below exits 0
    from cylarm_common.exits import exit_on_signals
    exit_on_signals()

import threading
import time
from typing import Callable, NamedTuple

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectoryPoint


from cylarm_common import cdr, node_main, ros_params
from cylarm_common.arrays import all_finite
from cylarm_common.loop_thread import LoopSubscription, locked
from cylarm_common.interface import (COMMAND_TOPIC, DIAGNOSTICS_TOPIC, PUBLISH_QOS, QOS,
                                       STATE_TOPIC, answer_label, stamp_ns)

from . import kernels, laws, schema

__all__ = ['ControllerNode', 'QOS', 'STATUS_ROWS', 'main']
#: Rows of ~/status, each with one value per joint: data[3 * row + joint].
STATUS_ROWS = ('e', 'e_dot', 'S', 'K_r', 'u_eq', 'u_r', 'u')
#: The effective state_timeout is never below this many state periods (msgs_docs/README.md).
MIN_TIMEOUT_PERIODS = 2.0
DIAGNOSTIC_PERIOD = 1.0  # s (wall clock)
#: The law output rows (kernels.U ...) in the order of STATUS_ROWS.
_STATUS_ORDER = [kernels.E, kernels.E_DOT, kernels.S, kernels.K_R, kernels.U_EQ, kernels.U_R,
                 kernels.U]


class LiveSet(NamedTuple):
    """What a validated parameter set puts in force, typed (built by ControllerNode._built)."""

    law: laws.Controller
    reference: Callable  # t -> (r, r_dot, r_ddot) rows of a buffer, t from the reference origin [s]
    joints: tuple[str, ...]
    variant: str
    state_timeout: float  # [s]


def _status_layout(ns: int):
    """[quantity 7, joint 3, answer tag 1]: the last dimension, of size 1 (it changes no
    offset: data[3 * row + joint]), names the state this status answers, as the command does."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='quantity:' + ','.join(STATUS_ROWS),
                                          size=len(STATUS_ROWS), stride=3 * len(STATUS_ROWS)),
                      MultiArrayDimension(label='joint', size=3, stride=3),
                      MultiArrayDimension(label=answer_label(ns), size=1, stride=1)]
    return msg.layout


class ControllerNode(Node):
    """The controller node. With `loop_thread` (the executable) /joint_states is served from a
    thread of its own; without it (tests that spin the node themselves) by the executor."""

    def __init__(self, *, loop_thread: bool = False, **kwargs):
        super().__init__(schema.NODE_NAME, **kwargs)
        # Held by every callback that touches the loop's state: the state callback may run in
        # the loop thread while the executor runs timers, services and parameter sets.
        self.lock = threading.Lock()
        self._period = None  # smallest positive stamp step seen: the state period
        # The loop's topics first, so that DDS discovers them while the parameters are checked
        # and the kernels load; no callback runs before the end of __init__ (the loop thread
        # starts there, the executor spins after it).
        quiet = node_main.publisher_events()
        self._cmd_pub = self.create_publisher(Float64MultiArray, COMMAND_TOPIC, PUBLISH_QOS,
                                              event_callbacks=quiet)
        self._status_pub = self.create_publisher(Float64MultiArray, '~/status', PUBLISH_QOS,
                                                 event_callbacks=quiet)
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, QOS,
                                               event_callbacks=quiet)
        self._state_reader, self._command_writer = cdr.JointStateReader(), cdr.CommandWriter()
        self._q = np.empty(3)
        self._qd = np.empty(3)
        events = node_main.subscription_events(self, STATE_TOPIC)
        self._loop = None
        if loop_thread:
            self._loop = LoopSubscription(
                self, JointState, STATE_TOPIC, self._on_state, QOS, lock=self.lock,
                event_callbacks=events, read=(self._state_reader.read, self._on_joint_state))
        else:
            self.create_subscription(JointState, STATE_TOPIC, self._locked(self._on_state), QOS,
                                     event_callbacks=events)
        variant = self._parameter_overrides.get('variant')
        variant = variant.value if variant is not None else None
        self.params = ros_params.SchemaParameters(
            self, schema.PARAMS, schema.CONSTRAINTS, build=self._built, on_commit=self._on_commit,
            initial=schema.defaults(variant if variant in laws.VARIANTS else None))
        live = self.params.built
        self._law, self._ref, self._joints = live.law, live.reference, live.joints
        # Load the compiled law and reference now, not in the first state callback.
        self._law.step(0.0, *self._ref(0.0), *np.zeros((2, 3)))
        self._law.reset()
        self._t0 = None  # stamp of the first joint state: reference time origin
        self._index = None  # cached (names tuple, index array) of the last joint state layout
        self._external_ref = None  # (r, r_dot, r_ddot) from ~/reference
        self._last_state_wall = None
        self._timed_out = False
        self._warned_period = False
        self.commands_sent = 0
        self.nonfinite_outputs = 0
        self.restarts = 0
        self._diag_mark = (0, 0)

        self.create_subscription(JointTrajectoryPoint, '~/reference',
                                 self._locked(self._on_reference), QOS,
                                 event_callbacks=node_main.subscription_events(self, '~/reference'))
        self.create_service(Trigger, '~/reset', self._locked(self._on_reset))
        self._timeout_timer = self.create_timer(0.05, self._locked(self._check_timeout))
        self.create_timer(DIAGNOSTIC_PERIOD, self._locked(self._publish_diagnostics))
        if self._loop is not None:
            self._loop.start()
        self.get_logger().info(
            f"variant {live.variant}, joints {', '.join(live.joints)}; "
            f'listening on {STATE_TOPIC}, commanding {COMMAND_TOPIC}')

    def _locked(self, callback):
        return locked(self.lock, callback)

    def destroy_node(self):
        if self._loop is not None:
            self._loop.close()
        return super().destroy_node()

    # ------------------------------------------------------------------ parameters
    def _built(self, values) -> LiveSet:
        """The LiveSet of a value set; ValueError if the math refuses it, the law is not
        numerically sound, or state_timeout is not above the measured state period."""
        if self._period is not None and values['state_timeout'] <= self._period:
            raise ValueError(f"state_timeout = {values['state_timeout']:g} s is not above the "
                             f'state period {self._period:g} s measured from the stamps')
        law = schema.controller_params(values)
        why = schema.unsound(law)
        if why is not None:
            raise ValueError(why)
        ref = schema.reference_of(values)
        return LiveSet(law=laws.Controller(law, reference=ref), reference=ref.rows,
                       joints=tuple(values['joints']),
                       variant=values['variant'], state_timeout=float(values['state_timeout']))

    def _on_commit(self, names):
        """The committed set goes live; the integral and its time carry over."""
        live = self.params.built
        with self.lock:
            live.law.z[:] = self._law.z
            live.law.t_prev = self._law.t_prev
            self._law, self._ref, self._joints = live.law, live.reference, live.joints

    def _state_timeout(self) -> float:
        """state_timeout, but never below MIN_TIMEOUT_PERIODS state periods."""
        timeout = self.params.built.state_timeout
        if self._period is not None and timeout <= self._period:
            if not self._warned_period:
                self._warned_period = True
                self.get_logger().warning(
                    f'state_timeout {timeout:g} s is not above the state period '
                    f'{self._period:g} s: using {MIN_TIMEOUT_PERIODS:g} periods until it is raised')
            return MIN_TIMEOUT_PERIODS * self._period
        return timeout

    # ------------------------------------------------------------------ topics
    def _joint_index(self, names):
        """(index of each of our joints in `names` (None if the order is ours), missing)."""
        if self._index is None or self._index[0] != names or self._index[3] != self._joints:
            where = {n: i for i, n in enumerate(names)}
            missing = [j for j in self._joints if j not in where]
            idx = [where[j] for j in self._joints] if not missing else None
            identity = idx is not None and idx == list(range(len(self._joints)))
            self._index = (list(names), idx, missing, self._joints, identity)
        return self._index[1], self._index[2], self._index[4]

    def _on_state(self, msg: JointState):
        self._on_joint_state(stamp_ns(msg.header.stamp), msg.name, msg.position, msg.velocity)

    def _on_joint_state(self, ns: int, names, position, velocity):
        """One joint state: position and velocity are float64 buffers in the order of names."""
        now = time.monotonic()
        idx, missing, identity = self._joint_index(names)
        if idx is None:
            self.get_logger().warning(
                f"joint state without joint(s) {', '.join(missing)}: no command "
                f"(got {', '.join(names) or 'no names'})", throttle_duration_sec=2.0)
            return
        n = len(names)
        if len(position) != n or len(velocity) != n:
            self.get_logger().warning(
                f'joint state with {len(position)} positions and {len(velocity)} velocities '
                f'for {n} names: no command', throttle_duration_sec=2.0)
            return
        q, qd = self._q, self._qd
        if identity:
            q[:] = np.frombuffer(position, dtype=float)
            qd[:] = np.frombuffer(velocity, dtype=float)
        else:
            q[:] = [position[i] for i in idx]
            qd[:] = [velocity[i] for i in idx]
        if not (all_finite(q) and all_finite(qd)):
            self.get_logger().warning('joint state with non-finite position or velocity: '
                                      'no command', throttle_duration_sec=2.0)
            return
        t = 1e-9 * ns
        self._restart_if_needed(t, now)
        self._last_state_wall = now
        if self._external_ref is not None:
            out = self._law.step(t, q, qd, *self._external_ref)
        else:
            out = self._law.step_reference(t, t - self._t0, q, qd)
        u = out[kernels.U]
        if not all_finite(u):
            u = self._safe_command(out)
        # the lock-step tag in dim[0].label: which state this answers
        self._cmd_pub.publish(self._command_writer.pack(answer_label(ns), u))
        self.commands_sent += 1
        if self._status_pub.get_subscription_count():  # built only for someone who listens
            status = Float64MultiArray(layout=_status_layout(ns))
            status.data = out[_STATUS_ORDER].ravel().tolist()
            self._status_pub.publish(status)

    def _safe_command(self, out) -> list:
        """Zero effort in place of a non-finite output; integrators restart if they broke."""
        self.nonfinite_outputs += 1
        self.get_logger().error(
            f'non-finite effort {out[kernels.U].tolist()} from the law (e = '
            f'{out[kernels.E].tolist()}, e_dot = {out[kernels.E_DOT].tolist()}): sending zero '
            'effort instead', throttle_duration_sec=1.0)
        if not all_finite(self._law.z):
            self._law.reset()
        return [0.0, 0.0, 0.0]

    def _restart_if_needed(self, t, now):
        """Restart the integrators (no wind-up) after a pause in the stamps, or when time jumps
        back. The integral advances by stamp time, so a wall-clock pause with continuous stamps
        (a paused lock-step simulator) winds nothing up and restarts nothing.

        The reference keeps its time origin, except when time went back (a new episode).
        """
        t_prev = self._law.t_prev
        why = None
        new_origin = False
        if self._timed_out:
            self._timed_out = False
            self.get_logger().info('joint states resumed')
        if self._t0 is None:
            why, new_origin = 'first joint state', True
        elif t_prev is not None and t < t_prev:
            why, new_origin = f'time went back from {t_prev:.3f} s to {t:.3f} s', True
        elif t_prev is not None and t > t_prev:
            gap = t - t_prev
            if self._period is None or gap < self._period:
                self._period = gap
            if gap > self._state_timeout():
                why = f'{gap:.3f} s gap between joint state stamps'
        if new_origin:
            self._period = None
        if why is None:
            return
        if self._t0 is not None:
            self.restarts += 1
            self.get_logger().info(f'integrators restarted: {why}')
        self._law.reset()
        if new_origin:
            self._t0 = t

    def _check_timeout(self):
        if self._last_state_wall is None or self._timed_out:
            return
        silent = time.monotonic() - self._last_state_wall
        if silent > self._state_timeout():
            self._timed_out = True
            self.get_logger().warning(
                f'no joint state for {silent:.2f} s (state_timeout '
                f"{self._state_timeout():g} s): not commanding until states resume")

    def _on_reference(self, msg: JointTrajectoryPoint):
        def field(values, name, required):
            if len(values) == 0 and not required:
                return np.zeros(3)
            a = np.asarray(values, dtype=float)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise ValueError(f'{name} must hold 3 finite values, got {list(values)}')
            return a
        try:
            ref = (field(msg.positions, 'positions', True),
                   field(msg.velocities, 'velocities', False),
                   field(msg.accelerations, 'accelerations', False))
        except ValueError as exc:
            self.get_logger().warning(f'~/reference rejected, previous reference stays: {exc}',
                                      throttle_duration_sec=2.0)
            return
        if self._external_ref is None:
            self.get_logger().info('~/reference received: it overrides the built-in reference')
        self._external_ref = ref

    def _on_reset(self, request, response):
        self._law.reset()
        self._t0 = None
        response.success = True
        response.message = 'integrators reset; reference time restarts at the next joint state'
        return response

    # ------------------------------------------------------------------ diagnostics
    def diagnostic_status(self) -> DiagnosticStatus:
        """The 'cylarm_controller' status over the last diagnostics period."""
        sent0, nonfinite0 = self._diag_mark
        self._diag_mark = (self.commands_sent, self.nonfinite_outputs)
        problems = []
        level = DiagnosticStatus.OK
        if self.nonfinite_outputs > nonfinite0:
            level = DiagnosticStatus.ERROR
            problems.append(f'{self.nonfinite_outputs - nonfinite0} non-finite law outputs '
                            'replaced by zero effort in the last period')
        if self._timed_out:
            level = max(level, DiagnosticStatus.WARN)
            problems.append('no joint states (state_timeout): not commanding')
        values = {
            'variant': self.params.built.variant,
            'commands_sent': str(self.commands_sent),
            'commands_last_period': str(self.commands_sent - sent0),
            'nonfinite_outputs': str(self.nonfinite_outputs),
            'integrator_restarts': str(self.restarts),
            'state_period': 'nan' if self._period is None else f'{self._period:g}',
            'state_timeout_effective': f'{self._state_timeout():g}',
            'timed_out': str(self._timed_out).lower(),
        }
        return DiagnosticStatus(level=level, name=schema.NODE_NAME,
                                message='; '.join(problems) or 'running',
                                hardware_id='cylindrical arm controller',
                                values=[KeyValue(key=k, value=v) for k, v in values.items()])

    def _publish_diagnostics(self):
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [self.diagnostic_status()]
        self._diag_pub.publish(msg)

    # ------------------------------------------------------------------ for tests and tools
    @property
    def values(self) -> dict:
        return dict(self.params.values)

    @property
    def timed_out(self) -> bool:
        return self._timed_out

    @property
    def reference_origin(self) -> float | None:
        """The stamp the reference time counts from (None before the first state)."""
        return self._t0


def main(args=None):
    return node_main.run(lambda: ControllerNode(loop_thread=True), schema.NODE_NAME, args=args)


if __name__ == '__main__':
    from cylarm_common.exits import run_main
    run_main(main)
