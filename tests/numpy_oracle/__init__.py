"""REFERENCE ORACLE for the tests only: the NumPy core (fuzzy gain, laws, plant step, episode)
as the package ran it before its compiled kernels. `controller_params(values)` mirrors
schema.controller_params with the oracle's classes."""
import numpy as np

from cylarm_controller_node import schema
from cylarm_common.dynamics import PlantParams

from . import fuzzy, laws


def controller_params(values) -> laws.ControllerParams:
    a = lambda n: np.asarray(values[n], dtype=float)  # noqa: E731
    return laws.ControllerParams(
        variant=values['variant'], kp=a('gains.kp'), ki=a('gains.ki'), kd=a('gains.kd'),
        kr=a('smc.kr'), switching=values['switching.function'], phi=a('switching.phi'),
        effort_limit=a('limits.effort'), fuzzy=fuzzy.prepare(schema.fuzzy_params(values)),
        model=PlantParams(m=a('model.m'), J=a('model.J')))
