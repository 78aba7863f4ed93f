"""The kernels' entry points, each called once on tiny inputs: what loads (or compiles) every
kernel the nodes, tunes, campaigns and reports run. `python -m cylarm_tuner.warmup` (its
docstring lists what each step covers) runs them at install time; a tool about to compute
under exits.NotedStop.raising() loads its own first (`load`).
"""
from __future__ import annotations

import time

import numpy as np


def _law():
    from cylarm_controller_node import laws, reference, schema
    q = np.zeros(3)
    for variant in laws.VARIANTS:
        p = schema.controller_params(schema.defaults(variant))
        ctrl = laws.Controller(p, reference=reference.paper())   # law_one, law_one_sine
        ctrl.step(0.0, q, q, q, q, q)
        ctrl.step_reference(0.0, 0.0, q, q)
        laws.update(p, laws.ControllerState.initial((2,)), 0.0, q, q, q, q, q)   # law, batch 2


def _reference():
    from cylarm_controller_node import reference
    reference.paper().at(0.0)


def _plant():
    from cylarm_sim_node import plant
    plant.step(plant.PlantState.initial(), np.zeros(3), 0.01, plant.PlantConfig())
    # the actuator's delay line and the encoders (plant_kernels.delayed, measure)
    cfg = plant.PlantConfig(noise=plant.Noise(qd_sigma=np.ones(3)), delay=1)
    plant.measure(plant.step(plant.PlantState.initial(), np.zeros(3), 0.01, cfg)[0], cfg)


def _episode():
    from cylarm_controller_node import schema
    from .episode import Scenario, run_costs, run_episode
    p = schema.controller_params(schema.defaults('t2fsmc'))
    sc = Scenario(duration=0.02)
    run_episode(p, sc)
    run_costs(p, sc)


STEPS = {'law': _law, 'reference': _reference, 'plant': _plant, 'episode': _episode}
#: --jobs 2: each inner tuple runs in a process of its own, the phases one after the other.
PHASES = ((('law',), ('plant', 'reference')), (('episode',),))


def load(steps=tuple(STEPS)) -> None:
    """Load the kernels of `steps` now (compiling what the cache lacks, with the first-use line):
    for a tool about to enter exits.NotedStop.raising(). Numba takes each loaded or compiled
    module's machine code from LLVM through a ctypes callback, and a signal that arrives while
    LLVM works is handled in that callback: the KeyboardInterrupt raised there is printed
    ('Exception ignored on calling ctypes callback function') and lost, and the run goes on to
    its end. Loaded before, a stop noted meanwhile raises as raising() is entered."""
    for name in steps:
        STEPS[name]()


def warm(steps=tuple(STEPS)) -> dict:
    """Run each step's entry points once on tiny inputs; {step: seconds} (load or compile)."""
    from cylarm_common import jit
    jit.NOTICE.ahead = True
    times = {}
    for name in steps:
        t0 = time.perf_counter()
        STEPS[name]()
        times[name] = time.perf_counter() - t0
    return times
