"""ROS 2 node `cylarm_sim`: the simulated cylindrical arm behind a ros2_control-like interface.

    ros2 run cylarm_sim_node sim_node [--ros-args -p mode:=realtime -p duration:=20.0 ...]

A thin adapter: parameters, topics, timers and message conversion. All physics is plant.step
(one arm, no batch axes); nothing of dynamics.py or plant.py is re-implemented here.

Interface
---------
- publishes ``/joint_states`` (sensor_msgs/JointState, reliable, depth 10): names from the
  ``joints`` parameter, position (rad, m, m), velocity (rad/s, m/s, m/s), effort (N m, N, N) =
  the effort actually applied (after saturation) during the period that ENDS at this state
  (zeros at t = 0 and after ~/reset); header.stamp = simulation time k*dt, frame_id ''.
- publishes ``/clock`` (rosgraph_msgs/Clock, reliable, depth 10) with every state, while it has
  subscribers (nodes with use_sim_time).
- subscribes ``/effort_controller/commands`` (std_msgs/Float64MultiArray, reliable, depth 10),
  data[i] for joints[i] (the ros2_control effort controller convention). A command with any
  non-finite entry, the wrong length or no entries is rejected whole: the last good command
  stays in force and a per-reason counter increments. Finite commands of any size are accepted
  and saturate to +-limits.effort inside plant.step.
- service ``~/reset`` (std_srvs/Trigger): state back to initial.q / initial.qd, t = 0, end-stop
  hit counters cleared, done flag cleared, held command cleared (zero effort until the next
  command); rejected-command, ignored-command and command-timeout counters are kept.
- publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) every ``diagnostic_period``
  (1 s wall): one status named 'cylarm_sim', see `SimNode.diagnostic_status`.

Modes (parameter ``mode``)
--------------------------
lockstep (default): the sim publishes state k, waits for ONE valid command, advances exactly
``dt`` with it, publishes state k+1, and so on, as fast as messages go (each step happens in the
command callback). Start-up and ~/reset handshake: until a valid command arrives the current
state is re-published every ``lockstep_republish_period`` (so a controller started late gets
it). A controller that answers every state may then answer several copies of that state; an
answer taken for the next state would put two commands in flight for good (every later command
one period stale). So the first valid command only tells the sim that a controller is there:
the sim ignores commands for ``lockstep_sync_window`` (0.05 s), publishes the current state once
more, and steps on the next valid command. ``lockstep_sync_window:=0.0`` steps on that first
command directly. Commands that arrive while none is awaited (in the sync window, or after the
episode ended) are validated and counted but do not step. A rejected command does not step
either; if no valid command follows within ``lockstep_republish_period`` the current state is
re-published once per period, so a controller that answers states resumes the loop.

realtime: a wall-clock (steady) timer at ``publish_rate`` advances 1/publish_rate holding the
last good command. No valid command for ``command_timeout`` zeroes the effort (logged once)
until the next valid command (logged once). ``dt`` is not used in this mode.

In both modes ``duration`` > 0 ends the episode when t reaches it: stepping stops, the final
state has been published, "episode complete" is logged and `done` is set (until ~/reset).

Timers run on the steady clock, so use_sim_time (even following this node's own /clock) does
not stall them.

Parameter conventions
---------------------
Joint arrays hold 3 values in joint order. Integer values given for double parameters (YAML
``5`` or ``[1, 2, 3]``, as ``ros2 param set`` sends them) are converted to doubles. End stops:
ROS parameters cannot hold inf, so limits.q_min <= -1e9 means "no lower stop" and
limits.q_max >= 1e9 "no upper stop" (joint 1, revolute, has none by default). Plant, disturbance
and limit parameters and substeps may change while running and apply from the next step;
initial.q / initial.qd apply at the next ~/reset; duration and command_timeout apply at once.
"""
from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from . import node_main, paramspec, plant, robot_description, ros_params
from .paramspec import Param, check_value
from .dynamics import NOMINAL_INERTIAS, NOMINAL_MASSES, PlantParams

NODE_NAME = 'cylarm_sim'
STATE_TOPIC = '/joint_states'
COMMAND_TOPIC = '/effort_controller/commands'
CLOCK_TOPIC = '/clock'
DIAGNOSTICS_TOPIC = '/diagnostics'
MODES = ('lockstep', 'realtime')
DEFAULT_JOINTS = ('joint1', 'joint2', 'joint3')
#: |end stop| at or beyond this means "no stop" (ROS parameters cannot hold inf).
NO_STOP = 1e9
#: Reliable: in lock-step a lost state or command would stall the loop.
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
REJECT_REASONS = ('nonfinite', 'wrong_length', 'empty')
WARN_THROTTLE_SEC = 1.0


def _p(name, default, description, lower=None, upper=None, **kw) -> Param:
    """A simulator parameter; its type comes from the default, joint arrays hold 3 values."""
    length = 3 if isinstance(default, list) else None
    return Param(name, None, default, description, lower=lower, upper=upper, length=length, **kw)


_J = 'per joint; '
PARAMS: tuple[Param, ...] = (
    _p('joints', list(DEFAULT_JOINTS),
       'Joint names in /joint_states and the order of command data: theta1 (revolute), '
       'l_c2, l_c3 (prismatic).', read_only=True),
    _p('mode', 'lockstep',
       'lockstep: one step per command, as fast as messages go; realtime: wall-clock steps '
       'at publish_rate holding the last good command.', read_only=True, choices=MODES),
    _p('dt', 0.01, 'Control period of lock-step mode [s].', 1e-6, 1.0,
       strict_lower=True, read_only=True),
    _p('publish_rate', 100.0, 'Step and publish rate of realtime mode [Hz]; the step is '
       '1/publish_rate.', 0.1, 10000.0, read_only=True),
    _p('substeps', plant.DEFAULT_SUBSTEPS, 'RK4 substeps per control period.', 1, 1000),
    _p('duration', 0.0, 'Episode length [s]; 0 runs forever. At t >= duration stepping '
       'stops until ~/reset.', 0.0, 1e7),
    _p('command_timeout', 0.1, 'Realtime mode: without a valid command for this long the '
       'effort is zero [s].', 1e-3, 3600.0),
    _p('lockstep_republish_period', 0.2, 'Lock-step mode: period of re-publishing the '
       'current state while waiting for the first command [s].', 1e-3, 60.0,
       read_only=True),
    _p('lockstep_sync_window', 0.05, 'Lock-step mode: after the first command (start, '
       '~/reset) commands are ignored for this long, then the state is published again; '
       '0 steps on the first command [s].', 0.0, 10.0, read_only=True),
    _p('wait_for_subscribers', 0, 'Lock-step mode: do not start the episode before '
       f'{STATE_TOPIC} has at least this many subscribers (e.g. the controller and a '
       'recorder), so none misses its first states.', 0, 100, read_only=True),
    _p('diagnostic_period', 1.0, 'Period of /diagnostics [s] (wall clock).', 0.01, 3600.0,
       read_only=True),
    _p('plant.m', list(NOMINAL_MASSES), _J + 'link masses m1, m2, m3 [kg] (Table 2).',
       1e-6, 1e3, strict_lower=True),
    _p('plant.J', list(NOMINAL_INERTIAS), _J + 'link inertias J1, J2, J3 [kg m^2] '
       '(Table 2).', 1e-9, 1e3, strict_lower=True),
    _p('plant.m_scale', [1.0] * 3, _J + 'true/nominal mass ratio of the simulated plant '
       '(uncertainty, Eq. 29-30; the controller keeps the nominal model).', 0.5, 1.5),
    _p('plant.J_scale', [1.0] * 3, _J + 'true/nominal inertia ratio (Eq. 29-30).', 0.5, 1.5),
    _p('disturbance.sine_amplitude', [0.0] * 3, _J + 'd(t) sine amplitude [N m or N] '
       '(Eq. 3).', -1e4, 1e4),
    _p('disturbance.sine_omega', [0.0] * 3, _J + 'd(t) sine angular frequency [rad/s].',
       0.0, 1e5),
    _p('disturbance.sine_phase', [0.0] * 3, _J + 'd(t) sine phase [rad].', -1e3, 1e3),
    _p('disturbance.step_magnitude', [0.0] * 3, _J + 'd(t) step magnitude [N m or N].',
       -1e4, 1e4),
    _p('disturbance.step_time', [0.0] * 3, _J + 'd(t) step onset [s].', 0.0, 1e7),
    _p('limits.effort', list(plant.DEFAULT_EFFORT_LIMIT), _J + 'actuator saturation '
       '|tau| <= limit [N m or N].', 0.0, 1e6),
    _p('limits.q_min', [-NO_STOP if math.isinf(v) else v for v in plant.DEFAULT_Q_MIN],
       _J + f'lower end stop [rad or m]; <= -{NO_STOP:g} means none.', -NO_STOP, NO_STOP),
    _p('limits.q_max', [NO_STOP if math.isinf(v) else v for v in plant.DEFAULT_Q_MAX],
       _J + f'upper end stop [rad or m]; >= {NO_STOP:g} means none.', -NO_STOP, NO_STOP),
    _p('initial.q', [0.0] * 3, _J + 'initial position at start and ~/reset [rad or m].',
       -1e6, 1e6),
    _p('initial.qd', [0.0] * 3, _J + 'initial velocity at start and ~/reset [rad/s or m/s].',
       -1e6, 1e6),
)
BY_NAME = {p.name: p for p in PARAMS}
_CONSTRAINTS = ((('limits.q_min', 'limits.q_max'), 'limits.q_min < limits.q_max per joint'),)
_CONFIG_PREFIXES = ('plant.', 'disturbance.', 'limits.')


def config_from_values(v: dict) -> plant.PlantConfig:
    """The plant.PlantConfig of a dict of this node's parameter values."""
    q_min = np.array(v['limits.q_min'], dtype=float)
    q_max = np.array(v['limits.q_max'], dtype=float)
    cfg = plant.PlantConfig(
        params=PlantParams(m=v['plant.m'], J=v['plant.J']),
        disturbance=plant.Disturbance(
            sine_amplitude=v['disturbance.sine_amplitude'],
            sine_omega=v['disturbance.sine_omega'],
            sine_phase=v['disturbance.sine_phase'],
            step_magnitude=v['disturbance.step_magnitude'],
            step_time=v['disturbance.step_time']),
        effort_limit=v['limits.effort'],
        q_min=np.where(q_min <= -NO_STOP, -np.inf, q_min),
        q_max=np.where(q_max >= NO_STOP, np.inf, q_max),
        substeps=int(v['substeps']))
    return cfg.with_uncertainty(v['plant.m_scale'], v['plant.J_scale'])


def _stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class SimNode(Node):
    """The simulator node. Read-only attributes for tests and tools are listed at the end."""

    def __init__(self, node_name: str = NODE_NAME, *, context=None, **kwargs):
        overrides = kwargs.pop('parameter_overrides', None)
        if overrides is not None:
            kwargs['parameter_overrides'] = [ros_params.as_double(p, BY_NAME.get(p.name))
                                             for p in overrides]
        super().__init__(node_name, context=context, **kwargs)
        self._ready = False
        self._values: dict[str, Any] = {}
        self._declare()
        self._ready = True
        v = self._values
        self._joints = tuple(v['joints'])
        self._mode = v['mode']
        self._lockstep = self._mode == 'lockstep'
        self._dt = float(v['dt']) if self._lockstep else 1.0 / float(v['publish_rate'])
        self._dt_ns = round(self._dt * 1e9)
        self._config = config_from_values(v)

        # Counters survive ~/reset (the end-stop hits live in the plant state and do not).
        self._rejected = dict.fromkeys(REJECT_REASONS, 0)
        self._last_rejection = ''
        self._last_warned = dict.fromkeys(REJECT_REASONS, -math.inf)
        self._ignored = 0
        self._command_timeouts = 0
        self._last_command = None  # np.ndarray (3,) of the last valid command, or None
        self._command_wall = None  # time.monotonic() of the last valid command
        self._watchdog_ok = self._lockstep  # realtime: 'timeout' until the first command

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        quiet = node_main.publisher_events()
        self._state_pub = self.create_publisher(JointState, STATE_TOPIC, QOS, event_callbacks=quiet)
        self._clock_pub = self.create_publisher(ClockMsg, CLOCK_TOPIC, QOS, event_callbacks=quiet)
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, QOS,
                                               event_callbacks=quiet)
        self._cmd_sub = self.create_subscription(
            Float64MultiArray, COMMAND_TOPIC, self._on_command, QOS,
            event_callbacks=node_main.subscription_events(self, COMMAND_TOPIC))
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._description_pub = robot_description.advertise(self, v)
        self._state_msg = JointState()
        self._state_msg.name = list(self._joints)
        self._clock_msg = ClockMsg()

        self._republish_timer = self._sync_timer = self._step_timer = None
        if self._lockstep:
            self._republish_timer = self.create_timer(
                v['lockstep_republish_period'], self._on_republish_timer, clock=steady)
            self._sync_timer = self.create_timer(
                max(v['lockstep_sync_window'], 1e-3), self._on_sync_timer, clock=steady,
                autostart=False)
        else:
            self._step_timer = self.create_timer(self._dt, self._on_step_timer, clock=steady)
        self.create_timer(v['diagnostic_period'], self._publish_diagnostics, clock=steady)

        self._reset_state()
        self._diag_mark = (time.monotonic(), 0, dict(self._rejected), 0)
        self._rtf = float('nan')
        # Real-time answer statistics: was state k answered before step k+1, and how fast.
        self._published_at = None  # time.monotonic() of the last state not yet answered
        self._answered = self._missed = 0
        self._latencies: list[float] = []  # since the last diagnostics message
        self._publish_state()
        self.get_logger().info(
            f"{self._mode} mode, step {self._dt:g} s, joints {', '.join(self._joints)}; "
            f'publishing {STATE_TOPIC} and {CLOCK_TOPIC}, listening on {COMMAND_TOPIC}')

    # ------------------------------------------------------------------ parameters
    def _declare(self):
        ros_params.coerce_overrides(self, BY_NAME)
        self.add_pre_set_parameters_callback(self._pre_set)
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)
        for p in PARAMS:
            rules = [rule for names, rule in _CONSTRAINTS if p.name in names]
            self.declare_parameter(p.name, p.default, ros_params.descriptor(p, rules))

    def _pre_set(self, params):
        return [ros_params.as_double(p, BY_NAME.get(p.name)) for p in params]

    def _on_set(self, params) -> SetParametersResult:
        merged = dict(self._values)
        for p in params:
            if p.name in BY_NAME:
                merged[p.name] = ros_params.plain(p.value)
        reasons = [r for p in params if p.name in BY_NAME
                   and (r := check_value(BY_NAME[p.name], merged[p.name]))]
        names = {p.name for p in params}
        if not reasons and 'limits.q_min' in merged and 'limits.q_max' in merged \
                and names & {'limits.q_min', 'limits.q_max'}:
            bad = [i for i, (lo, hi) in enumerate(zip(merged['limits.q_min'],
                                                      merged['limits.q_max'])) if not lo < hi]
            if bad:
                reasons.append('limits.q_min must be < limits.q_max, not for joint(s) '
                               + ', '.join(str(i) for i in bad))
        if reasons:
            reason = '; '.join(reasons)
            if self._ready:
                self.get_logger().warning(f'parameters rejected: {reason}')
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _post_set(self, params):
        for p in params:
            if p.name in BY_NAME:
                self._values[p.name] = ros_params.plain(p.value)
        if not self._ready:
            return
        if any(p.name.startswith(_CONFIG_PREFIXES) or p.name == 'substeps' for p in params):
            self._config = config_from_values(self._values)
        changed = ', '.join(f'{p.name}={ros_params.plain(p.value)}' for p in params)
        self.get_logger().info(f'parameters set: {changed}')

    # ------------------------------------------------------------------ stepping
    def _reset_state(self):
        v = self._values
        self._state = plant.PlantState.initial(v['initial.q'], v['initial.qd'])
        self._k = 0
        self._applied = np.zeros(3)
        self._done = False
        self._last_command = None
        self._stalled = False
        if self._lockstep:
            self._phase = 'discovery'
            self._sync_timer.cancel()
            self._republish_timer.reset()
        elif self._step_timer.is_canceled():
            self._step_timer.reset()

    def _duration_reached(self) -> bool:
        duration = self._values['duration']
        return duration > 0 and self._k * self._dt >= duration - 1e-9 * self._dt

    def _advance(self, tau) -> None:
        """One control period with effort `tau` held, then publish (plant.step does it all)."""
        if self._done:
            return
        if self._duration_reached():  # duration lowered below t while running
            self._finish()
            return
        self._state, self._applied = plant.step(self._state, tau, self._dt, self._config)
        self._k += 1
        self._publish_state()
        if self._duration_reached():
            self._finish()

    def _finish(self):
        self._done = True
        if self._lockstep:
            self._phase = 'done'
            self._republish_timer.cancel()
        else:
            self._step_timer.cancel()
        self.get_logger().info(f'episode complete: t = {self.t:g} s after {self._k} steps')

    def _publish_state(self):
        ns = self._k * self._dt_ns
        msg = self._state_msg
        msg.header.stamp = _stamp(ns)
        msg.position = self._state.q.tolist()
        msg.velocity = self._state.qd.tolist()
        msg.effort = self._applied.tolist()
        self._state_pub.publish(msg)
        if not self._lockstep:
            self._published_at = time.monotonic()
        if self._clock_pub.get_subscription_count():  # use_sim_time nodes listen to /clock
            self._clock_msg.clock = msg.header.stamp
            self._clock_pub.publish(self._clock_msg)

    # ------------------------------------------------------------------ commands
    def _validate(self, data) -> np.ndarray | None:
        n = len(data)
        if n == 0:
            return self._reject('empty', 'rejected command: no entries, expected 3 (joints '
                                + ', '.join(self._joints) + ')')
        if n != len(self._joints):
            return self._reject('wrong_length', f'rejected command: {n} entries, expected 3 '
                                '(joints ' + ', '.join(self._joints) + ')')
        tau = np.array(data, dtype=float)
        finite = np.isfinite(tau)
        if not finite.all():
            bad = ', '.join(f'data[{i}] is {tau[i]}' for i in np.flatnonzero(~finite))
            return self._reject('nonfinite', f'rejected command: {bad}')
        return tau

    def _reject(self, reason: str, text: str) -> None:
        self._rejected[reason] += 1
        self._last_rejection = text
        now = time.monotonic()
        # Throttled per reason, so one kind of bad command does not hide another.
        if now - self._last_warned[reason] >= WARN_THROTTLE_SEC:
            self._last_warned[reason] = now
            holds = ('lock-step waits for a valid command' if self._lockstep
                     else 'the last good command stays in force')
            self.get_logger().warning(
                f'{text}; {holds} ({self._rejected[reason]} rejected for {reason} so far)')
        return None

    def _on_command(self, msg: Float64MultiArray):
        tau = self._validate(msg.data)
        if tau is None:
            if self._lockstep and self._phase == 'running' and not self._stalled:
                self._stalled = True
                self._republish_timer.reset()
            return
        self._last_command = tau
        self._command_wall = time.monotonic()
        if self._published_at is not None:
            self._latencies.append(self._command_wall - self._published_at)
            self._answered += 1
            self._published_at = None
        if not self._lockstep:
            if not self._watchdog_ok:
                self._watchdog_ok = True
                self.get_logger().info('valid command received: applying commands'
                                       + (' again' if self._command_timeouts else ''))
            return
        if self._phase == 'running':
            if self._stalled:
                self._stalled = False
                self._republish_timer.cancel()
            self._advance(tau)
        elif self._phase == 'discovery':
            if self._state_pub.get_subscription_count() < self._values['wait_for_subscribers']:
                self._ignored += 1  # keep re-publishing until every listener is matched
                return
            self._republish_timer.cancel()
            if self._values['lockstep_sync_window'] > 0:
                self._phase = 'sync'
                self._ignored += 1
                self._sync_timer.reset()
            else:
                self._phase = 'running'
                self._advance(tau)
        else:  # 'sync' or 'done': no command awaited
            self._ignored += 1

    def _on_republish_timer(self):
        if self._phase == 'discovery' or (self._phase == 'running' and self._stalled):
            self._publish_state()
        else:
            self._republish_timer.cancel()

    def _on_sync_timer(self):
        self._sync_timer.cancel()
        if self._phase == 'sync':
            self._phase = 'running'
            self._publish_state()

    def _take_pending_commands(self):
        """Handle commands that arrived but wait behind this timer in the executor.

        rclpy's executor runs a node's ready timers before its ready subscriptions, so at high
        rates a command that arrived in time would otherwise be applied one period late.
        """
        sub = self._cmd_sub
        with sub.handle:
            while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                self._on_command(taken[0])

    def _on_step_timer(self):
        self._take_pending_commands()
        if self._published_at is not None:  # the last state got no answer within its period
            self._missed += 1
            self._published_at = None
        if self._command_wall is None or \
                time.monotonic() - self._command_wall > self._values['command_timeout']:
            if self._watchdog_ok:
                self._watchdog_ok = False
                self._command_timeouts += 1
                self.get_logger().warning(
                    f"command timeout: no valid command for {self._values['command_timeout']:g}"
                    ' s, zero effort until the next one')
            tau = np.zeros(3)
        else:
            tau = self._last_command if self._last_command is not None else np.zeros(3)
        self._advance(tau)

    # ------------------------------------------------------------------ service
    def _on_reset(self, request, response):
        self._reset_state()
        self._publish_state()
        response.success = True
        response.message = (f"reset to q = {self._values['initial.q']}, "
                            f"qd = {self._values['initial.qd']}, t = 0")
        self.get_logger().info(response.message)
        return response

    # ------------------------------------------------------------------ diagnostics
    def diagnostic_status(self) -> DiagnosticStatus:
        """The 'cylarm_sim' status; also updates the real-time factor over the last period."""
        now = time.monotonic()
        wall0, k0, rejected0, timeouts0 = self._diag_mark
        steps = self._k - k0 if self._k >= k0 else self._k  # a reset in between
        if now > wall0:
            self._rtf = steps * self._dt / (now - wall0)
        self._diag_mark = (now, self._k, dict(self._rejected), self._command_timeouts)
        new_rejections = {r: self._rejected[r] - rejected0[r] for r in REJECT_REASONS}
        problems = []
        if not self._watchdog_ok:
            problems.append('no command yet' if self._command_wall is None
                            else 'command timeout, zero effort')
        elif self._command_timeouts > timeouts0:
            problems.append('command timeout in the last period')
        if any(new_rejections.values()):
            problems.append(', '.join(f'{n} rejected ({r})' for r, n in new_rejections.items()
                                      if n) + f' in the last period: {self._last_rejection}')
        level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        message = '; '.join(problems) if problems else (
            'episode complete' if self._done else 'running')
        values = {
            'mode': self._mode,
            'sim_time': f'{self.t:.6f}',
            'steps': str(self._k),
            'done': str(self._done).lower(),
            'rejected_nonfinite': str(self._rejected['nonfinite']),
            'rejected_wrong_length': str(self._rejected['wrong_length']),
            'rejected_empty': str(self._rejected['empty']),
            'ignored_commands': str(self._ignored),
            'watchdog': 'ok' if self._watchdog_ok else 'timeout',
            'command_timeouts': str(self._command_timeouts),
            'periods_answered': str(self._answered),
            'periods_missed': str(self._missed),
        }
        for name, hits in zip(self._joints, self.endstop_hits):
            values[f'endstop_hits.{name}'] = str(int(hits))
        values['real_time_factor'] = f'{self._rtf:.3f}'
        lat = np.array(self._latencies) * 1e6
        self._latencies = []
        values['answer_latency_median_us'] = f'{np.median(lat):.0f}' if lat.size else 'nan'
        values['answer_latency_p99_us'] = f'{np.percentile(lat, 99):.0f}' if lat.size else 'nan'
        return DiagnosticStatus(level=level, name=NODE_NAME, message=message,
                                hardware_id='simulated cylindrical arm',
                                values=[KeyValue(key=k, value=v) for k, v in values.items()])

    def _publish_diagnostics(self):
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [self.diagnostic_status()]
        self._diag_pub.publish(msg)

    # ------------------------------------------------------------------ for tests and tools
    @property
    def q(self) -> np.ndarray:
        return self._state.q.copy()

    @property
    def qd(self) -> np.ndarray:
        return self._state.qd.copy()

    @property
    def t(self) -> float:
        """Simulation time k * step (s)."""
        return self._k * self._dt

    @property
    def step_count(self) -> int:
        return self._k

    @property
    def applied_effort(self) -> np.ndarray:
        return self._applied.copy()

    @property
    def last_command(self) -> np.ndarray | None:
        return None if self._last_command is None else self._last_command.copy()

    @property
    def config(self) -> plant.PlantConfig:
        return self._config

    @property
    def rejected(self) -> dict:
        return dict(self._rejected)

    @property
    def last_rejection(self) -> str:
        return self._last_rejection

    @property
    def ignored_commands(self) -> int:
        return self._ignored

    @property
    def command_timeouts(self) -> int:
        return self._command_timeouts

    @property
    def watchdog_ok(self) -> bool:
        return self._watchdog_ok

    @property
    def endstop_hits(self) -> np.ndarray:
        hits = self._state.endstop_hits
        return np.zeros(3, np.int64) if hits is None else hits.copy()

    @property
    def done(self) -> bool:
        return self._done


def markdown_table() -> str:
    """The simulator's parameter table of msgs_docs/, generated from PARAMS."""
    return paramspec.markdown_table(PARAMS, [rule for _, rule in _CONSTRAINTS])


def main(args=None):
    return node_main.run(SimNode, NODE_NAME,
                         (InvalidParameterValueException, InvalidParameterTypeException), args)


if __name__ == '__main__':
    raise SystemExit(main())
