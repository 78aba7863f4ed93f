"""Cold compile of every kernel `python -m cylarm_tuner.warmup` compiles, from an empty cache
directory, per kernel, against a same-run baseline. Informational only: nothing asserts a speed.

    python bench/bench_compile.py [--baseline DIR] [--repeats N]

Each run is a fresh process with NUMBA_CACHE_DIR set to a new empty directory. It times every
top-level compile (wall and CPU seconds; the kernels a kernel calls compile inside it, a kernel
loaded from the cache by then is not compiled again) and the whole warm-up in one process, then
`python -m cylarm_tuner.warmup --jobs 2` (what `./cylarm setup` runs) in another.

--baseline DIR: a checkout of another revision (for example `git worktree add /tmp/base main`);
its packages go first on PYTHONPATH, in runs alternating with this tree's, so that both see the
same load on the machine. The figures printed are medians over the repeats.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from trees import HERE, environment

# Runs in the child: a listener on Numba's compile events (fired on a cache miss only), then
# the warm-up of whichever tree is first on the path.
CHILD = r'''
import json, sys, time
from numba.core import event

class Timer(event.Listener):
    depth, kernels = 0, []
    def on_start(self, ev):
        if self.depth == 0:
            self.t0 = (time.perf_counter(), time.process_time())
        self.depth += 1
    def on_end(self, ev):
        self.depth -= 1
        if self.depth == 0:
            fn = ev.data['dispatcher'].py_func
            self.kernels.append((fn.__module__.rsplit('.', 1)[-1] + '.' + fn.__name__,
                                 time.perf_counter() - self.t0[0],
                                 time.process_time() - self.t0[1]))

timer = Timer()
event.register('numba:compile', timer)
t0 = (time.perf_counter(), time.process_time())
try:
    from cylarm_tuner.entry_points import warm
except ImportError:  # a baseline tree from before the split
    from cylarm_tuner.warmup import warm
warm()
print(json.dumps({'kernels': timer.kernels, 'wall': time.perf_counter() - t0[0],
                  'cpu': time.process_time() - t0[1]}))
'''


def one_process(tree: str) -> dict:
    with tempfile.TemporaryDirectory() as cache:
        out = subprocess.run([sys.executable, '-c', CHILD],
                             env=environment(tree, NUMBA_CACHE_DIR=cache),
                             capture_output=True, text=True, timeout=1800, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def two_jobs(tree: str) -> float:
    with tempfile.TemporaryDirectory() as cache:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, '-m', 'cylarm_tuner.warmup', '--jobs', '2'],
                       env=environment(tree, NUMBA_CACHE_DIR=cache), capture_output=True,
                       timeout=1800,
                       check=True)
        return time.perf_counter() - t0


def summary(label: str, runs: list[dict], jobs: list[float]) -> None:
    med = statistics.median
    print(f'{label}: warm-up {med(r["wall"] for r in runs):.1f} s wall, '
          f'{med(r["cpu"] for r in runs):.1f} s CPU in one process'
          + (f'; --jobs 2 {med(jobs):.1f} s wall' if jobs else ''))
    names = [k[0] for k in runs[0]['kernels']]
    for name in names:
        walls = [w for r in runs for k, w, _ in r['kernels'] if k == name]
        cpus = [c for r in runs for k, _, c in r['kernels'] if k == name]
        print(f'    {name:34s} {med(walls):6.1f} s wall {med(cpus):6.1f} s CPU')


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--baseline', metavar='DIR', help='a checkout of the revision to compare')
    ap.add_argument('--repeats', type=int, default=3)
    args = ap.parse_args()
    print(f'load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs, '
          f'medians of {args.repeats}')
    new, base, jobs = [], [], []
    for _ in range(args.repeats):
        if args.baseline:
            base.append(one_process(args.baseline))
        new.append(one_process(HERE))
        jobs.append(two_jobs(HERE))
    if args.baseline:
        summary(f'baseline {args.baseline}', base, [])
    summary('this tree', new, jobs)
    print(f'load average {os.getloadavg()[0]:.1f} at the end')


if __name__ == '__main__':
    main()
