"""ROS 2 node `cylarm_sim`: the simulated cylindrical arm behind a ros2_control-like interface.

    ros2 run cylarm_sim_node sim_node [--ros-args -p mode:=realtime -p duration:=20.0 ...]

ROS wiring only: parameters (sim_schema through ros_params.SchemaParameters), topics, timers
and message conversion. The physics is the engine's step (engines.py: plant.step, or MuJoCo
with `engine:=mujoco`), the faithful-range check faithful.py, the lock-step protocol, command
checks, watchdog and answer statistics lockstep.py, status and diagnostics sim_status.py. Run
as an executable, the commands are served from a thread of their own (LoopSubscription),
and in real-time mode the step ticks in that thread too; everything else is served by the
executor, and one lock keeps them apart. States are published and, in the loop thread,
commands taken as serialized bytes (cdr.py), so no rclpy message object is built per step.
Topics, modes, diagnostics and parameters are documented in msgs_docs/.
"""
from __future__ import annotations

if __name__ == '__main__':  # an executable: a signal during the imports below exits 0
    from cylarm_common.exits import exit_on_signals
    exit_on_signals()

import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from cylarm_common import cdr, node_main, ros_params
from cylarm_common.loop_thread import LoopSubscription, Ticker, locked
from . import engines, plant, robot_description
from cylarm_common.interface import (CLOCK_TOPIC, COMMAND_TOPIC, DIAGNOSTICS_TOPIC,
                                     LOCKSTEP_STATE_QOS, PUBLISH_QOS, QOS, STATE_TOPIC,
                                     answered_stamp)
from .lockstep import (REJECT_REASONS, AnswerStats, CommandCheck, CommandWatchdog, ListenerWait,
                       Lockstep)
from .sim_schema import BY_NAME, CONSTRAINTS, NODE_NAME, PARAMS, markdown_table
from .sim_settings import SimSettings, settings
from .sim_status import Diagnostics, LoopFigures, SimStatus

__all__ = ['SimNode', 'SimStatus', 'NODE_NAME', 'PARAMS', 'BY_NAME', 'QOS', 'markdown_table',
           'main']
WARN_THROTTLE_SEC = 1.0
_LEVELS = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR)  # sim_status's


class SimNode(Node):
    """The simulator node; `status()` is its state for tests and tools.

    With `loop_thread` (the executable) commands, and in real-time mode the step, are served
    from a thread of their own; without it (tests that spin the node themselves) by the
    executor.
    """

    def __init__(self, node_name: str = NODE_NAME, *, context=None, loop_thread: bool = False,
                 **kwargs):
        overrides = kwargs.pop('parameter_overrides', None)
        if overrides is not None:
            kwargs['parameter_overrides'] = [ros_params.as_double(p, BY_NAME.get(p.name))
                                             for p in overrides]
        super().__init__(node_name, context=context, **kwargs)
        # Held by every callback that touches the simulation: commands may be served in the
        # loop thread while the executor runs timers, services and parameter sets.
        self.lock = threading.Lock()
        self.params = ros_params.SchemaParameters(
            self, PARAMS, CONSTRAINTS, build=self._settings_for, on_commit=self._on_commit)
        s = self.settings  # read-only parameters: these stay as declared
        self._joints = s.joints
        self._mode = s.mode
        self._lockstep = s.lockstep
        self._dt = s.step
        self._dt_ns = round(self._dt * 1e9)
        # Counters survive ~/reset (the end-stop hits live in the plant state and do not).
        self._check = CommandCheck(self._joints)
        self._last_warned = dict.fromkeys(REJECT_REASONS + ('untagged', 'publishers'),
                                          -float('inf'))
        self._last_command = None  # np.ndarray (3,) of the last valid command, or None
        self._protocol = Lockstep(s.sync_window > 0, s.wait_for_subscribers)
        self._listeners = ListenerWait(s.wait_for_subscribers, s.sync_window)  # real time
        self._watchdog = CommandWatchdog(s.command_timeout)
        self._stats = AnswerStats()
        self._command_publishers = 0
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        quiet = node_main.publisher_events()
        # Lock-step keeps every state until each reliable subscriber has it (docs/design.md §10)
        state_qos = LOCKSTEP_STATE_QOS if self._lockstep else PUBLISH_QOS
        self._state_pub = self.create_publisher(JointState, STATE_TOPIC, state_qos,
                                                event_callbacks=quiet)
        self._clock_pub = self.create_publisher(ClockMsg, CLOCK_TOPIC, PUBLISH_QOS,
                                                event_callbacks=quiet)
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, QOS,
                                               event_callbacks=quiet)
        events = node_main.subscription_events(self, COMMAND_TOPIC)
        self._loop = None
        if loop_thread:
            self._loop = LoopSubscription(self, Float64MultiArray, COMMAND_TOPIC,
                                          self._on_command, QOS, lock=self.lock,
                                          event_callbacks=events,
                                          read=(cdr.read_command, self._command))
            self._cmd_sub = self._loop.subscription
        else:
            self._cmd_sub = self.create_subscription(
                Float64MultiArray, COMMAND_TOPIC, locked(self.lock, self._on_command), QOS,
                event_callbacks=events)
        self.create_service(Trigger, '~/reset', locked(self.lock, self._on_reset))
        self.create_service(Trigger, '~/mjcf', locked(self.lock, self._on_mjcf))
        self._description_pub = robot_description.advertise(self, self.params.values)
        self._state_cdr = cdr.JointStateWriter(self._joints)
        self._clock_msg = ClockMsg()

        self._republish_timer = self._sync_timer = self._step_timer = None
        if self._lockstep:
            self._republish_timer = self.create_timer(
                s.republish_period, locked(self.lock, self._on_republish_timer),
                clock=steady)
            self._sync_timer = self.create_timer(
                max(s.sync_window, 1e-3), locked(self.lock, self._on_sync_timer),
                clock=steady, autostart=False)
        elif self._loop is not None:  # the step and the commands it waits for: one thread
            self._step_timer = self._loop.ticker(self._dt, self._on_step_timer)
        else:
            self._step_timer = self.create_timer(self._dt, locked(self.lock, self._on_step_timer),
                                                 clock=steady)
        self.create_timer(s.diagnostic_period, locked(self.lock, self._publish_diagnostics),
                          clock=steady)

        self._reset_state()
        s.plant.step(self._state, np.zeros(3), self._dt)  # load the compiled plant now
        self._diagnostics = Diagnostics(self._mode, self._joints, self._dt, time.monotonic())
        self._publish_state()
        if self._loop is not None:
            self._loop.start()
        self.get_logger().info(
            f"{self._mode} mode, {engines.describe(s.plant)}, step {self._dt:g} s, joints "
            f"{', '.join(self._joints)}; "
            f'publishing {STATE_TOPIC} and {CLOCK_TOPIC}, listening on {COMMAND_TOPIC}')
        if note := engines.unused_model(s.engine, self.params.values):
            self.get_logger().warning(note)

    def destroy_node(self):
        if self._loop is not None:
            self._loop.close()
        return super().destroy_node()

    @property
    def settings(self) -> SimSettings:
        """The parameter set in force, typed."""
        return self.params.built

    @property
    def config(self) -> plant.PlantConfig:
        return self.settings.config

    def _settings_for(self, values: dict) -> SimSettings:
        # The engine follows from the one in force (a MuJoCo model is rebuilt only if it changed).
        return settings(values, self.params.built if hasattr(self, 'params') else None)

    def _on_commit(self, names):
        if 'command_timeout' in names:
            with self.lock:
                self._watchdog.timeout = self.settings.command_timeout
        if any(n.startswith(robot_description.PREFIXES) for n in names):
            robot_description.publish(self._description_pub, self.params.values)

    # ------------------------------------------------------------------ stepping
    def _reset_state(self):
        s = self.settings
        self._state = s.plant.initial(s.initial_q, s.initial_qd)
        self._k = 0
        self._listeners.restart()
        self._applied = np.zeros(3)
        self._done = False
        self._fault = ''
        self._last_command = None
        self._wall_start = None  # steady time of the last publish of state 0
        self._episode_wall = float('nan')
        if self._lockstep:
            self._protocol.restart(0)
            self._sync_timer.cancel()
            self._republish_timer.reset()
        elif self._step_timer.is_canceled():
            self._step_timer.reset()

    def _duration_reached(self) -> bool:
        duration = self.settings.duration
        return duration > 0 and self._k * self._dt >= duration - 1e-9 * self._dt

    def _advance(self, tau) -> None:
        """One control period with effort `tau` held, then publish (the engine does it all)."""
        if self._done:
            return
        if self._duration_reached():  # duration lowered below t while running
            self._finish()
            return
        s = self.settings
        state, applied = s.plant.step(self._state, tau, self._dt)
        why = s.faithful.why_outside(state.q, state.qd)
        if why is not None:  # hold the last faithful state, never publish this one
            self._halt(why)
            return
        self._state, self._applied = state, applied
        self._k += 1
        self._publish_state()
        if self._duration_reached():
            self._finish()

    def _stop_stepping(self, phase: str):
        self._done = True
        if self._lockstep:
            self._protocol.end(phase)
            self._republish_timer.cancel()
        else:
            self._step_timer.cancel()

    def _finish(self):
        self._stop_stepping('done')
        t = self._k * self._dt
        wall = ''
        if self._wall_start is not None:
            self._episode_wall = time.monotonic() - self._wall_start
            wall = f' in {self._episode_wall:.3f} s wall ({t / self._episode_wall:.1f}x real time)'
        self.get_logger().info(f'episode complete: t = {t:g} s after {self._k} steps{wall}')

    def _halt(self, why: str):
        self._fault = f'step {self._k + 1} would leave the faithful range: {why}'
        self._stop_stepping('fault')
        self.get_logger().error(f'{self._fault}; holding t = {self._k * self._dt:g} s, '
                                'no more steps until ~/reset')

    def _publish_state(self):
        ns = self._k * self._dt_ns   # q, qd as the encoders report them (plant.Noise)
        self._state_pub.publish(self._state_cdr.pack(ns, *self.settings.plant.measured(
            self._state), self._applied))
        if self._k == 0:  # the episode's wall time counts from the last publish of state 0
            self._wall_start = time.monotonic()
        if self._lockstep:
            self._protocol.published(ns)
        else:
            self._stats.published(time.monotonic())
        if self._clock_pub.get_subscription_count():  # use_sim_time nodes listen to /clock
            clock = self._clock_msg.clock   # filled in place: no message built per step
            clock.sec, clock.nanosec = divmod(ns, 1_000_000_000)
            self._clock_pub.publish(self._clock_msg)

    # ------------------------------------------------------------------ commands
    def _validate(self, data) -> np.ndarray | None:
        tau, reason = self._check.check(data)
        if reason is not None:
            holds = ('lock-step waits for a valid command' if self._lockstep
                     else 'the last good command stays in force')
            self._warn_throttled(reason, f'{self._check.last_rejection}; {holds} '
                                 f'({self._check.rejected[reason]} rejected for {reason} so far)')
        return tau

    def _warn_throttled(self, key: str, text: str):
        now = time.monotonic()
        # Throttled per reason, so one kind of bad command does not hide another.
        if now - self._last_warned[key] >= WARN_THROTTLE_SEC:
            self._last_warned[key] = now
            self.get_logger().warning(text)

    def _on_command(self, msg: Float64MultiArray):
        self._command(msg.layout.dim[0].label if msg.layout.dim else None, msg.data)

    def _command(self, label: str | None, data):
        """One command: `label` its first dimension's label (the lock-step tag), `data` its
        efforts."""
        tau = self._validate(data)
        if tau is None:
            return
        self._last_command = tau
        if not self._lockstep:
            now = time.monotonic()
            self._stats.answer(now)
            if self._watchdog.command(now):
                self.get_logger().info('valid command received: applying commands'
                                       + (' again' if self._watchdog.timeouts else ''))
            return
        protocol = self._protocol
        subscribers = (self._state_pub.get_subscription_count() if protocol.counts_subscribers
                       else 0)  # asked only while waiting for listeners: not once per step
        action = protocol.on_command(answered_stamp(label), subscribers)
        if action == 'step':
            self._advance(tau)
        elif action == 'sync':
            self._republish_timer.cancel()
            self._sync_timer.reset()
        elif action == 'untagged':
            self._warn_throttled('untagged', 'untagged command ignored: the controller tags its '
                                 'answers, so this one comes from another source on '
                                 f'{COMMAND_TOPIC}')

    def _on_republish_timer(self):
        if self._protocol.phase == 'sync':
            return
        if self._protocol.republish_due(self._k):
            self._publish_state()

    def _on_sync_timer(self):
        self._sync_timer.cancel()
        if self._protocol.sync_over():
            self._republish_timer.reset()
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
        if self._loop is None:  # in the loop thread the commands were taken before the tick
            self._take_pending_commands()
        self._stats.step()
        if self._watchdog.check(time.monotonic()):
            self.get_logger().warning(
                f'command timeout: no valid command for {self._watchdog.timeout:g}'
                ' s, zero effort until the next one')
        if self._k == 0 and not self._listeners.ready(
                self._state_pub.get_subscription_count, time.monotonic()):
            self._publish_state()  # state 0 again: the episode starts once they listen
            return
        if not self._watchdog.ok or self._last_command is None:
            tau = np.zeros(3)
        else:
            tau = self._last_command
        self._advance(tau)

    # ------------------------------------------------------------------ service
    def _on_reset(self, request, response):
        self._reset_state()
        self._publish_state()
        response.success = True
        s = self.settings
        response.message = f'reset to q = {list(s.initial_q)}, qd = {list(s.initial_qd)}, t = 0'
        self.get_logger().info(response.message)
        return response

    def _on_mjcf(self, request, response):
        response.success = True
        response.message = engines.mjcf_of(self.settings.plant, self.params.values)
        return response

    # ------------------------------------------------------------------ status
    def status(self) -> SimStatus:
        hits = self._state.endstop_hits
        return SimStatus(
            q=self._state.q.copy(), qd=self._state.qd.copy(), t=self._k * self._dt,
            step_count=self._k, applied_effort=self._applied.copy(),
            last_command=None if self._last_command is None else self._last_command.copy(),
            rejected=dict(self._check.rejected), last_rejection=self._check.last_rejection,
            ignored=dict(self._protocol.ignored), command_timeouts=self._watchdog.timeouts,
            watchdog_ok=self._watchdog.ok or self._lockstep,
            endstop_hits=np.zeros(3, np.int64) if hits is None else hits.copy(),
            done=self._done and not self._fault, fault=self._fault,
            command_publishers=self._command_publishers, episode_wall_time=self._episode_wall)

    def diagnostic_status(self) -> DiagnosticStatus:
        """The 'cylarm_sim' status of the period since the last one (sim_status.Diagnostics)."""
        loop = LoopFigures(
            answered=self._stats.answered, missed=self._stats.missed,
            latencies_us=self._stats.take_latencies_us(),
            steps_skipped=(self._step_timer.skipped if isinstance(self._step_timer, Ticker)
                           else None), ever_commanded=self._watchdog.last is not None)
        level, message, values = self._diagnostics.report(
            self.status(), loop, self.settings.engine, time.monotonic())
        return DiagnosticStatus(level=_LEVELS[level], name=NODE_NAME, message=message,
                                hardware_id='simulated cylindrical arm',
                                values=[KeyValue(key=k, value=v) for k, v in values.items()])

    def _publish_diagnostics(self):
        # The graph is asked once per diagnostics period, never per step.
        self._command_publishers = self.count_publishers(COMMAND_TOPIC)
        if self._command_publishers > 1:
            self._warn_throttled('publishers', f'{self._command_publishers} publishers on '
                                 f'{COMMAND_TOPIC}: the loop needs exactly one command source')
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [self.diagnostic_status()]
        self._diag_pub.publish(msg)


def main(args=None):
    return node_main.run(lambda: SimNode(loop_thread=True), NODE_NAME, args=args)


if __name__ == '__main__':
    from cylarm_common.exits import run_main
    run_main(main)
