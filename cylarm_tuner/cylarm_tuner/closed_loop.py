"""The paper scenario through ROS: simulator and controller as separate processes.

    python -m cylarm_tuner.closed_loop [--variants smc t2fsmc ...] [--mode lockstep|realtime]
                                       [--bag-dir out/report | --no-bags]

For each variant this starts `sim_node` and `controller_node` the way `ros2 run` does (the
executables under <prefix>/lib/<pkg>/ of the packages found on AMENT_PREFIX_PATH), loads the
controller's shipped parameter file with --params-file, records /joint_states in this process
until the episode is over, and prints the metrics table, with the largest difference from the
in-process runner as a check. Each episode is also recorded into <bag-dir>/<variant>.mcap (see
bag.py and msgs_docs/recording.md): BAG_TOPICS, every message as received.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass

import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy

from cylarm_controller_node import schema
from cylarm_controller_node.laws import VARIANTS

from . import metrics as metrics_mod
from .bag import BagWriter
from .episode import Scenario, episode_metrics, run_episode
from .table import metrics_table


@contextlib.contextmanager
def private_domain(domain_id: int | None = None):
    """Run in ROS domain `domain_id`, or in one no other run on this machine holds.

    The episode's nodes then cannot hear, or be heard by, anything else on the machine (a
    robot on domain 0, a second demo): both would corrupt a lock-step episode. Sets
    ROS_DOMAIN_ID for this process and the node processes it starts, and
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless it is set already (so discovery stays on
    this machine); yields the id.
    """
    old = os.environ.get('ROS_DOMAIN_ID')
    local = 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in os.environ
    if local:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    try:
        if domain_id is not None:
            os.environ['ROS_DOMAIN_ID'] = str(domain_id)
            yield domain_id
        else:
            from domain_coordinator import domain_id as free_domain
            with free_domain() as d:
                os.environ['ROS_DOMAIN_ID'] = str(d)
                yield d
    finally:
        if local:
            os.environ.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)
        if old is None:
            os.environ.pop('ROS_DOMAIN_ID', None)
        else:
            os.environ['ROS_DOMAIN_ID'] = old


def executable(package: str, name: str) -> str:
    """<prefix>/lib/<package>/<name>, the path `ros2 run package name` executes."""
    from ament_index_python.packages import get_package_prefix
    path = os.path.join(get_package_prefix(package), 'lib', package, name)
    if not os.access(path, os.X_OK):
        raise FileNotFoundError(f'{path} is missing or not executable')
    return path


def share_file(package: str, *parts: str) -> str:
    from ament_index_python.packages import get_package_share_directory
    return os.path.join(get_package_share_directory(package), *parts)


#: What the main job records into each episode's bag, with the message types.
BAG_TOPICS = {
    '/joint_states': 'sensor_msgs/msg/JointState',
    '/effort_controller/commands': 'std_msgs/msg/Float64MultiArray',
    '/clock': 'rosgraph_msgs/msg/Clock',
    f'/{schema.NODE_NAME}/status': 'std_msgs/msg/Float64MultiArray',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/parameter_events': 'rcl_interfaces/msg/ParameterEvent',
}


#: Reliable, as the loop's topics, with a deep queue: a lock-step episode runs as fast as the
#: two nodes go, and a recorder that falls more than its depth behind would lose messages.
RECORDING_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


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
    def __init__(self, context, joints):
        from rclpy.node import Node
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from cylarm_common.interface import COMMAND_TOPIC
        self.node = Node('cylarm_recorder', context=context)
        self.joints = list(joints)
        self.rows = []
        self.states_received = []  # stamps of every state message, re-sent ones included
        self.commands = []
        self.node.create_subscription(JointState, '/joint_states', self._on_state,
                                      RECORDING_QOS)
        self.command_sub = self.node.create_subscription(
            Float64MultiArray, COMMAND_TOPIC, lambda m: self.commands.append(list(m.data)),
            RECORDING_QOS)

    def _on_state(self, msg):
        idx = [list(msg.name).index(j) for j in self.joints]
        t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self.states_received.append(t)
        if self.rows and t <= self.rows[-1][0]:
            return  # a re-published state (the simulator waiting for its first command)
        self.rows.append((t, np.asarray(msg.position)[idx], np.asarray(msg.velocity)[idx],
                          np.asarray(msg.effort)[idx]))

    def recording(self) -> Recording:
        t, q, qd, u = zip(*self.rows)
        return Recording(np.array(t), np.array(q), np.array(qd), np.array(u),
                         np.array(self.commands, dtype=float).reshape(-1, 3))

    def check_lockstep(self, dt: float):
        """Lock-step stamps are exactly k dt: anything else is another publisher on the domain."""
        t = np.array([row[0] for row in self.rows])
        if not np.allclose(t, np.arange(len(t)) * dt, rtol=0, atol=1e-9):
            raise RuntimeError('/joint_states stamps are not k * dt: another simulator '
                               'publishes on this ROS domain (choose another --domain-id)')


def stop_processes(procs):
    """SIGINT (as Ctrl-C would), then wait; kill what does not stop within 5 s."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _bag_recorder(node, path, variant, mode, duration, dt):
    """A Recorder of BAG_TOPICS into `path`, subscribed before any node starts."""
    from rclpy.qos import qos_profile_parameter_events

    from .record import Recorder
    writer = BagWriter(path, custom_data={'variant': variant, 'mode': mode,
                                          'duration': f'{duration:g}', 'dt': f'{dt:g}'})
    bag = Recorder(node, writer, log=False)
    for topic, type_name in BAG_TOPICS.items():
        qos = qos_profile_parameter_events if topic == '/parameter_events' else RECORDING_QOS
        bag.subscribe(topic, type_name, qos)
    return bag


def _drain(ex, rec, bag, timeout: float = 2.0):
    """Spin until the answer to the final state has arrived, and every state and command
    received here is in the bag too, with a status per command (its subscriptions are served
    after ours)."""
    def count(topic):
        t = bag.writer.topics.get(topic) if bag is not None else None
        return t.count if t is not None else 0

    def done():
        states = len(rec.states_received)
        if len(rec.commands) < states:
            return False
        return bag is None or (count('/joint_states') >= states
                               and count('/effort_controller/commands') >= len(rec.commands)
                               and count(f'/{schema.NODE_NAME}/status') >= len(rec.commands))

    end = time.monotonic() + timeout
    while not done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.02)


def run_ros_episode(variant: str, duration: float = 20.0, mode: str = 'lockstep',
                    dt: float = 0.01, timeout: float | None = None, log=None,
                    bag_path=None, engine: str = 'native') -> Recording:
    """One episode of `variant` through ROS; returns the simulator's states as recorded.

    With `bag_path` the episode is also recorded there (BAG_TOPICS, as received).
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    joints = schema.defaults()['joints']
    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    rec = _Recorder(ctx, joints)
    bag = None if bag_path is None else _bag_recorder(rec.node, bag_path, variant, mode,
                                                      duration, dt)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(rec.node)
    out = subprocess.DEVNULL if log is None else log
    controller = [executable('cylarm_controller_node', 'controller_node'), '--ros-args',
                  '--params-file', share_file('cylarm_controller_node', 'config', f'{variant}.yaml')]
    sim = [executable('cylarm_sim_node', 'sim_node'), '--ros-args',
           '-p', f'mode:={mode}', '-p', f'duration:={duration}', '-p', f'engine:={engine}',
           # the simulator starts once the controller and this process's recorders listen
           '-p', f'wait_for_subscribers:={2 if bag is None else 3}']
    sim += ['-p', f'dt:={dt}'] if mode == 'lockstep' else ['-p', f'publish_rate:={1.0 / dt}']
    # The controller first: its command (and status) publishers are matched to this process's
    # subscriptions before the simulator starts the episode, so no command goes unrecorded.
    procs = [subprocess.Popen(controller, stdout=out, stderr=out)]
    K = int(round(duration / dt))
    limit = timeout if timeout is not None else 60.0 + 3.0 * duration
    deadline = time.monotonic() + limit
    waiting = [rec.command_sub] + ([] if bag is None else [
        bag.subscriptions['/effort_controller/commands'],
        bag.subscriptions[f'/{schema.NODE_NAME}/status']])
    try:
        while any(sub.get_publisher_count() < 1 for sub in waiting):
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline or procs[0].poll() is not None:
                raise RuntimeError(f'{variant}: the controller did not come up')
        procs.append(subprocess.Popen(sim, stdout=out, stderr=out))
        while len(rec.rows) < K + 1:
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise TimeoutError(f'{variant}: {len(rec.rows)} of {K + 1} states within {limit:g} s')
            for p in procs:
                if p.poll() is not None:
                    raise RuntimeError(f'{os.path.basename(p.args[0])} exited with {p.returncode}')
        if mode == 'lockstep':
            rec.check_lockstep(dt)
        _drain(ex, rec, bag)
    finally:
        stop_processes(procs)
        if bag is not None:
            bag.writer.close()
        ex.shutdown()
        rec.node.destroy_node()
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--variants', nargs='+', default=list(VARIANTS), choices=VARIANTS)
    ap.add_argument('--mode', default='lockstep', choices=('lockstep', 'realtime'))
    ap.add_argument('--duration', type=float, default=20.0, help='episode length in s')
    ap.add_argument('--verbose', action='store_true', help="show the nodes' logs")
    ap.add_argument('--domain-id', type=int, default=None,
                    help='ROS domain of the episode (default: a free one, printed)')
    ap.add_argument('--bag-dir', default='out/report',
                    help='folder of the bags, one <variant>.mcap per episode (default %(default)s)')
    ap.add_argument('--no-bags', action='store_true', help='record no bags')
    ap.add_argument('--engine', default='native', choices=('native', 'mujoco'),
                    help="the simulator's engine (default %(default)s)")
    args = ap.parse_args(argv)
    if not args.no_bags:
        try:
            os.makedirs(args.bag_dir, exist_ok=True)
        except OSError as exc:
            ap.error(f'--bag-dir {args.bag_dir}: {exc.strerror}')
    with private_domain(args.domain_id) as domain:
        print(f'ROS domain {domain} (watch with ROS_DOMAIN_ID={domain} ros2 topic echo '
              '/joint_states)', file=sys.stderr, flush=True)
        return _run(args)


def _run(args) -> int:
    rows, lines = {}, []
    for v in args.variants:
        t0 = time.perf_counter()
        bag = None if args.no_bags else os.path.join(args.bag_dir, f'{v}.mcap')
        rec = run_ros_episode(v, args.duration, args.mode,
                              log=None if not args.verbose else sys.stderr, bag_path=bag,
                              engine=args.engine)
        wall = time.perf_counter() - t0
        rows[v] = recording_metrics(rec, v)
        ref = run_episode(schema.controller_params(schema.defaults(v)),
                          Scenario(duration=args.duration))
        diff = float(np.max(np.abs(rec.q[:-1] - ref.q)))
        lines.append(f'  {v}: {len(rec.t)} states in {wall:.2f} s wall (processes included); '
                     f'max |q_ros - q_in_process| = {diff:.1e}' + ('' if bag is None else f'; bag {bag}'))
        print(lines[-1], file=sys.stderr, flush=True)
    print(f'Paper scenario through ROS ({args.mode}), nominal plant, {args.duration:g} s at '
          f'10 ms; f = sqrt(int |e|^2 dt) (Eq. 28), steady state from t = 5 s')
    print(metrics_table(rows))
    print('\n'.join(lines))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
