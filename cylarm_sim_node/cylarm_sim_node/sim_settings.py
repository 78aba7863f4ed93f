"""The simulator's parameter set as the node runs on it: typed, with its engine built.

`settings` turns a dict of validated parameter values (sim_schema.PARAMS) into a SimSettings,
building the engine that advances the arm (engines.make) or updating the one in force.
"""
from __future__ import annotations

from dataclasses import dataclass

from . import engines, faithful, plant
from .sim_schema import config_from_values, step_of


@dataclass(frozen=True)
class SimSettings:
    """A validated parameter set, typed, as the node runs on it (built by `settings`)."""

    joints: tuple[str, ...]
    mode: str
    engine: str
    step: float                  # simulated time of one step [s] (step_of)
    duration: float              # [s]; 0 runs forever
    command_timeout: float       # [s]
    republish_period: float      # lockstep_republish_period [s]
    sync_window: float           # lockstep_sync_window [s]
    wait_for_subscribers: int
    diagnostic_period: float     # [s]
    initial_q: tuple[float, ...]
    initial_qd: tuple[float, ...]
    config: plant.PlantConfig
    faithful: faithful.FaithfulRange  # the range this config's RK4 step follows faithfully
    plant: engines.Plant              # what advances the arm (native or MuJoCo)

    @property
    def lockstep(self) -> bool:
        return self.mode == 'lockstep'


def settings(v: dict, previous: SimSettings | None = None) -> SimSettings:
    """The SimSettings of a dict of this node's (validated) parameter values; with `previous`
    (the set in force) its plant is updated rather than built anew. Raises ValueError when the
    engine cannot run this set (mujoco missing, a bad model, a change the model cannot take)."""
    cfg = config_from_values(v)
    step = step_of(v)
    plant_ = (engines.make(v, cfg) if previous is None
              else previous.plant.updated(v, cfg))
    return SimSettings(
        joints=tuple(v['joints']), mode=v['mode'], engine=v['engine'], step=step,
        duration=float(v['duration']),
        command_timeout=float(v['command_timeout']),
        republish_period=float(v['lockstep_republish_period']),
        sync_window=float(v['lockstep_sync_window']),
        wait_for_subscribers=int(v['wait_for_subscribers']),
        diagnostic_period=float(v['diagnostic_period']),
        initial_q=tuple(v['initial.q']), initial_qd=tuple(v['initial.qd']), config=cfg,
        faithful=faithful.FaithfulRange(cfg.params, step / cfg.substeps), plant=plant_)
