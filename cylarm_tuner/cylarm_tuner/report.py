"""report: the controller comparison of the paper (Sec. 4, Figs. 9-17), reproduced in process.

    python -m cylarm_tuner.report [--out-dir out/report] [--samples 200] [--seed 0]
                                  [--duration 20] [--history FILE] [--quick]
    python -m cylarm_tuner.report --campaign out/campaign --out-dir docs/report [--samples 200]

With --campaign the report compares the campaign's tuned sets over their seeds on the tuning
scenarios and on held-out plants (campaign_report; --seed is then the held-out plants' seed,
default campaign_report.HOLDOUT_SEED). Without it, as follows.

Runs smc, t1fsmc, t2fsmc and ot2fsmc, each with its shipped parameter set
(``schema.defaults(variant)``), on the paper scenario (``episode.Scenario``: q(0) = 0,
dt = 10 ms, efforts clipped to +-10, reference r1 = sin(t/2), r2 = 0.2 + 0.05 cos(t/1.5),
r3 = 0.1 + 0.1 sin(t/3)) against three sets of plants:

1. the nominal plant (Table 2), no disturbance;
2. the +-4 % corners of Eq. 29-30 (``scenarios.plant_cases('corners')``): all masses and
   inertias -4 %, all +4 %, and the two mixed corners (masses -4 % with inertias +4 %, and the
   reverse); no disturbance. The nominal plant and the corners run as ONE batched episode;
3. a Monte Carlo of N plants (``scenarios.plant_cases('random:N', seed)``: each of the six
   masses and inertias independently uniform within +-4 %) WITH a disturbance, in ONE batched
   episode per variant: on every joint j, d_j(t) = A_j sin(w_j t + phi_j) with A_j uniform in
   [0, 0.3] (N m on joint 1, N on joints 2-3), w_j uniform in [0.5, 5] rad/s and phi_j uniform
   in [0, 2 pi), drawn per plant from numpy.random.default_rng([1, seed]) (one (N, 9) draw, so
   the first n plants of N are the n plants of a smaller run with the same seed).

It prints the metrics table of the nominal plant (``table.metrics_table``: f of Eq. 28 with the
joints summed, per-joint RMSE, steady-state max error, chattering as total variation, energy net
of gravity, saturated time), the robustness table (mean, median, p95 and worst f over the
corners and over the Monte Carlo, mean chattering), and verdicts on the paper's claims,
computed from those numbers. Into --out-dir it writes report.md, results.json (every number)
and the plots tracking_joint{1,2,3}.png, control_joint{1,2,3}.png (Figs. 12-17),
membership.png (Figs. 9-11: t2fsmc defaults before tuning, ot2fsmc after), convergence.png (the
WOA curve of --history, if one is found) and robustness.png.

--quick: 20 plants and 6 s episodes (for tests), unless --samples or --duration say otherwise.

--bag FILE: the metrics and figures of a recorded run instead (bag_report, with its options
--reference, --variant, --joints, --settle-time, --allow-truncated, --no-plots).

Ctrl-C or SIGTERM stops the simulation with nothing written (status 0); once the files are
being written they are finished first. Exit status (README, "Exit status"): 0 done or stopped,
1 a file could not be written, 2 bad options or an unusable campaign folder (one line).
"""
from __future__ import annotations

if __name__ == '__main__':  # an executable: a signal during the imports below exits 0
    from cylarm_common.exits import exit_on_signals
    exit_on_signals('report: stopped before it started; nothing written')

import argparse
import math
import shlex
import sys
from pathlib import Path

from cylarm_common.exits import NotedStop

from . import bag_report, report_run
from .cli import OneLineParser
from .files import check_writable
from .report_run import FALLBACK_HISTORY, HISTORY_NAME
from .report_sim import DEFAULT_DURATION, DEFAULT_OUT_DIR, DEFAULT_SAMPLES, PROG, Settings

QUICK_SAMPLES = 20
QUICK_DURATION = 6.0  # s (the steady state then starts at 3 s: Settings.settle_time)

# ---------------------------------------------------------------------------------------------
# CLI

def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog=PROG, see_help=True, description=__doc__.splitlines()[0],
                       epilog='Exit status: 0 done or stopped by Ctrl-C/SIGTERM, 1 a file could '
                       'not be written, 2 bad options, bag or campaign folder.')
    ap.add_argument('--out-dir', default=None,
                    help=f'default {DEFAULT_OUT_DIR} (with --bag: <bag>_report beside the bag)')
    ap.add_argument('--samples', type=int, default=None,
                    help=f'Monte Carlo plants (default {DEFAULT_SAMPLES}, --quick {QUICK_SAMPLES})')
    ap.add_argument('--seed', type=int, default=None,
                    help='Monte Carlo seed (default 0; with --campaign the held-out seed)')
    ap.add_argument('--duration', type=float, default=None,
                    help=f'episode length in s (default {DEFAULT_DURATION:g}, --quick '
                    f'{QUICK_DURATION:g})')
    ap.add_argument('--history', default=None,
                    help=f'WOA history JSON for convergence.png (default: config/{HISTORY_NAME} '
                    f'of cylarm_controller_node, then {FALLBACK_HISTORY})')
    ap.add_argument('--quick', action='store_true', help='few plants, short episodes (tests)')
    ap.add_argument('--campaign', default=None, metavar='DIR',
                    help='build the report from this campaign folder (campaign executable)')
    bag = ap.add_argument_group(
        'a recorded run', 'with --bag the report is the metrics and figures of that run '
        '(bag_report; --out-dir then defaults to <bag>_report beside it)')
    bag.add_argument('--bag', metavar='FILE', default=None,
                     help='an MCAP bag of a run (ours, or a real arm\'s ros2 bag record)')
    bag_report.add_arguments(bag)
    ap.bag_actions = bag._group_actions  # given without --bag: an error (_settings)
    ap.report_actions = [x for x in ap._actions if x.dest in REPORT_ONLY]  # given with --bag
    return ap


REPORT_ONLY = ('samples', 'seed', 'duration', 'history', 'quick', 'campaign')


def _given(actions, a) -> list[str]:
    return [x.option_strings[0] for x in actions if getattr(a, x.dest) != x.default]


def settings_from_args(argv=None) -> Settings:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = build_parser()
    return _settings(ap, ap.parse_args(argv), argv)


def _settings(ap, a, argv) -> Settings:
    stray = _given(ap.bag_actions, a)
    if stray:
        ap.error(f"{', '.join(stray)}: an option of --bag (a recorded run)")
    if a.out_dir is None:
        a.out_dir = DEFAULT_OUT_DIR
    samples = a.samples if a.samples is not None else (
        QUICK_SAMPLES if a.quick else DEFAULT_SAMPLES)
    duration = a.duration if a.duration is not None else (
        QUICK_DURATION if a.quick else DEFAULT_DURATION)
    if samples < 1:
        ap.error('--samples must be >= 1')
    if not (math.isfinite(duration) and duration > 0):
        ap.error('--duration must be > 0')
    if a.history is not None and not Path(a.history).is_file():
        ap.error(f'--history {a.history}: no such file')
    if a.campaign is not None and not (Path(a.campaign) / 'campaign.json').is_file():
        ap.error(f'--campaign {a.campaign}: no campaign.json there')
    reason = check_writable(Path(a.out_dir) / 'report.md')
    if reason:
        ap.error(f'--out-dir: {reason}')
    seed = a.seed if a.seed is not None or a.campaign else 0
    return Settings(out_dir=Path(a.out_dir), samples=samples, seed=seed, duration=duration,
                    history=None if a.history is None else Path(a.history), quick=a.quick,
                    command=' '.join([PROG] + [shlex.quote(x) for x in argv]),
                    campaign=None if a.campaign is None else Path(a.campaign))


def main(argv=None) -> int:
    """The CLI; Ctrl-C and SIGTERM are noted from its first line to its last (exits.NotedStop)
    and raise KeyboardInterrupt only while it computes."""
    argv = sys.argv[1:] if argv is None else list(argv)
    with NotedStop() as stop:
        ap = build_parser()
        a = ap.parse_args(argv)
        if a.bag is None:
            return report_run.build(_settings(ap, a, argv), stop)
        stray = _given(ap.report_actions, a)   # a recorded run: bag_report's options only
        if stray:
            ap.error(f"{', '.join(stray)}: not an option of --bag (a recorded run)")
        return report_run.finished(lambda: _bag(a, stop))


def _bag(args, stop: NotedStop) -> int:
    with stop.raising():
        return bag_report.report_bag(args)


if __name__ == '__main__':
    from cylarm_common.exits import run_main
    run_main(main)
