"""Where real-time periods are lost: simulator and controller at one rate, every period traced.

    python bench/trace_realtime.py [--rate 100] [--seconds 600] [--no-freeze] [--slowest 12]

Starts the controller and the simulator the way their executables run (`node_main.run`), each
in a wrapper that keeps in memory: the simulator's publish, answer and step times (and the
steps it skipped), the controller's state-callback start and end, and every garbage collection
of either process (`gc.callbacks`). Beside them runs a stall detector: a process that shares
nothing with the loop and sleeps 1 ms at a time, logging every wake-up more than 1 ms late, so
stalls of the machine itself show in it too. `--no-freeze` runs the nodes without
`node_main.settle_heap` (as before it existed).

Prints, after a 5 s warm-up: periods answered, missed and skipped; each run of missed periods
with the collections and stalls around it; the slowest answers with where their time went
(publish to the controller's callback, the callback, back to the simulator) and the largest
stall the detector saw within 15 ms; the longest collection of each generation per process.
Figures only; nothing here asserts a speed.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

WARM_UP = 5.0  # s after the simulator's first publish

# The node wrapper: argv[1] role (sim, controller), argv[2] output .npz, argv[3] freeze|no-freeze,
# then the node's own arguments.
_NODE = """
import atexit, gc, sys, time
import numpy as np
role, out, freeze = sys.argv[1:4]
del sys.argv[1:4]
from cylarm_common import loop_thread, node_main
if freeze == 'no-freeze':
    node_main.settle_heap = lambda: None
collections, started = [], [0.0]
def on_gc(phase, info):
    if phase == 'start':
        started[0] = time.monotonic()
    else:
        collections.append((info['generation'], started[0], time.monotonic()))
gc.callbacks.append(on_gc)
# sim: (0 publish | 1 answer | 2 step, t, steps skipped so far); controller: (start, end, 0)
events = []
if role == 'sim':
    from cylarm_sim_node import lockstep, sim_node as node_module
    tickers = []
    ticker_init = loop_thread.Ticker.__init__
    def init(self, *a, **k):
        ticker_init(self, *a, **k)
        tickers.append(self)
    loop_thread.Ticker.__init__ = init
    A = lockstep.AnswerStats
    published, answer, step = A.published, A.answer, A.step
    def on_published(self, now):
        events.append((0, now, 0)); published(self, now)
    def on_answer(self, now):
        events.append((1, now, 0)); answer(self, now)
    def on_step(self):
        events.append((2, time.monotonic(), tickers[0].skipped if tickers else 0)); step(self)
    A.published, A.answer, A.step = on_published, on_answer, on_step
else:
    from cylarm_controller_node import controller_node as node_module
    deliver = loop_thread.LoopSubscription._deliver
    def on_deliver(self, msg):
        t = time.monotonic(); deliver(self, msg); events.append((t, time.monotonic(), 0))
    loop_thread.LoopSubscription._deliver = on_deliver
atexit.register(lambda: np.savez(out, events=np.array(events, float).reshape(-1, 3),
                                 gc=np.array(collections, float).reshape(-1, 3)))
sys.exit(node_module.main())
"""

# The stall detector: argv[1] output .npy; (deadline, lateness) of every wake-up > 1 ms late.
_STALLS = """
import gc, signal, sys, time
import numpy as np
gc.disable()  # its own collections must not look like stalls of the machine
stop = []
signal.signal(signal.SIGINT, lambda *a: stop.append(1))
late, deadline, period = [], time.monotonic(), 1e-3
while not stop:
    deadline += period
    time.sleep(max(0.0, deadline - time.monotonic()))
    now = time.monotonic()
    if now - deadline > period:
        late.append((deadline, now - deadline))
        deadline = now
np.save(sys.argv[1], np.array(late, float).reshape(-1, 2))
"""


def trace(rate: float, seconds: float, freeze: bool, tmp: str):
    from cylarm_tuner.ros_processes import private_domain, stop_processes
    mode = 'freeze' if freeze else 'no-freeze'
    paths = {k: os.path.join(tmp, f'{k}.npz') for k in ('sim', 'controller')}
    stall_path = os.path.join(tmp, 'stalls.npy')
    quiet = {'stdout': subprocess.DEVNULL, 'stderr': subprocess.DEVNULL}
    with private_domain():
        detector = subprocess.Popen([sys.executable, '-c', _STALLS, stall_path], **quiet)
        nodes = [subprocess.Popen([sys.executable, '-c', _NODE, 'controller',
                                   paths['controller'], mode], **quiet),
                 subprocess.Popen([sys.executable, '-c', _NODE, 'sim', paths['sim'], mode,
                                   '--ros-args', '-p', 'mode:=realtime', '-p',
                                   f'publish_rate:={rate}'], **quiet)]
        try:
            end = time.monotonic() + WARM_UP + seconds + 2.0
            while time.monotonic() < end:
                time.sleep(min(10.0, max(0.0, end - time.monotonic())))
                left = end - time.monotonic()
                print(f'  tracing: {max(left, 0):.0f} s left', file=sys.stderr, flush=True)
        finally:
            stop_processes(nodes)
            detector.send_signal(signal.SIGINT)
            detector.wait(timeout=10)
    return np.load(paths['sim']), np.load(paths['controller']), np.load(stall_path)


def periods(sim_events, t_from):
    """[(publish time, answer time or nan)] for states published after `t_from`."""
    out, pub = [], None
    for kind, t, _ in sim_events:
        if kind == 0:
            pub = t
        elif pub is not None and kind in (1, 2):
            if pub >= t_from:
                out.append((pub, t if kind == 1 else np.nan))
            pub = None
    return np.array(out, float).reshape(-1, 2)


def report(sim, ctl, stalls, rate: float, slowest: int):
    ev, cb = sim['events'], ctl['events']
    t0 = ev[0, 1]
    t_from = t0 + WARM_UP
    per = periods(ev, t_from)
    missed = per[np.isnan(per[:, 1])]
    answered = per[~np.isnan(per[:, 1])]
    steps = ev[(ev[:, 0] == 2) & (ev[:, 1] >= t_from)]
    skipped = int(steps[-1, 2] - steps[0, 2]) if len(steps) else 0
    lat = 1e3 * (answered[:, 1] - answered[:, 0])
    print(f'{rate:g} Hz, {len(per)} periods after the warm-up: {len(answered)} answered, '
          f'{len(missed)} missed, {skipped} steps skipped by the simulator; answer latency '
          f'median {np.median(lat):.3f} ms, p99 {np.percentile(lat, 99):.3f}, '
          f'max {lat.max():.3f}')
    stalls = stalls[stalls[:, 0] >= t_from]
    print(f'stall detector: {len(stalls)} wake-ups more than 1 ms late, '
          f'{int(np.sum(stalls[:, 1] > 3e-3))} more than 3 ms, largest '
          f'{1e3 * stalls[:, 1].max() if len(stalls) else 0:.1f} ms')

    def collections_near(a, b):
        """Collections of either process overlapping [a, b] widened by 15 ms: one that began
        just after a state was published holds the answer up as well."""
        out = []
        for who, g in (('controller', ctl['gc']), ('simulator', sim['gc'])):
            for gen, s, e in g:
                if s < b + 0.015 and e > a - 0.015:
                    out.append(f'{who} generation {int(gen)} collection {1e3 * (e - s):.1f} ms')
        return out

    def largest_stall(a, b):
        near = stalls[(stalls[:, 0] > a - 0.015) & (stalls[:, 0] < b + 0.015), 1]
        return f'{1e3 * near.max():.1f} ms' if len(near) else 'none'

    if len(missed):
        runs = np.split(missed[:, 0], np.flatnonzero(np.diff(missed[:, 0]) > 1.5 / rate) + 1)
        for run in runs:
            a, b = run[0], run[-1] + 1.0 / rate
            why = collections_near(a, b) or ['no collection']
            print(f'  missed {len(run)} period(s) from t = {a - t0:.3f} s: ' + '; '.join(why)
                  + f'; largest stall within 15 ms {largest_stall(a, b)}')
    print(f'slowest {slowest} answers (t, latency: to the controller + its callback + back; '
          'largest stall and collections within 15 ms):')
    for i in np.argsort(-lat)[:slowest]:
        p, a = answered[i]
        # the callback that answered: the last to end before the answer arrived (its start may
        # precede `p`, the moment the simulator's publish call returned)
        j = max(np.searchsorted(cb[:, 1], a, side='right') - 1, 0)
        start, end = cb[j, 0], cb[j, 1]
        print(f'  t = {p - t0:8.3f} s  {lat[i]:.2f} ms: {1e3 * (start - p):.2f} + '
              f'{1e3 * (end - start):.2f} + {1e3 * (a - end):.2f}; stall {largest_stall(p, a)}'
              + ''.join(f'; {c}' for c in collections_near(p, a)))
    for who, g in (('controller', ctl['gc']), ('simulator', sim['gc'])):
        g = g[g[:, 1] >= t_from]
        parts = []
        for gen in (0, 1, 2):
            mine = g[g[:, 0] == gen]
            d = 1e3 * (mine[:, 2] - mine[:, 1])
            parts.append(f'generation {gen}: {len(d)}' + (
                f', longest {d.max():.2f} ms at t = {mine[np.argmax(d), 1] - t0:.3f} s'
                if len(d) else ''))
        print(f'{who} collections after the warm-up: ' + '; '.join(parts))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rate', type=float, default=100.0, help='publish_rate [Hz]')
    ap.add_argument('--seconds', type=float, default=600.0, help='traced seconds after warm-up')
    ap.add_argument('--no-freeze', action='store_true',
                    help='run the nodes without node_main.settle_heap')
    ap.add_argument('--slowest', type=int, default=12, help='how many slowest answers to list')
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        sim, ctl, stalls = trace(args.rate, args.seconds, not args.no_freeze, tmp)
        print(f"start-up heap {'not ' if args.no_freeze else ''}frozen")
        report(sim, ctl, stalls, args.rate, args.slowest)


if __name__ == '__main__':
    main()
