"""ROS 2 node `cylarm_controller`: runs the selected sliding-mode law on /joint_states.

    ros2 run cylarm_controller_node controller_node [--ros-args --params-file FILE]

A thin adapter: parameters come from the schema, the law is laws.update (batch 1), the
reference is the schema's built-in generator or the latest ~/reference point. Topics, units and
QoS are documented in msgs_docs/.
"""
from __future__ import annotations

import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectoryPoint

from cylarm_sim_node import node_main, ros_params

from . import laws, schema

COMMAND_TOPIC = '/effort_controller/commands'
STATE_TOPIC = '/joint_states'
#: Rows of ~/status, each with one value per joint: data[3 * row + joint].
STATUS_ROWS = ('e', 'e_dot', 'S', 'K_r', 'u_eq', 'u_r', 'u')
# Reliable: in lock-step every state must be answered, and a lost one would stall the loop.
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def _status_layout():
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='quantity:' + ','.join(STATUS_ROWS),
                                          size=len(STATUS_ROWS), stride=3 * len(STATUS_ROWS)),
                      MultiArrayDimension(label='joint', size=3, stride=3)]
    return msg.layout


class ControllerNode(Node):
    def __init__(self, **kwargs):
        super().__init__(schema.NODE_NAME, **kwargs)
        self._declare_from_schema()
        self._values = {p.name: ros_params.plain(self.get_parameter(p.name).value)
                        for p in schema.PARAMS}
        reasons = schema.validate(self._values)
        if reasons:
            raise ValueError('invalid controller parameters: ' + '; '.join(reasons))
        self._ctrl, self._ref, self._joints = self._built(self._values)
        self._pending = None
        self._state = laws.ControllerState.initial()
        self._t0 = None  # stamp of the first joint state: reference time origin
        self._index = None  # cached (names tuple, index array) of the last joint state layout
        self._external_ref = None  # (r, r_dot, r_ddot) from ~/reference
        self._last_state_wall = None
        self._timed_out = False
        self.commands_sent = 0

        self.add_pre_set_parameters_callback(self._pre_set)
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)

        quiet = node_main.publisher_events()
        self._cmd_pub = self.create_publisher(Float64MultiArray, COMMAND_TOPIC, QOS,
                                              event_callbacks=quiet)
        self._status_pub = self.create_publisher(Float64MultiArray, '~/status', QOS,
                                                 event_callbacks=quiet)
        self._status_layout = _status_layout()
        self._cmd_msg = Float64MultiArray()
        self.create_subscription(JointState, STATE_TOPIC, self._on_state, QOS,
                                 event_callbacks=node_main.subscription_events(self, STATE_TOPIC))
        self.create_subscription(JointTrajectoryPoint, '~/reference', self._on_reference, QOS,
                                 event_callbacks=node_main.subscription_events(self, '~/reference'))
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._watchdog = self.create_timer(0.05, self._check_timeout)
        self.get_logger().info(
            f"variant {self._values['variant']}, joints {', '.join(self._values['joints'])}; "
            f'listening on {STATE_TOPIC}, commanding {COMMAND_TOPIC}')

    # ------------------------------------------------------------------ parameters
    def _declare_from_schema(self):
        ros_params.coerce_overrides(self, schema.BY_NAME)
        variant_override = self._parameter_overrides.get('variant')
        variant = variant_override.value if variant_override is not None else None
        base = schema.defaults(variant if variant in laws.VARIANTS else None)
        for p in schema.PARAMS:
            rules = [c.rule for c in schema.CONSTRAINTS if p.name in c.names]
            self.declare_parameter(p.name, base[p.name], ros_params.descriptor(p, rules))

    def _pre_set(self, params):
        return [ros_params.as_double(p, schema.BY_NAME.get(p.name)) for p in params]

    def _on_set(self, params):
        # Only schema parameters are ours to check; rclpy's own (use_sim_time) pass through.
        ours = [p for p in params if p.name in schema.BY_NAME]
        merged = dict(self._values)
        for p in ours:
            merged[p.name] = ros_params.plain(p.value)
        reasons = [r for p in ours if (r := schema.check_value(p.name, merged[p.name]))]
        if not reasons and ours:
            reasons = schema.validate(merged)
        if not reasons and ours:
            try:  # build the new law now, so what goes live is what was checked
                self._pending = self._built(merged)
            except ValueError as exc:
                reasons = [str(exc)]
        if reasons:
            reason = 'rejected, previous values stay in force: ' + '; '.join(reasons)
            self.get_logger().warning(reason)
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _post_set(self, params):
        ours = [p for p in params if p.name in schema.BY_NAME]
        if not ours:
            return
        for p in ours:
            self._values[p.name] = ros_params.plain(p.value)
        self._ctrl, self._ref, self._joints = self._pending
        changed = ', '.join(f'{p.name}={ros_params.plain(p.value)}' for p in ours)
        self.get_logger().info(f'parameters set: {changed} (in force from the next update)')

    @staticmethod
    def _built(values):
        """(law, reference, joints) of a value set; raises ValueError if the math refuses it."""
        return (schema.controller_params(values), schema.reference_of(values),
                tuple(values['joints']))

    # ------------------------------------------------------------------ topics
    def _joint_index(self, names):
        names = tuple(names)
        if self._index is None or self._index[0] != names:
            where = {n: i for i, n in enumerate(names)}
            missing = [j for j in self._joints if j not in where]
            idx = None if missing else np.array([where[j] for j in self._joints])
            self._index = (names, idx, missing)
        return self._index[1], self._index[2]

    def _on_state(self, msg: JointState):
        now = time.monotonic()
        idx, missing = self._joint_index(msg.name)
        log = self.get_logger()
        if idx is None:
            log.warning(f"joint state without joint(s) {', '.join(missing)}: no command "
                        f"(got {', '.join(msg.name) or 'no names'})", throttle_duration_sec=2.0)
            return
        n = len(msg.name)
        if len(msg.position) != n or len(msg.velocity) != n:
            log.warning(f'joint state with {len(msg.position)} positions and '
                        f'{len(msg.velocity)} velocities for {n} names: no command',
                        throttle_duration_sec=2.0)
            return
        q = np.asarray(msg.position)[idx]
        qd = np.asarray(msg.velocity)[idx]
        if not np.isfinite(q.sum() + qd.sum()):  # one check: any nan or inf makes the sum so
            log.warning('joint state with non-finite position or velocity: no command',
                        throttle_duration_sec=2.0)
            return
        t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self._restart_if_needed(t, now)
        self._last_state_wall = now
        if self._external_ref is not None:
            r, r_dot, r_ddot = self._external_ref
        else:
            r, r_dot, r_ddot = self._ref(t - self._t0)
        out, self._state = laws.update(self._ctrl, self._state, t, q, qd, r, r_dot, r_ddot)
        cmd = self._cmd_msg
        cmd.data = out.u.tolist()
        self._cmd_pub.publish(cmd)
        self.commands_sent += 1
        if self._status_pub.get_subscription_count():  # built only for someone who listens
            status = Float64MultiArray(layout=self._status_layout)
            status.data = np.concatenate([getattr(out, row) for row in STATUS_ROWS]).tolist()
            self._status_pub.publish(status)

    def _restart_if_needed(self, t, now):
        """Restart the integrators (no wind-up) after a pause, or when time jumps back."""
        st = self._state
        why = None
        if self._t0 is None:
            why = 'first joint state'
        elif self._timed_out:
            why = 'joint states resumed'
        elif st.t_prev is not None and t < st.t_prev:
            why = f'time went back from {st.t_prev:.3f} s to {t:.3f} s'
        elif st.t_prev is not None and t - st.t_prev > self._values['state_timeout']:
            why = f'{t - st.t_prev:.3f} s gap between joint state stamps'
        if why is None:
            return
        if self._t0 is not None:
            self.get_logger().info(f'integrators restarted: {why}')
        if self._timed_out:
            self._timed_out = False
        self._state = self._state.reset()
        self._t0 = t

    def _check_timeout(self):
        if self._last_state_wall is None or self._timed_out:
            return
        silent = time.monotonic() - self._last_state_wall
        if silent > self._values['state_timeout']:
            self._timed_out = True
            self.get_logger().warning(
                f'no joint state for {silent:.2f} s (state_timeout '
                f"{self._values['state_timeout']:g} s): not commanding until states resume")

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
        self._state = self._state.reset()
        self._t0 = None
        response.success = True
        response.message = 'integrators reset; reference time restarts at the next joint state'
        return response

    # ------------------------------------------------------------------ for tests and tools
    @property
    def values(self) -> dict:
        return dict(self._values)

    @property
    def timed_out(self) -> bool:
        return self._timed_out


def main(args=None):
    return node_main.run(ControllerNode, schema.NODE_NAME, (ValueError,), args)


if __name__ == '__main__':
    raise SystemExit(main())
