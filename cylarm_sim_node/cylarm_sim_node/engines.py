"""What advances the simulated arm by one control period: the native plant or MuJoCo. No ROS.

Both engines are a `Plant`: `initial(q0, qd0)` gives a state, `step(state, tau, dt)` returns the
next state and the effort applied (after saturation) without changing the one given, so the
simulator can keep the last faithful state; `measured(state)` is its q, qd as the encoders
report them (/joint_states); `updated(values, config)` is the plant for a new parameter set
(raising ValueError with the reason if the engine cannot take it). A state has at least q, qd
(3,), t and endstop_hits (3,), as plant.PlantState.
"""
from __future__ import annotations

from typing import Protocol

from . import plant
from .mjcf import mjcf_text

INSTALL_HINT = 'engine mujoco needs the mujoco package: pip install mujoco'


class Plant(Protocol):
    name: str

    def initial(self, q0, qd0): ...

    def step(self, state, tau_cmd, dt: float): ...

    def measured(self, state): ...

    def updated(self, values: dict, config: plant.PlantConfig) -> 'Plant': ...


class NativePlant:
    """The project's own model: plant.step (held-effort RK4 of Eq. 1-4, inelastic end stops)."""

    name = 'native'

    def __init__(self, config: plant.PlantConfig):
        self.config = config

    def initial(self, q0, qd0) -> plant.PlantState:
        return plant.PlantState.initial(q0, qd0)

    def step(self, state, tau_cmd, dt: float):
        return plant.step(state, tau_cmd, dt, self.config)

    def measured(self, state):
        return plant.measure(state, self.config)

    def updated(self, values: dict, config: plant.PlantConfig) -> 'NativePlant':
        return NativePlant(config)


def make(values: dict, config: plant.PlantConfig) -> Plant:
    """The engine `values['engine']` names, for the simulator parameter set `values`."""
    if values['engine'] == 'native':
        return NativePlant(config)
    try:  # mujoco is optional: only engine mujoco needs it
        from .mujoco_plant import MujocoPlant
    except ImportError:
        raise ValueError(INSTALL_HINT) from None
    return MujocoPlant.build(values, config)


def describe(p: Plant) -> str:
    """The engine in a few words, for the start-up log line."""
    if p.name == 'native':
        return f'native engine (RK4, {p.config.substeps} substep(s) per period)'
    model = f'model {p.path}' if p.path else 'model generated from the parameters'
    return (f'mujoco engine (RK4, {p.substeps} steps of {p.model.opt.timestep:g} s per period, '
            f'{model})')


def unused_model(engine: str, values: dict) -> str:
    """The warning for a model file given to the native engine ('' when there is none)."""
    if engine == 'native' and values['mujoco.model']:
        return (f"mujoco.model {values['mujoco.model']!r} is not used: the engine is native "
                '(-p engine:=mujoco simulates that model)')
    return ''


def mjcf_of(p: Plant, values: dict) -> str:
    """The MJCF of the arm the simulator runs: MuJoCo's model, or for the native engine the
    model engine mujoco would generate from the same parameters."""
    if p.name == 'mujoco':
        return p.mjcf
    return mjcf_text(values)
