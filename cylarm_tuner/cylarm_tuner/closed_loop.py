"""The paper scenario through ROS: simulator and controller as separate processes.

    python -m cylarm_tuner.closed_loop [--variants smc t2fsmc ...] [--mode lockstep|realtime]
                                       [--bag-dir out/report | --no-bags]

For each variant this starts `sim_node` and `controller_node` the way `ros2 run` does (the
executables under <prefix>/lib/<pkg>/ of the packages found on AMENT_PREFIX_PATH), loads the
controller's shipped parameter file with --params-file, records /joint_states in this process
until the episode is over, and prints the metrics table, with the largest difference from the
in-process runner as a check. Each episode is also recorded into <bag-dir>/<variant>.mcap (see
bag.py and msgs_docs/recording.md): ros_episode.BAG_TOPICS, every message as received. One episode
is ros_episode.run_ros_episode; this module is its command line.
"""
from __future__ import annotations

if __name__ == '__main__':  # an executable: a signal during the imports below exits 0
    from cylarm_common.exits import exit_on_signals
    exit_on_signals('closed_loop: stopped before it started; nothing run')

import importlib.util
import math
import os
import signal
import sys
import time

import numpy as np

from cylarm_common.exits import EXIT_FAILED, EXIT_OK
from cylarm_controller_node import schema
from cylarm_controller_node.laws import VARIANTS
from cylarm_sim_node.engines import INSTALL_HINT

from .cli import OneLineParser
from .episode import Scenario, run_episode
from .ros_episode import EpisodeFailed, recording_metrics, run_ros_episode
from .ros_processes import private_domain
from .table import metrics_table


def main(argv=None) -> int:
    ap = OneLineParser(prog='closed_loop', description=__doc__.splitlines()[0])
    ap.add_argument('--variants', nargs='+', default=list(VARIANTS), choices=VARIANTS)
    ap.add_argument('--mode', default='lockstep', choices=('lockstep', 'realtime'))
    ap.add_argument('--duration', type=float, default=20.0, help='episode length in s')
    ap.add_argument('--verbose', action='store_true',
                    help="show the nodes' logs here instead of writing them to <bag-dir>/logs/")
    ap.add_argument('--domain-id', type=int, default=None,
                    help='ROS domain of the episode (default: a free one, printed)')
    ap.add_argument('--bag-dir', default='out/report',
                    help='output folder: one <variant>.mcap per episode and the nodes\' logs in '
                         'logs/ (default %(default)s)')
    ap.add_argument('--no-bags', action='store_true', help='record no bags')
    ap.add_argument('--timeout', type=float, default=None,
                    help='give up on an episode after this many seconds (default 60 + 3 x '
                         'duration); a node that exits or states that never arrive end it at once')
    ap.add_argument('--engine', default='native', choices=('native', 'mujoco'),
                    help="the simulator's engine (default %(default)s)")
    args = ap.parse_args(argv)
    if not (math.isfinite(args.duration) and args.duration > 0):
        ap.error(f'--duration {args.duration}: must be a positive number of seconds')
    if args.timeout is not None and not (math.isfinite(args.timeout) and args.timeout > 0):
        ap.error(f'--timeout {args.timeout}: must be a positive number of seconds')
    if args.engine == 'mujoco' and importlib.util.find_spec('mujoco') is None:
        ap.error(f'--engine mujoco: {INSTALL_HINT}')   # the simulator would refuse it too
    args.log_dir = None if args.verbose else os.path.join(args.bag_dir, 'logs')
    try:
        os.makedirs(args.log_dir or args.bag_dir, exist_ok=True)
    except OSError as exc:
        ap.error(f'--bag-dir {args.bag_dir}: {exc.strerror}')
    import rclpy  # noqa: F401  (here, not in the first episode: a KeyboardInterrupt raised
    # inside its C extension's initialisation becomes an ImportError traceback)
    stop = _InterruptOnSignal()
    try:
        with private_domain(args.domain_id) as domain:
            print(f'ROS domain {domain} (watch with ROS_DOMAIN_ID={domain} ros2 topic echo '
                  '/joint_states)', file=sys.stderr, flush=True)
            return _run(args)
    except EpisodeFailed as exc:
        print(f'closed_loop: error: {exc}', file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print(f'closed_loop: {stop.name or "interrupted"}: nodes stopped, nothing more run',
              file=sys.stderr)
        return EXIT_OK


class _InterruptOnSignal:
    """SIGTERM (a job scheduler, `kill`) ends the run as Ctrl-C does: a KeyboardInterrupt in the
    main thread, so the nodes are stopped on the way out."""

    def __init__(self):
        self.name = None
        signal.signal(signal.SIGTERM, self._on_signal)
        signal.signal(signal.SIGINT, self._on_signal)

    def _on_signal(self, signum, frame):
        if self.name is None:
            self.name = signal.Signals(signum).name
            raise KeyboardInterrupt


def _run(args) -> int:
    rows, lines = {}, []
    for v in args.variants:
        t0 = time.perf_counter()
        bag = None if args.no_bags else os.path.join(args.bag_dir, f'{v}.mcap')
        rec = run_ros_episode(v, args.duration, args.mode, timeout=args.timeout,
                              log_dir=args.log_dir, bag_path=bag, engine=args.engine)
        wall = time.perf_counter() - t0
        rows[v] = recording_metrics(rec, v)
        ref = run_episode(schema.controller_params(schema.defaults(v)),
                          Scenario(duration=args.duration))
        diff = float(np.max(np.abs(rec.q[:-1] - ref.q)))
        lines.append(f'  {v}: {len(rec.t)} states in {wall:.2f} s wall (processes included); '
                     f'max |q_ros - q_in_process| = {diff:.1e}'
                     + ('' if bag is None else f'; bag {bag}'))
        print(lines[-1], file=sys.stderr, flush=True)
    print(f'Paper scenario through ROS ({args.mode}), nominal plant, {args.duration:g} s at '
          f'10 ms; f = sqrt(int |e|^2 dt) (Eq. 28), steady state from t = 5 s')
    print(metrics_table(rows))
    print('\n'.join(lines))
    return 0


if __name__ == '__main__':
    from cylarm_common.exits import run_main
    run_main(main)
