"""Compile (or load) every kernel once, so that nodes and tunes start on a warm cache.

    python -m cylarm_tuner.warmup

`./cylarm setup` runs it after installing the packages. The calls use the argument types the
nodes and the tuner use (float64 arrays, batch 1 and batched), because Numba caches one
machine-code version per type signature.
"""
from __future__ import annotations

import sys
import time

import numpy as np


def warm() -> float:
    """Run each public compiled entry point once on tiny inputs; returns the seconds it took."""
    t0 = time.perf_counter()
    from cylarm_controller_node import fuzzy, laws, reference, schema
    from cylarm_common import dynamics
    from cylarm_sim_node import plant

    from .episode import Scenario, run_costs, run_episode

    q, qd = np.zeros(3), np.zeros(3)
    for variant in laws.VARIANTS:
        p = schema.controller_params(schema.defaults(variant))
        laws.update(p, laws.ControllerState.initial(), 0.0, q, qd, q, qd, qd)
    laws.update(p, laws.ControllerState.initial((2,)), 0.0, q, qd, q, qd, qd)
    laws.Controller(p).step(0.0, q, qd, q, qd, qd)
    reference.paper().at(0.0)
    prep = schema.controller_params(schema.defaults('t2fsmc')).fuzzy
    fuzzy.it2_gain_detail(prep, q, qd)
    fuzzy.t1_gain(prep, q, qd)
    fuzzy.km_type_reduction(np.zeros(2), np.ones(2), np.ones(2), np.ones(2))
    laws.switch(q, 'sat', 1.0)
    laws.equivalent_control(p, q, qd, q, qd, qd)
    dynamics.forward_dynamics(q, qd, q)
    plant.step(plant.PlantState.initial(), q, 0.01, plant.PlantConfig())
    plant.step(plant.PlantState.initial(batch=(2,)), q, 0.01, plant.PlantConfig())
    sc = Scenario(duration=0.02)
    run_episode(p, sc)
    run_costs(p, sc)
    return time.perf_counter() - t0


def main(argv=None):
    seconds = warm()
    print(f'[cylarm] compiled kernels ready ({seconds:.1f} s)', file=sys.stderr)


if __name__ == '__main__':
    main()
