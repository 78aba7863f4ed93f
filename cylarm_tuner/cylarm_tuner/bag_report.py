"""The report's metrics and tracking/control figures from a recorded run (any MCAP bag).

    python -m cylarm_tuner.bag_report --bag FILE.mcap [--reference status|paper]
        [--variant ot2fsmc] [--joints joint1 joint2 joint3] [--out-dir DIR]
    (also: ros2 run cylarm_tuner bag_report ..., python -m cylarm_tuner.report --bag FILE)

Works on the main job's bags and on a real arm's `ros2 bag record` of the same topics. What it
needs: /joint_states with the three joints by name (any order, extra joints ignored), position
and effort (the effort applied over the period that ends at the state, as joint_state_broadcaster
reports it); and the reference, from /cylarm_controller/status (row e = q_d - q, one message per
answered state) or, with --reference paper, the controller's built-in reference from the first
state on. Metrics are those of the report (metrics.py through episode.episode_metrics): e at
the states 0..K-1, the effort applied after each; the controller parameters (effort limit,
gravity model) are the variant's defaults. A bag without what is needed is refused, naming the
missing topic or field (exit 2).
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cylarm_controller_node import schema
from cylarm_controller_node.laws import VARIANTS

from .bag import Bag, BagError, read_bag
from .episode import Scenario, episode_metrics
from .metrics import DEFAULT_SETTLE_TIME
from .table import metrics_table

STATE_TOPIC = '/joint_states'
STATUS_TOPIC = f'/{schema.NODE_NAME}/status'
DIAGNOSTICS_TOPIC = '/diagnostics'
REFERENCES = ('status', 'paper')


@dataclass
class BagRun:
    """A run as the bag holds it: states 0..K at t (K+1,), e and applied u for states 0..K-1."""

    t: np.ndarray
    q: np.ndarray  # (K+1, 3)
    effort: np.ndarray  # (K+1, 3), the effort applied over the period ending at each state
    e: np.ndarray  # (K, 3)
    variant: str
    reference: str
    endstop_hits: np.ndarray | None = None

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.t)))

    @property
    def u(self) -> np.ndarray:
        return self.effort[1:]

    @property
    def r(self) -> np.ndarray:
        return self.e + self.q[:-1]


def _states(bag: Bag, joints):
    if STATE_TOPIC not in bag.types or not bag.messages[STATE_TOPIC]:
        raise BagError(f'{bag.path}: no {STATE_TOPIC} messages (topics: '
                       f"{', '.join(sorted(bag.types)) or 'none'})")
    t, q, u = [], [], []
    for _, msg in bag.decode(STATE_TOPIC):
        names = list(msg.name)
        missing = [j for j in joints if j not in names]
        if missing:
            raise BagError(f"{bag.path}: {STATE_TOPIC} lacks joint(s) {', '.join(missing)} "
                           f"(it names {', '.join(names) or 'none'}; see --joints)")
        for field in ('position', 'effort'):
            if len(getattr(msg, field)) != len(names):
                raise BagError(f'{bag.path}: {STATE_TOPIC} has no {field} field for its '
                               f'{len(names)} joints (it holds {len(getattr(msg, field))} values)')
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        if t and stamp <= t[-1]:
            continue  # a re-sent state (a simulator waiting for its controller)
        idx = [names.index(j) for j in joints]
        t.append(stamp)
        q.append(np.asarray(msg.position)[idx])
        u.append(np.asarray(msg.effort)[idx])
    if len(t) < 2:
        raise BagError(f'{bag.path}: {STATE_TOPIC} holds {len(t)} distinct state(s); '
                       'a run needs at least 2')
    return np.array(t), np.array(q), np.array(u)


def _status_errors(bag: Bag, K: int) -> np.ndarray:
    """Row e of every status, a run of identical ones counted once; one per state 0..K-1 (the
    answer to state K may be missing). A re-sent state (at start-up, or whenever the loop
    stalls for a republish period) carries its stamp again, and the controller's answers to
    it are identical (the integral does not advance on an equal stamp)."""
    if STATUS_TOPIC not in bag.types or not bag.messages[STATUS_TOPIC]:
        raise BagError(f'{bag.path}: no {STATUS_TOPIC} messages for the reference '
                       '(record it, or give --reference paper)')
    data = []
    for _, msg in bag.decode(STATUS_TOPIC):
        d = np.asarray(msg.data, dtype=float)
        if d.size != 3 * 7:
            raise BagError(f'{bag.path}: {STATUS_TOPIC} message of {d.size} values, '
                           'expected 7 rows x 3 joints')
        if data and np.array_equal(d, data[-1]):
            continue
        data.append(d)
    if len(data) not in (K, K + 1):
        raise BagError(f'{bag.path}: {len(data)} {STATUS_TOPIC} messages for {K + 1} states: '
                       'they cannot be matched one to one (give --reference paper)')
    return np.array(data[:K])[:, 0:3]


def _endstop_hits(bag: Bag, joints):
    """The simulator's end-stop counters of the last /diagnostics, or None."""
    if not bag.messages.get(DIAGNOSTICS_TOPIC):
        return None
    for _, msg in reversed(bag.decode(DIAGNOSTICS_TOPIC)):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            keys = [f'endstop_hits.{j}' for j in joints]
            if all(k in values for k in keys):
                return np.array([int(values[k]) for k in keys])
    return None


def load_run(path, reference: str = 'status', variant: str | None = None, joints=None,
             allow_truncated: bool = False) -> BagRun:
    """The run recorded in the bag at `path` (BagError says what is missing)."""
    bag = read_bag(path, allow_truncated=allow_truncated)
    joints = list(schema.DEFAULT_JOINTS if joints is None else joints)
    custom = (bag.metadata or {}).get('custom_data') or {}
    variant = variant or custom.get('variant') or 'ot2fsmc'
    if variant not in VARIANTS:
        raise BagError(f'{path}: unknown variant {variant!r} (one of {", ".join(VARIANTS)})')
    t, q, effort = _states(bag, joints)
    K = len(t) - 1
    if reference == 'status':
        e = _status_errors(bag, K)
    else:
        r, _, _ = schema.reference_of(schema.defaults(variant))(t[:-1] - t[0])
        e = r - q[:-1]
    return BagRun(t, q, effort, e, variant, reference, _endstop_hits(bag, joints))


def run_metrics(run: BagRun, settle_time: float = DEFAULT_SETTLE_TIME):
    """The report's metrics of a recorded run."""
    sc = Scenario(dt=run.dt, duration=run.dt * len(run.e), settle_time=settle_time)
    ctrl = schema.controller_params(schema.defaults(run.variant))
    return episode_metrics(run.e, run.u, ctrl, sc, run.endstop_hits)


def write_figures(run: BagRun, out_dir: Path, label: str) -> list[str]:
    """tracking_joint{1,2,3}.png (q and q_d, |e| log scale), control_joint{1,2,3}.png (u)."""
    from .report_plots import JOINTS, _figure, _save
    out_dir.mkdir(parents=True, exist_ok=True)
    t = run.t[:-1] - run.t[0]
    names = []
    for j, (name, sym, unit, eunit) in enumerate(JOINTS):
        fig, ((top,), (bottom,)) = _figure(2, 1, sharex=True, height_ratios=(3, 2))
        top.plot(t, run.r[:, j], color='black', lw=2.5, alpha=0.35,
                 label=f'reference ({run.reference})')
        top.plot(t, run.q[:-1, j], color='tab:green', lw=1.2, label=label)
        top.set(ylabel=f'{sym} ({unit})', title=f'{name}: trajectory tracking, from the bag')
        top.legend(loc='upper right')
        bottom.plot(t, np.maximum(np.abs(run.e[:, j]), 1e-12), color='tab:green', lw=1.0)
        bottom.set(yscale='log', xlabel='t (s)', ylabel=f'|e| ({unit})')
        names.append(_save(fig, out_dir, f'tracking_joint{j + 1}.png'))
        fig, ((ax,),) = _figure(1, 1, size=(9.0, 4.0))
        ax.plot(t, run.u[:, j], color='tab:green', lw=0.8, drawstyle='steps-post', label=label)
        ax.set(xlabel='t (s)', ylabel=f'u{j + 1} ({eunit})',
               title=f'{name}: applied effort, from the bag')
        names.append(_save(fig, out_dir, f'control_joint{j + 1}.png'))
    return names


def add_arguments(ap: argparse.ArgumentParser):
    ap.add_argument('--reference', choices=REFERENCES, default='status',
                    help='where q_d comes from: the controller status in the bag, or the '
                         "paper's reference from the first state on (default %(default)s)")
    ap.add_argument('--variant', choices=VARIANTS, default=None,
                    help="controller parameters for the effort limit and gravity load "
                         "(default: the bag's own, else ot2fsmc)")
    ap.add_argument('--joints', nargs=3, default=None, metavar='NAME',
                    help='joint names in /joint_states (default %(default)s: joint1 joint2 joint3)')
    ap.add_argument('--settle-time', type=float, default=DEFAULT_SETTLE_TIME,
                    help='start of the steady state [s] (default %(default)g)')
    ap.add_argument('--allow-truncated', action='store_true',
                    help='use the complete chunks of a bag its recorder did not close')
    ap.add_argument('--no-plots', action='store_true', help='metrics only')


def run_cli(args) -> int:
    bag_path = Path(args.bag)
    try:
        run = load_run(bag_path, args.reference, args.variant, args.joints, args.allow_truncated)
    except BagError as exc:
        print(f'bag_report: error: {exc}', file=sys.stderr)
        return 2
    m = run_metrics(run, args.settle_time)
    print(f'{bag_path}: {len(run.t)} states, dt {run.dt:g} s, reference from {run.reference}, '
          f'{run.variant} parameters; f = sqrt(int |e|^2 dt) (Eq. 28), steady state from '
          f't = {args.settle_time:g} s')
    print(metrics_table({bag_path.stem: m}))
    if not args.no_plots:
        out = Path(args.out_dir) if args.out_dir else bag_path.with_name(bag_path.stem + '_report')
        names = write_figures(run, out, bag_path.stem)
        print(f'wrote {out}/: {", ".join(names)}')
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='bag_report', description=__doc__.splitlines()[0])
    ap.add_argument('--bag', required=True, help='the MCAP bag of a run')
    ap.add_argument('--out-dir', default=None,
                    help='folder of the figures (default: <bag>_report next to the bag)')
    add_arguments(ap)
    return run_cli(ap.parse_args(argv))


if __name__ == '__main__':
    raise SystemExit(main())
