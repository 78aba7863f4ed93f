"""What the benchmarks share to compare two revisions of the code side by side in one run.

A tree is a checkout (this one, or a baseline such as `git worktree add /tmp/base main`); its
packages go first on PYTHONPATH of a child process, so each measurement imports that tree's
code. The benchmarks alternate the trees, so that both see the same load on the machine.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

PACKAGES = ('cylarm_common', 'cylarm_controller_node', 'cylarm_sim_node', 'cylarm_tuner')
HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))   # this checkout


def environment(tree: str, **extra) -> dict:
    """os.environ with `tree`'s packages first on PYTHONPATH, and `extra` variables."""
    env = dict(os.environ, **extra)
    env['PYTHONPATH'] = os.pathsep.join([os.path.join(tree, p) for p in PACKAGES]
                                        + [env.get('PYTHONPATH', '')]).rstrip(os.pathsep)
    return env


def run_child(script: str, tree: str, what: str, timeout: float = 3600) -> dict:
    """`python script --child what` with `tree`'s packages; the JSON of its last output line."""
    done = subprocess.run([sys.executable, os.path.abspath(script), '--child', what],
                          env=environment(tree), capture_output=True, text=True,
                          timeout=timeout, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def arguments(doc: str, children: dict) -> argparse.Namespace:
    """--baseline DIR and --repeats N of a benchmark script. With the hidden --child WHAT (a
    child process of `medians`), prints the JSON of children[WHAT]() and exits instead."""
    ap = argparse.ArgumentParser(description=doc.split('\n\n')[0])
    ap.add_argument('--baseline', metavar='DIR', help='a checkout of the revision to compare')
    ap.add_argument('--repeats', type=int, default=3, help='processes per tree (default 3)')
    ap.add_argument('--child', choices=tuple(children), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(children[args.child]()))
        raise SystemExit(0)
    return args


def medians(script: str, args, what: str = 'measure') -> dict:
    """{'baseline' (with --baseline), 'this tree': {name: median over --repeats processes}},
    the trees measured in turn; the raw runs under the key 'runs'."""
    trees = ([('baseline', args.baseline)] if args.baseline else []) + [('this tree', HERE)]
    runs = {label: [] for label, _ in trees}
    for _ in range(args.repeats):
        for label, tree in trees:
            runs[label].append(run_child(script, tree, what))
    out = {label: {k: statistics.median(r[k] for r in rs) for k, v in rs[0].items()
                   if isinstance(v, (int, float))} for label, rs in runs.items()}
    out['runs'] = runs
    return out


def against_oracle(script: str, doc: str, measure, oracle, how: str) -> tuple:
    """The run of a benchmark with a NumPy-oracle figure: (args, medians, the oracle's figures),
    after a line with the load and `how` the figures are taken."""
    args = arguments(doc, {'measure': measure, 'oracle': oracle})
    print(f'load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; {how}')
    return args, medians(script, args), run_child(script, HERE, 'oracle')
