"""The paper scenario, in process, for every controller variant: prints the metrics table.

    python -m cylarm_tuner.demo [--duration 20] [--variants smc t2fsmc ...]
"""
from __future__ import annotations

import argparse
import time

from cylarm_controller_node import schema
from cylarm_controller_node.laws import VARIANTS

from .episode import Scenario, run_episode
from .table import metrics_table


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=20.0, help='episode length in s')
    ap.add_argument('--variants', nargs='+', default=list(VARIANTS), choices=VARIANTS)
    args = ap.parse_args(argv)
    sc = Scenario(duration=args.duration)
    rows = {}
    t0 = time.perf_counter()
    for v in args.variants:
        rows[v] = run_episode(schema.controller_params(schema.defaults(v)), sc).metrics
    print(f'Paper scenario, nominal plant, {sc.duration:g} s at dt = {sc.dt * 1e3:g} ms, '
          f'in process ({time.perf_counter() - t0:.2f} s wall); f = sqrt(int |e|^2 dt) (Eq. 28), '
          f'steady state from t = {sc.settle_time:g} s')
    print(metrics_table(rows))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
