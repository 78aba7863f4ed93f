"""One episode of the paper scenario through ROS: the simulator and the controller as separate
processes (ros_processes), the states and commands recorded in this process as they arrive
(Recording), optionally a bag of BAG_TOPICS (tools.recorder.Recorder), and the metrics of the
recording. The main job (closed_loop.py) runs one per variant.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np
from rclpy.serialization import deserialize_message

from cylarm_common import cdr
from cylarm_common.interface import (CLOCK_TOPIC, COMMAND_TOPIC, DIAGNOSTICS_TOPIC,
                                     PARAMETER_EVENTS_TOPIC, RECORDING_QOS, STATE_TOPIC,
                                     STATUS_TOPIC, answer_label, answered_stamp,
                                     stamp_ns)
from cylarm_controller_node import schema

from . import metrics as metrics_mod
from .bag import BagWriter
from .episode import Scenario, episode_metrics
from .ros_processes import executable, node_logs, share_file, start_process, stop_processes

#: What the main job records into each episode's bag, with the message types.
BAG_TOPICS = {
    STATE_TOPIC: 'sensor_msgs/msg/JointState',
    COMMAND_TOPIC: 'std_msgs/msg/Float64MultiArray',
    CLOCK_TOPIC: 'rosgraph_msgs/msg/Clock',
    STATUS_TOPIC: 'std_msgs/msg/Float64MultiArray',
    DIAGNOSTICS_TOPIC: 'diagnostic_msgs/msg/DiagnosticArray',
    PARAMETER_EVENTS_TOPIC: 'rcl_interfaces/msg/ParameterEvent',
}


class EpisodeFailed(RuntimeError):
    """An episode through ROS that did not complete: the message says what is missing."""


@dataclass
class Recording:
    """States as received: stamps t (K,), q, qd, applied effort (K, 3), in the sim's order;
    every command received, re-sent states' answers included (N, 3)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    effort: np.ndarray
    commands: np.ndarray | None = None


class _Recorder:
    """The episode's states and commands, taken as serialized bytes from the same
    subscriptions that write the bag (one subscription per topic, RECORDING_QOS: nothing is
    dropped while this process is busy; docs/design.md §10)."""

    def __init__(self, node, joints, bag=None, final_ns=None):
        self.node = node
        self.joints = list(joints)
        self.rows = []
        self.states_received = []  # stamps (ns) of every state message, re-sent ones included
        self.commands = []
        self.answered = set()  # state stamps (ns) the commands received answer
        # the status answering the final state, as its CDR string: the tag and a NUL
        self._final_status = (None if final_ns is None
                              else answer_label(final_ns).encode() + b'\x00')
        self.final_status_received = False
        if bag is None:
            self._subscribe = self._subscribe_raw
        else:
            def subscribe(topic, type_name, callback):
                return bag.subscribe(topic, type_name, RECORDING_QOS, also=callback)
            self._subscribe = subscribe
        self.state_sub = None  # subscribe_states()
        self.command_sub = self._subscribe(COMMAND_TOPIC, BAG_TOPICS[COMMAND_TOPIC],
                                           self._on_command)
        self.status_sub = None if bag is None else self._subscribe(
            STATUS_TOPIC, BAG_TOPICS[STATUS_TOPIC], self._on_status)

    def subscribe_states(self):
        """Subscribe to the states: a simulator waiting for its subscribers then starts."""
        self.state_sub = self._subscribe(STATE_TOPIC, BAG_TOPICS[STATE_TOPIC], self._on_state)

    def _subscribe_raw(self, topic, type_name, callback):
        from .bag import message_class
        return self.node.create_subscription(message_class(type_name), topic, callback,
                                             RECORDING_QOS, raw=True)

    def _on_state(self, data: bytes):
        read = cdr.read_joint_state_full(data)
        if read is None:   # not the simulator's layout: rclpy reads anything well-formed
            from sensor_msgs.msg import JointState
            m = deserialize_message(data, JointState)
            read = (stamp_ns(m.header.stamp), list(m.name), m.position, m.velocity, m.effort)
        ns, names, q, qd, u = read
        if not set(self.joints) <= set(names):
            raise EpisodeFailed(f'{STATE_TOPIC} names joints {", ".join(names)}, not '
                                f'{", ".join(self.joints)}: another simulator on this ROS '
                                'domain? (choose another --domain-id)')
        idx = [names.index(j) for j in self.joints]
        self.states_received.append(ns)
        if self.rows and ns <= self.rows[-1][0]:
            return  # a re-published state (the simulator waiting for its first command)
        self.rows.append((ns, np.array(q)[idx], np.array(qd)[idx], np.array(u)[idx]))

    def _on_command(self, data: bytes):
        read = cdr.read_command(data)
        if read is None:
            from std_msgs.msg import Float64MultiArray
            m = deserialize_message(data, Float64MultiArray)
            read = (m.layout.dim[0].label if m.layout.dim else None, m.data)
        label, values = read
        self.commands.append(list(values))
        self.answered.add(answered_stamp(label))

    def _on_status(self, data: bytes):
        if self._final_status is not None and self._final_status in data:
            self.final_status_received = True

    def recording(self) -> Recording:
        ns, q, qd, u = zip(*self.rows)
        sec, nanosec = np.divmod(np.array(ns), 1_000_000_000)
        return Recording(sec + 1e-9 * nanosec, np.array(q), np.array(qd), np.array(u),
                         np.array(self.commands, dtype=float).reshape(-1, 3))

    def missing(self, dt_ns: int, K: int) -> list[int]:
        """Indices k <= K of the states k dt not received."""
        have = {ns for ns, *_ in self.rows}
        return [k for k in range(K + 1) if k * dt_ns not in have]

    def check_lockstep(self, dt_ns: int):
        """Lock-step stamps are exactly k dt: anything else is another publisher on the domain."""
        if any(ns % dt_ns for ns, *_ in self.rows):
            raise EpisodeFailed('/joint_states stamps are not k * dt: another simulator '
                                'publishes on this ROS domain (choose another --domain-id)')


def _ranges(ks, dt: float) -> str:
    """'t = 0.12-0.34 s, 1.00 s' for the sorted indices ks (runs of consecutive ones joined)."""
    runs, start = [], None
    for i, k in enumerate(ks):
        if start is None:
            start = k
        if i + 1 == len(ks) or ks[i + 1] != k + 1:
            runs.append(f'{start * dt:.2f}' + ('' if k == start else f'-{k * dt:.2f}'))
            start = None
    shown = runs[:4] + (['...'] if len(runs) > 4 else [])
    return 't = ' + ', '.join(shown) + ' s'


def _bag_recorder(node, path, variant, mode, duration, dt):
    """A Recorder of BAG_TOPICS into `path`, subscribed before any node starts (the state,
    command and status topics by _Recorder, with its hooks)."""
    from rclpy.qos import qos_profile_parameter_events

    from .tools.recorder import Recorder
    writer = BagWriter(path, custom_data={'variant': variant, 'mode': mode,
                                          'duration': f'{duration:g}', 'dt': f'{dt:g}'})
    bag = Recorder(node, writer, log=False)
    for topic, type_name in BAG_TOPICS.items():
        if topic in (STATE_TOPIC, COMMAND_TOPIC, STATUS_TOPIC):
            continue
        qos = qos_profile_parameter_events if topic == PARAMETER_EVENTS_TOPIC else RECORDING_QOS
        bag.subscribe(topic, type_name, qos)
    return bag


def _drain(ex, rec, final_ns: int, timeout: float = 2.0):
    """Spin until the controller's answer to the final state has arrived, and with a bag its
    status too (the last messages of an episode; every message is in the bag as it arrives).

    Waits on those two messages, not on a count: the controller may answer a state re-sent
    before it listened, or this process may miss an answer sent before its subscription was
    matched, so one command per state received is no rule. `timeout` bounds a controller that
    died at the end."""
    def done():
        return final_ns in rec.answered and (rec.status_sub is None
                                             or rec.final_status_received)

    end = time.monotonic() + timeout
    while not done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.02)


class EpisodeEnd:
    """Whether a recorder has all of an episode it will get: the final state has arrived, or
    the controller's answer to it arrived `grace` s ago and the state still has not (it is then
    reported missing instead of waited for until the deadline). A state can only be answered
    once it was sent, but the two come from two publishers, and the answer may be taken first.
    """

    def __init__(self, final_ns: int, rec, grace: float = 10.0, clock=time.monotonic):
        self.final_ns, self.rec, self.grace, self.clock = final_ns, rec, grace, clock
        self._answered_at = None

    def over(self) -> bool:
        if self.rec.rows and self.rec.rows[-1][0] >= self.final_ns:
            return True
        if self._answered_at is None:
            if self.final_ns in self.rec.answered:
                self._answered_at = self.clock()
            return False
        return self.clock() - self._answered_at > self.grace


def run_ros_episode(variant: str, duration: float = 20.0, mode: str = 'lockstep',
                    dt: float = 0.01, timeout: float | None = None, log_dir=None,
                    bag_path=None, engine: str = 'native') -> Recording:
    """One episode of `variant` through ROS; returns the simulator's states as recorded.

    The nodes' output goes to `<log_dir>/<variant>.{controller,sim}.log` (None: to this
    process's stderr). With `bag_path` the episode is also recorded there (BAG_TOPICS, as
    received). Raises EpisodeFailed naming what is missing if the episode does not complete.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    joints = schema.defaults()['joints']
    K = int(round(duration / dt))
    dt_ns = round(dt * 1e9)
    limit = timeout if timeout is not None else 60.0 + 3.0 * duration
    logs = None if log_dir is None else node_logs(log_dir, variant)
    where = '' if logs is None else f' (node logs: {logs["sim"]}, {logs["controller"]})'
    ctx = rclpy.Context()
    # No rclpy signal handlers: Ctrl-C and SIGTERM are the caller's (main: _InterruptOnSignal)
    rclpy.init(args=[], context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = Node('cylarm_recorder', context=ctx)
    bag = None if bag_path is None else _bag_recorder(node, bag_path, variant, mode,
                                                      duration, dt)
    rec = _Recorder(node, joints, bag, final_ns=K * dt_ns)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    controller = [executable('cylarm_controller_node', 'controller_node'), '--ros-args',
                  '--params-file',
                  share_file('cylarm_controller_node', 'config', f'{variant}.yaml')]
    sim = [executable('cylarm_sim_node', 'sim_node'), '--ros-args',
           '-p', f'mode:={mode}', '-p', f'duration:={duration}', '-p', f'engine:={engine}',
           # the simulator starts once the controller and this process's recorders listen
           '-p', f'wait_for_subscribers:={2}']
    sim += ['-p', f'dt:={dt}'] if mode == 'lockstep' else ['-p', f'publish_rate:={1.0 / dt}']
    files, procs = [], []
    deadline = time.monotonic() + limit

    def spin_until(condition, what):
        while not condition():
            ex.spin_once(timeout_sec=0.05)
            for p in procs:
                if p.poll() is not None:
                    name = os.path.basename(p.args[0])
                    raise EpisodeFailed(f'{variant}: {name} exited with status {p.returncode} '
                                        f'{what}{where}')
            if time.monotonic() > deadline:
                raise EpisodeFailed(f'{variant}: {what} within {limit:g} s{where}')

    try:
        # Both nodes start at once. The simulator starts its episode once the controller and
        # this process subscribe to its states, and this process does so only when the
        # controller's command (and status) publishers are matched to its subscriptions: no
        # command goes unrecorded.
        for name, cmd in (('controller', controller), ('sim', sim)):
            files.append(None if logs is None else open(logs[name], 'wb'))
            procs.append(start_process(cmd, files[-1]))
        waiting = [rec.command_sub] + ([] if bag is None else [rec.status_sub])
        spin_until(lambda: all(s.get_publisher_count() > 0 for s in waiting),
                   'the controller did not come up')
        rec.subscribe_states()
        final = K * dt_ns

        end = EpisodeEnd(final, rec)
        spin_until(end.over, f'{len(rec.rows)} of {K + 1} states received')
        _drain(ex, rec, final)
        missing = rec.missing(dt_ns, K)
        if missing:
            raise EpisodeFailed(f'{variant}: {len(missing)} of {K + 1} states never arrived '
                                f'({_ranges(missing, dt)}){where}')
        if mode == 'lockstep':
            rec.check_lockstep(dt_ns)
    finally:
        stop_processes(procs)
        for f in files:
            if f is not None:
                f.close()
        if bag is not None:
            bag.writer.close()
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    return rec.recording()


def recording_metrics(rec: Recording, variant: str, dt: float = 0.01,
                      scenario: Scenario | None = None) -> metrics_mod.Metrics:
    """Metrics of a recording: e at the states 0..K-1, the effort applied after each of them.

    The effort field of state k+1 is the effort applied over [t_k, t_k+1].
    """
    sc = Scenario(dt=dt) if scenario is None else scenario
    values = schema.defaults(variant)
    r, _, _ = schema.reference_of(values)(rec.t[:-1] - rec.t[0])
    return episode_metrics(r - rec.q[:-1], rec.effort[1:], schema.controller_params(values), sc)
