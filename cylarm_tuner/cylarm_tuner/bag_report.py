"""The report's metrics and tracking/control figures from a recorded run (any MCAP bag).

    python -m cylarm_tuner.bag_report --bag FILE.mcap [--reference status|paper]
        [--variant ot2fsmc] [--joints joint1 joint2 joint3] [--out-dir DIR]
    (also: ros2 run cylarm_tuner bag_report ..., python -m cylarm_tuner.report --bag FILE)

Works on the main job's bags and on a real arm's `ros2 bag record` of the same topics. What it
needs: /joint_states with the three joints by name (any order, extra joints ignored), position
and effort (the effort applied over the period that ends at the state, as joint_state_broadcaster
reports it); and the reference, from /cylarm_controller/status (row e = q_d - q of the status
whose answer tag names the state's stamp: topics recorded from different moments still pair
state by state) or, with --reference paper, the controller's built-in reference at the recorded
stamps. Metrics are those of the report (metrics.py through episode.episode_metrics): e at
the states 0..K-1, the effort applied after each; the controller parameters (effort limit,
gravity model) are the variant's defaults. A bag without what is needed, or one that lost
messages inside the run, is refused with one line naming the topic, field or stamps (exit 2).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cylarm_common.interface import (ANSWER_TAG, DIAGNOSTICS_TOPIC, STATE_TOPIC, STATUS_TOPIC,
                                     stamp_ns, tagged_stamp)
from cylarm_controller_node import schema
from cylarm_controller_node.laws import VARIANTS

from .bag import Bag, BagError, read_bag
from .cli import EXIT_OK, EXIT_BAD_INPUT, OneLineParser, broken_pipe, finite_at_least
from .episode import Scenario, episode_metrics
from .metrics import DEFAULT_SETTLE_TIME
from .table import metrics_table

REFERENCES = ('status', 'paper')


@dataclass
class BagRun:
    """The states of a run the bag holds whole: at each stamp t (K,) the position q, the error
    e = q_d - q and the effort u applied over the period after it (the next state's effort
    field); all (K, 3) but t.

    `origin` is the stamp at which the reference time (and the settle time) count from zero;
    `recorded` is how many distinct states the bag holds; `notes` say which were left out.
    """

    t: np.ndarray
    q: np.ndarray
    u: np.ndarray
    e: np.ndarray
    dt: float  # the period: the median step between recorded stamps
    variant: str
    reference: str
    endstop_hits: np.ndarray | None = None
    origin: float = 0.0
    recorded: int = 0
    notes: list = field(default_factory=list)

    @property
    def r(self) -> np.ndarray:
        return self.e + self.q


def _states(bag: Bag, joints):
    """Stamps (ns), positions and efforts of the distinct states, in the order received."""
    if STATE_TOPIC not in bag.types or not bag.messages[STATE_TOPIC]:
        raise BagError(f'{bag.path}: no {STATE_TOPIC} messages (topics: '
                       f"{', '.join(sorted(bag.types)) or 'none'})")
    bag.require_type(STATE_TOPIC, 'sensor_msgs/msg/JointState')
    ns, q, u = [], [], []
    for _, msg in bag.decode(STATE_TOPIC):
        names = list(msg.name)
        missing = [j for j in joints if j not in names]
        if missing:
            raise BagError(f"{bag.path}: {STATE_TOPIC} lacks joint(s) {', '.join(missing)} "
                           f"(it names {', '.join(names) or 'none'}; see --joints)")
        for field_name in ('position', 'effort'):
            if len(getattr(msg, field_name)) != len(names):
                raise BagError(f'{bag.path}: {STATE_TOPIC} has no {field_name} field for its '
                               f'{len(names)} joints (it holds '
                               f'{len(getattr(msg, field_name))} values)')
        stamp = stamp_ns(msg.header.stamp)
        if ns and stamp <= ns[-1]:
            continue  # a re-sent state (a simulator waiting for its controller)
        idx = [names.index(j) for j in joints]
        ns.append(stamp)
        q.append(np.asarray(msg.position)[idx])
        u.append(np.asarray(msg.effort)[idx])
    if len(ns) < 2:
        raise BagError(f'{bag.path}: {STATE_TOPIC} holds {len(ns)} distinct state(s); '
                       'a run needs at least 2')
    return np.array(ns, dtype=np.int64), np.array(q), np.array(u)


def _status_errors(bag: Bag) -> dict:
    """Row e of each status, keyed by the stamp (ns) of the state it answers (the tag in its
    layout). The answers to a re-sent state share its stamp and are equal (e = q_d - q of
    that state); the first is kept."""
    if STATUS_TOPIC not in bag.types or not bag.messages[STATUS_TOPIC]:
        raise BagError(f'{bag.path}: no {STATUS_TOPIC} messages for the reference '
                       '(record it, or give --reference paper)')
    bag.require_type(STATUS_TOPIC, 'std_msgs/msg/Float64MultiArray')
    out = {}
    for i, (_, msg) in enumerate(bag.decode(STATUS_TOPIC)):
        d = np.asarray(msg.data, dtype=float)
        if d.size != 3 * 7:
            raise BagError(f'{bag.path}: {STATUS_TOPIC} message of {d.size} values, '
                           'expected 7 rows x 3 joints')
        stamp = tagged_stamp(msg.layout.dim)
        if stamp is None or stamp < 0:
            raise BagError(f'{bag.path}: {STATUS_TOPIC} message {i} names no state it answers '
                           f'(no valid {ANSWER_TAG}<ns> label in its layout; recorded from a '
                           'controller that did not tag its status?): it cannot be matched '
                           'to a state (give --reference paper)')
        out.setdefault(stamp, d[0:3])
    return out


def _usable(bag: Bag, ns: np.ndarray, answered: np.ndarray, what: str):
    """Indices of the states whose e and applied effort the bag holds: answered (`answered`)
    and followed by the next state (one period later). The rest are left out and the notes
    say which: at the ends, states recorded before or after the topic that answers them;
    inside, states the controller did not answer (a missed real-time period) or the bag
    lost, and states whose successor the bag does not hold."""
    step = np.diff(ns)
    period = float(np.median(step))
    followed = np.append(step <= 1.5 * period, False)
    used = np.flatnonzero(answered & followed)
    if not used.size:
        raise BagError(f'{bag.path}: none of the {len(ns)} states of {STATE_TOPIC} has '
                       f'{what} and a next state in the bag'
                       + (' (give --reference paper)' if what != 'a reference' else ''))
    a, b = int(used[0]), int(used[-1])  # state b + 1 ends the run: its effort is b's
    t = 1e-9 * ns
    unanswered = np.flatnonzero(~answered)
    before, after = unanswered[unanswered < a], unanswered[unanswered > b + 1]
    inside = unanswered[(unanswered > a) & (unanswered <= b)]
    gaps = np.flatnonzero(answered[:-1] & ~followed[:-1])
    notes = []
    if before.size:
        notes.append(f'{before.size} state(s) from t = {t[0]:.3f} s have no {what} in the '
                     f'bag (recorded before it): the run starts at t = {t[a]:.3f} s')
    if after.size:
        notes.append(f'{after.size} state(s) after t = {t[b + 1]:.3f} s have no {what} in '
                     'the bag (recorded after it): left out')
    if inside.size:
        notes.append(f'{inside.size} state(s) inside the run have no {what} in the bag '
                     f'({_stamps(ns[inside])}; not answered, or lost): left out')
    if gaps.size:
        notes.append(f'{gaps.size} state(s) are not followed by the next state in the bag '
                     f'({_stamps(ns[gaps])}, then a step of {1e-9 * step[gaps[0]]:g} s for a '
                     f'period of {1e-9 * period:g} s): the effort applied after them is '
                     'unknown, left out')
    return used, 1e-9 * period, notes


def _stamps(ns, most: int = 3) -> str:
    shown = ', '.join(f'{1e-9 * x:.3f}' for x in ns[:most])
    return f't = {shown}{", ..." if len(ns) > most else ""} s'


def _endstop_hits(bag: Bag, joints):
    """The simulator's end-stop counters of the last /diagnostics, or None."""
    if not bag.messages.get(DIAGNOSTICS_TOPIC):
        return None
    bag.require_type(DIAGNOSTICS_TOPIC, 'diagnostic_msgs/msg/DiagnosticArray')
    for _, msg in reversed(bag.decode(DIAGNOSTICS_TOPIC)):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            keys = [f'endstop_hits.{j}' for j in joints]
            if all(k in values for k in keys):
                try:
                    return np.array([int(values[k]) for k in keys])
                except ValueError:
                    raise BagError(f'{bag.path}: {DIAGNOSTICS_TOPIC} end-stop counters '
                                   f'{[values[k] for k in keys]} are not integers') from None
    return None


def load_run(path, reference: str = 'status', variant: str | None = None, joints=None,
             allow_truncated: bool = False, origin: float = 0.0) -> BagRun:
    """The run recorded in the bag at `path` (BagError says what is missing).

    Each state is matched to the status that answers it by stamp; with reference 'paper'
    q_d is the variant's built-in reference at t = stamp - `origin` (s).
    """
    bag = read_bag(path, allow_truncated=allow_truncated)
    joints = list(schema.DEFAULT_JOINTS if joints is None else joints)
    custom = bag.metadata.get('custom_data')
    variant = variant or (custom.get('variant') if isinstance(custom, dict) else None) \
        or 'ot2fsmc'
    if variant not in VARIANTS:
        raise BagError(f'{path}: unknown variant {variant!r} (one of {", ".join(VARIANTS)})')
    ns, q, effort = _states(bag, joints)
    if reference == 'status':
        errors = _status_errors(bag)
        answered = np.array([x in errors for x in ns.tolist()])
        used, dt, notes = _usable(bag, ns, answered, f'{STATUS_TOPIC} answer')
        e = np.array([errors[x] for x in ns[used].tolist()])
    else:
        used, dt, notes = _usable(bag, ns, np.ones(len(ns), bool), 'a reference')
        r, _, _ = schema.reference_of(schema.defaults(variant))(1e-9 * ns[used] - origin)
        e = r - q[used]
    u = effort[used + 1]
    bad = ~(np.isfinite(q[used]) & np.isfinite(u) & np.isfinite(e)).all(axis=1)
    if bad.any():  # the metrics would be nan: say where instead
        raise BagError(f'{path}: non-finite position, effort or e at {bad.sum()} state(s) '
                       f'({_stamps(ns[used][bad])})')
    return BagRun(1e-9 * ns[used], q[used], u, e, dt, variant, reference,
                  _endstop_hits(bag, joints), origin, len(ns), notes)


def run_metrics(run: BagRun, settle_time: float = DEFAULT_SETTLE_TIME):
    """The report's metrics of a recorded run, over its states; the steady state starts at
    the stamp origin + settle_time (all of a run recorded later is steady state)."""
    transient = int(np.count_nonzero(run.t < run.origin + settle_time))
    sc = Scenario(dt=run.dt, duration=run.dt * len(run.e), settle_time=transient * run.dt)
    ctrl = schema.controller_params(schema.defaults(run.variant))
    return episode_metrics(run.e, run.u, ctrl, sc, run.endstop_hits)


def write_figures(run: BagRun, out_dir: Path, label: str) -> list[str]:
    """tracking_joint{1,2,3}.png (q and q_d, |e| log scale), control_joint{1,2,3}.png (u)."""
    from .report_plots import JOINTS, new_figure, save_figure
    out_dir.mkdir(parents=True, exist_ok=True)
    t = run.t  # the stamps, so the reference's time is the one plotted
    names = []
    for j, (name, sym, unit, eunit) in enumerate(JOINTS):
        fig, ((top,), (bottom,)) = new_figure(2, 1, sharex=True, height_ratios=(3, 2))
        top.plot(t, run.r[:, j], color='black', lw=2.5, alpha=0.35,
                 label=f'reference ({run.reference})')
        top.plot(t, run.q[:, j], color='tab:green', lw=1.2, label=label)
        top.set(ylabel=f'{sym} ({unit})', title=f'{name}: trajectory tracking, from the bag')
        top.legend(loc='upper right')
        bottom.plot(t, np.maximum(np.abs(run.e[:, j]), 1e-12), color='tab:green', lw=1.0)
        bottom.set(yscale='log', xlabel='t (s)', ylabel=f'|e| ({unit})')
        names.append(save_figure(fig, out_dir, f'tracking_joint{j + 1}.png'))
        fig, ((ax,),) = new_figure(1, 1, size=(9.0, 4.0))
        ax.plot(t, run.u[:, j], color='tab:green', lw=0.8, drawstyle='steps-post', label=label)
        ax.set(xlabel='t (s)', ylabel=f'u{j + 1} ({eunit})',
               title=f'{name}: applied effort, from the bag')
        names.append(save_figure(fig, out_dir, f'control_joint{j + 1}.png'))
    return names


def add_arguments(ap: argparse.ArgumentParser):
    ap.add_argument('--reference', choices=REFERENCES, default='status',
                    help='where q_d comes from: the controller status in the bag (matched to '
                         "each state by the stamp it answers), or the paper's reference at "
                         'the recorded stamps (default %(default)s)')
    ap.add_argument('--reference-origin', type=finite_at_least(), default=0.0,
                    metavar='S',
                    help="stamp [s] at which the paper's reference and the settle time start "
                         "(default %(default)g: the simulator's first state; a controller "
                         'counts from the first state it received)')
    ap.add_argument('--variant', choices=VARIANTS, default=None,
                    help="controller parameters for the effort limit and gravity load "
                         "(default: the bag's own, else ot2fsmc)")
    ap.add_argument('--joints', nargs=3, default=None, metavar='NAME',
                    help='joint names in /joint_states (default %(default)s: joint1 joint2 joint3)')
    ap.add_argument('--settle-time', type=finite_at_least(0.0), default=DEFAULT_SETTLE_TIME,
                    help='start of the steady state [s after the reference origin] '
                         '(default %(default)g)')
    ap.add_argument('--allow-truncated', action='store_true',
                    help='use the complete chunks of a bag its recorder did not close')
    ap.add_argument('--no-plots', action='store_true', help='metrics only')


def _out_dir_problem(out: Path) -> str | None:
    """Why the figures cannot be written to `out` (made if missing), or None."""
    if out.exists() and not out.is_dir():
        return f'--out-dir {out} is a file, not a folder'
    try:
        out.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=out).close()
    except OSError as exc:
        return f'--out-dir {out}: cannot write there ({exc.strerror or exc})'
    return None


def report_bag(args) -> int:
    """The metrics table and figures of the bag of parsed options `args` (add_arguments, plus
    bag and out_dir): exit status 0 done, 2 a bag or option that cannot give the metrics (one
    line). For this module's command line and report's --bag."""
    bag_path = Path(args.bag)
    out = None
    if not args.no_plots:
        out = Path(args.out_dir) if args.out_dir else bag_path.with_name(bag_path.stem + '_report')
    try:
        run = load_run(bag_path, args.reference, args.variant, args.joints, args.allow_truncated,
                       args.reference_origin)
        problem = None if out is None else _out_dir_problem(out)
        if problem:
            raise BagError(problem)
    except BagError as exc:
        print(f'bag_report: error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    m = run_metrics(run, args.settle_time)
    print(f'{bag_path}: {len(run.t)} of {run.recorded} states from t = {run.t[0]:.3f} s, '
          f'dt {run.dt:g} s, reference from {run.reference}'
          + (f' (t = stamp - {run.origin:g} s)' if run.reference == 'paper' else '')
          + f', {run.variant} parameters; f = sqrt(int |e|^2 dt) '
          f'(Eq. 28), steady state from t = {run.origin + args.settle_time:g} s')
    for note in run.notes:
        print(f'note: {note}')
    print(metrics_table({bag_path.stem: m}))
    if out is not None:
        names = write_figures(run, out, bag_path.stem)
        print(f'wrote {out}/: {", ".join(names)}')
    return EXIT_OK


def main(argv=None) -> int:
    ap = OneLineParser(prog='bag_report', description=__doc__.splitlines()[0])
    ap.add_argument('--bag', required=True, help='the MCAP bag of a run')
    ap.add_argument('--out-dir', default=None,
                    help='folder of the figures (default: <bag>_report next to the bag)')
    add_arguments(ap)
    args = ap.parse_args(argv)
    try:
        return report_bag(args)
    except BrokenPipeError:  # `bag_report ... | head`: the reader went away
        return broken_pipe()


if __name__ == '__main__':
    from cylarm_common.exits import run_main
    run_main(main)
