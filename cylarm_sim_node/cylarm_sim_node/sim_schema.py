"""The one source of truth for the simulator's parameters (like the controller's schema.py).

Each entry gives the ROS name, type, default, bounds, description and whether it may change
while the node runs; `CONSTRAINTS` are the rules between them. The node declares and guards
them through ros_params.SchemaParameters, msgs_docs/ gets its table from `markdown_table`.
The typed set the node runs on, with its engine, is sim_settings.py's (it imports the engines,
which import this module for the parameters).
"""
from __future__ import annotations

import math
import numpy as np

from cylarm_common import paramspec
from . import faithful, plant
from cylarm_common.dynamics import NOMINAL_INERTIAS, NOMINAL_MASSES, PlantParams
from cylarm_common.interface import DEFAULT_JOINTS, STATE_TOPIC
from cylarm_common.paramspec import Constraint, Param

NODE_NAME = 'cylarm_sim'
MODES = ('lockstep', 'realtime')
ENGINES = ('native', 'mujoco')

#: |end stop| at or beyond this means "no stop" (ROS parameters cannot hold inf).
NO_STOP = 1e9


def carriage_joint(joint2: str) -> str:
    """The passive joint the robot models add to carry link 3 at twice joint 2's travel
    (robot_description.py, mjcf.py); no joint of `joints` may have its name."""
    return f'{joint2}_carriage'


def _p(name, default, description, lower=None, upper=None, **kw) -> Param:
    """A simulator parameter; its type comes from the default, joint arrays hold 3 values."""
    length = 3 if isinstance(default, list) else None
    return Param(name, None, default, description, lower=lower, upper=upper, length=length, **kw)


_J = 'per joint; '
PARAMS: tuple[Param, ...] = (
    _p('joints', list(DEFAULT_JOINTS),
       'Joint names in /joint_states and the order of command data: theta1 (revolute), '
       'l_c2, l_c3 (prismatic).', read_only=True),
    _p('mode', 'lockstep',
       'lockstep: one step per command, as fast as messages go; realtime: wall-clock steps '
       'at publish_rate holding the last good command.', read_only=True, choices=MODES),
    _p('engine', 'native',
       'native: the project\'s own model of Eq. 1-4 (RK4); mujoco: the same arm in MuJoCo '
       '(RK4 at step / max(substeps, step / 1 ms); needs `pip install mujoco`).',
       read_only=True, choices=ENGINES),
    _p('mujoco.model', '',
       'engine mujoco: an MJCF file to simulate instead of the model generated from these '
       'parameters; its joints named as `joints`, at most one actuator each. Empty: the '
       'generated model (rebuilt on a live plant or limit change).', read_only=True),
    _p('dt', 0.01, 'Control period of lock-step mode [s].', 1e-6, 1.0,
       strict_lower=True, read_only=True),
    _p('publish_rate', 100.0, 'Step and publish rate of realtime mode [Hz]; the step is '
       '1/publish_rate.', 0.1, 10000.0, read_only=True),
    _p('substeps', plant.DEFAULT_SUBSTEPS, 'RK4 substeps per control period.', 1, 1000),
    _p('duration', 0.0, 'Episode length [s]; 0 runs forever. At t >= duration stepping '
       'stops until ~/reset.', 0.0, 1e7),
    _p('command_timeout', 0.1, 'Realtime mode: without a valid command for this long the '
       'effort is zero [s].', 1e-3, 3600.0),
    _p('lockstep_republish_period', 0.2, 'Lock-step mode: period of re-publishing the '
       'current state while waiting for the first command [s].', 1e-3, 60.0,
       read_only=True),
    _p('lockstep_sync_window', 0.05, 'Lock-step mode: after the first command (start, '
       '~/reset) commands are ignored for this long, then the state is published again; '
       '0 steps on the first command [s].', 0.0, 10.0, read_only=True),
    _p('wait_for_subscribers', 0, 'Do not start the episode before '
       f'{STATE_TOPIC} has at least this many subscribers (e.g. the controller and a '
       'recorder), so none misses its first states; until then, and for '
       'lockstep_sync_window more in real-time mode, state 0 is re-sent (in real-time mode '
       'every period).', 0, 100, read_only=True),
    _p('diagnostic_period', 1.0, 'Period of /diagnostics [s] (wall clock).', 0.01, 3600.0,
       read_only=True),
    _p('plant.m', list(NOMINAL_MASSES), _J + 'link masses m1, m2, m3 [kg] (Table 2).',
       1e-6, 1e3, strict_lower=True),
    _p('plant.J', list(NOMINAL_INERTIAS), _J + 'link inertias J1, J2, J3 [kg m^2] '
       '(Table 2).', 1e-9, 1e3, strict_lower=True),
    _p('plant.m_scale', [1.0] * 3, _J + 'true/nominal mass ratio of the simulated plant '
       '(uncertainty, Eq. 29-30; the controller keeps the nominal model).', 0.5, 1.5),
    _p('plant.J_scale', [1.0] * 3, _J + 'true/nominal inertia ratio (Eq. 29-30).', 0.5, 1.5),
    _p('disturbance.sine_amplitude', [0.0] * 3, _J + 'd(t) sine amplitude [N m or N] '
       '(Eq. 3).', -1e4, 1e4),
    _p('disturbance.sine_omega', [0.0] * 3, _J + 'd(t) sine angular frequency [rad/s].',
       0.0, 1e5),
    _p('disturbance.sine_phase', [0.0] * 3, _J + 'd(t) sine phase [rad].', -1e3, 1e3),
    _p('disturbance.step_magnitude', [0.0] * 3, _J + 'd(t) step magnitude [N m or N].',
       -1e4, 1e4),
    _p('disturbance.step_time', [0.0] * 3, _J + 'd(t) step onset [s].', 0.0, 1e7),
    _p('friction.coulomb', [0.0] * 3, _J + 'Coulomb friction -coulomb sgn(qd) [N m or N], '
       'with stiction: a joint at rest stays there while the other forces on it are within '
       '+-coulomb (engine native).', 0.0, 100.0),
    _p('friction.viscous', [0.0] * 3, _J + 'viscous friction -viscous qd [N m s/rad or N s/m] '
       '(engine native).', 0.0, 100.0),
    _p('noise.q_step', [0.0] * 3, _J + '/joint_states position as an encoder reports it: '
       'rounded to a multiple of this step [rad or m]; 0 exact (engine native).', 0.0, 0.1),
    _p('noise.qd_sigma', [0.0] * 3, _J + '/joint_states velocity plus Gaussian noise of this '
       'standard deviation [rad/s or m/s]; 0 exact (engine native).', 0.0, 10.0),
    _p('noise.seed', 0, 'Seed of the velocity noise: the sample of step k and joint j depends '
       'on (seed, k, j) only, so ~/reset replays it (engine native).', 0, 2**31 - 1),
    _p('actuator.delay_periods', 0, 'The effort of a command is applied this many steps '
       'after the step it answers, zero before (engine native).', 0, plant.MAX_DELAY_STEPS),
    _p('limits.effort', list(plant.DEFAULT_EFFORT_LIMIT), _J + 'actuator saturation '
       '|tau| <= limit [N m or N].', 0.0, 1e6),
    _p('limits.q_min', [-NO_STOP if math.isinf(v) else v for v in plant.DEFAULT_Q_MIN],
       _J + f'lower end stop [rad or m]; <= -{NO_STOP:g} means none.', -NO_STOP, NO_STOP),
    _p('limits.q_max', [NO_STOP if math.isinf(v) else v for v in plant.DEFAULT_Q_MAX],
       _J + f'upper end stop [rad or m]; >= {NO_STOP:g} means none.', -NO_STOP, NO_STOP),
    _p('initial.q', [0.0] * 3, _J + 'initial position at start and ~/reset [rad or m].',
       -1e6, 1e6),
    _p('initial.qd', [0.0] * 3, _J + 'initial velocity at start and ~/reset [rad/s or m/s].',
       -1e6, 1e6),
)
BY_NAME = {p.name: p for p in PARAMS}


def step_of(v: dict) -> float:
    """The simulated time of one step [s]: dt in lock-step, 1/publish_rate in real time."""
    return float(v['dt']) if v['mode'] == 'lockstep' else 1.0 / float(v['publish_rate'])


def _initial_is_faithful(v: dict) -> bool:
    params = PlantParams(m=v['plant.m'], J=v['plant.J']).scaled(v['plant.m_scale'],
                                                               v['plant.J_scale'])
    h = step_of(v) / int(v['substeps'])
    return faithful.why_unfaithful(v['initial.q'], v['initial.qd'], h, params) is None


def _viscous_is_faithful(v: dict) -> bool:
    # viscous / M_jj is a decay rate of qd; M11 is smallest at q2 = 0 (J13)
    params = PlantParams(m=v['plant.m'], J=v['plant.J']).scaled(v['plant.m_scale'],
                                                               v['plant.J_scale'])
    m_min = np.array([params.J13, params.a, params.m[2]])
    h = step_of(v) / int(v['substeps'])
    return bool(np.all(np.asarray(v['friction.viscous']) * h / m_min <= faithful.MAX_RATE_STEP))


#: what only the native engine runs (plant.step, plant.measure)
NATIVE_ONLY = ('friction.coulomb', 'friction.viscous', 'noise.q_step', 'noise.qd_sigma',
               'actuator.delay_periods')


def _native_or_exact(v: dict) -> bool:
    return v['engine'] == 'native' or not any(np.any(np.asarray(v[n])) for n in NATIVE_ONLY)


def _no_internal_name(v: dict) -> bool:
    return carriage_joint(v['joints'][1]) not in v['joints']


CONSTRAINTS: tuple[Constraint, ...] = (
    Constraint(('joints',), 'no joint is named `<joints[1]>_carriage`, the passive joint the '
               'robot models (URDF, MJCF) add to carry link 3', _no_internal_name),
    Constraint(('limits.q_min', 'limits.q_max'), 'limits.q_min < limits.q_max per joint',
               lambda v: np.all(np.asarray(v['limits.q_min']) < np.asarray(v['limits.q_max']))),
    Constraint(('initial.q', 'initial.qd', 'substeps', 'dt', 'publish_rate', 'mode', 'plant.m',
                'plant.J', 'plant.m_scale', 'plant.J_scale'),
               'the initial state lies in the range RK4 follows faithfully: lambda h <= '
               f'{faithful.MAX_RATE_STEP:g} with lambda = max(|qd1|, '
               '2 a |q2 qd2| / (J13 + a q2^2)) and h = step / substeps (msgs_docs/README.md, '
               '"Faithful range")',
               _initial_is_faithful),
    Constraint(('friction.viscous', 'substeps', 'dt', 'publish_rate', 'mode', 'plant.m',
                'plant.J', 'plant.m_scale', 'plant.J_scale'),
               f'viscous friction within the range RK4 follows faithfully: viscous_j h / M_jj <= '
               f'{faithful.MAX_RATE_STEP:g} per joint, M = (J13, m2 + 4 m3, m3) at q2 = 0',
               _viscous_is_faithful),
    Constraint(('engine',) + NATIVE_ONLY, 'friction, encoder noise and actuator delay need '
               'engine native (all zero on mujoco)', _native_or_exact),
)


def config_from_values(v: dict) -> plant.PlantConfig:
    """The plant.PlantConfig of a dict of this node's parameter values."""
    q_min = np.array(v['limits.q_min'], dtype=float)
    q_max = np.array(v['limits.q_max'], dtype=float)
    cfg = plant.PlantConfig(
        params=PlantParams(m=v['plant.m'], J=v['plant.J']),
        disturbance=plant.Disturbance(
            sine_amplitude=v['disturbance.sine_amplitude'],
            sine_omega=v['disturbance.sine_omega'],
            sine_phase=v['disturbance.sine_phase'],
            step_magnitude=v['disturbance.step_magnitude'],
            step_time=v['disturbance.step_time']),
        effort_limit=v['limits.effort'],
        q_min=np.where(q_min <= -NO_STOP, -np.inf, q_min),
        q_max=np.where(q_max >= NO_STOP, np.inf, q_max),
        substeps=int(v['substeps']),
        friction=plant.Friction(v['friction.coulomb'], v['friction.viscous']),
        noise=plant.Noise(v['noise.q_step'], v['noise.qd_sigma'], v['noise.seed']),
        delay=v['actuator.delay_periods'])
    return cfg.with_uncertainty(v['plant.m_scale'], v['plant.J_scale'])


def markdown_table() -> str:
    """The simulator's parameter table of msgs_docs/, generated from PARAMS."""
    return paramspec.markdown_table(PARAMS, [f"{', '.join(f'`{n}`' for n in c.names)}: {c.rule}"
                                             for c in CONSTRAINTS])
