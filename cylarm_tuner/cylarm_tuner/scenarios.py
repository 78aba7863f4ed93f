"""The named plant scenarios of tuning and evaluation: what each is (one source of truth, with
the table of msgs_docs/scenarios.md generated from SCENARIOS), how a list of names becomes the
plants of one batched episode, and the simulator parameters that run a plant through ROS.

Every plant starts at q = 0 and tracks the paper reference (``episode.Scenario``). Names (a
list, or a comma-separated string, for ``--scenarios``):

* ``nominal``: the Table 2 plant.
* ``corners``: the parameter-uncertainty box of Eq. 29-30 (+-4 %) at its 2 x 2 corners: all
  three masses scaled together by 0.96 or 1.04 and, independently, all three inertias by 0.96
  or 1.04 (4 plants: m-J-, m-J+, m+J-, m+J+). Scaling each of the six parameters separately
  would give 64 corners; but the dynamics depend on the masses only through a = m2 + 4 m3 and
  m3 and on the inertias only through J13 = J1 + J2 + J3, which are monotone in the common
  scales, so the 4 corners bound them.
* ``random:N``: N plants with each mass and inertia independently uniform within +-4 % of
  nominal, drawn from ``numpy.random.default_rng(seed)`` (rows of a (N, 6) draw: m1 m2 m3 J1 J2
  J3 scale factors), so a seed fixes them.
* ``disturbance``: the nominal plant with d(t) = A sin(omega t) added to every joint (Eq. 3),
  A = 0.2 N m on joint 1 and 0.5 N on joints 2 and 3, omega = 2 rad/s (DISTURBANCE_*). The paper
  states no amplitude; reaching needs K_r > |d| (Eq. 14), so this scenario rewards a large
  enough fuzzy gain.
* the scenarios where the controllers can differ (SCENARIOS, ``scenario_table``): ``noise``,
  ``delay``, ``friction``, ``uncertainty20``, ``payload``, ``disturbance3x``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cylarm_common.dynamics import NOMINAL, NOMINAL_MASSES, PlantParams
from cylarm_sim_node.plant import Disturbance, Friction, Noise, PlantConfig

UNCERTAINTY = 0.04  # Eq. 29-30: masses and inertias within +-4 % of nominal
DISTURBANCE_AMPLITUDE = (0.2, 0.5, 0.5)  # N m, N, N
DISTURBANCE_OMEGA = (2.0, 2.0, 2.0)  # rad/s
DISTURBANCE_PHASE = (0.0, 0.0, 0.0)  # rad

#: noise: a 4096-count encoder on the revolute joint (rad) and 10 um steps on the prismatic ones
#: (m); the velocity noise is what differencing those positions at the paper's 100 Hz gives,
#: sigma = step / (0.01 s sqrt(6)) (two independent errors uniform in +-step/2), rounded.
NOISE_Q_STEP = (2.0 * math.pi / 4096, 1e-5, 1e-5)
NOISE_QD_SIGMA = (0.06, 4e-4, 4e-4)   # rad/s, m/s, m/s
DELAY_PERIODS = 1
#: friction: Coulomb 1 % (joint 1) and 5 % (joints 2, 3) of the 10 N m / N effort limit;
#: viscous a time constant M_jj / viscous of a few seconds or more at Table 2.
FRICTION_COULOMB = (0.1, 0.5, 0.5)     # N m, N, N
FRICTION_VISCOUS = (0.05, 1.0, 1.0)    # N m s/rad, N s/m, N s/m
UNCERTAINTY_WIDE = 0.20
PAYLOAD_MASS = 0.16                    # kg on link 3: half its Table 2 mass
DISTURBANCE_SCALE = 3.0


def _text(v) -> str:
    return '(' + ', '.join(f'{x:g}' for x in v) + ')'


@dataclass(frozen=True)
class PlantCase:
    """One plant scenario: scale factors of the masses and inertias, a sine disturbance, joint
    friction, encoder noise (with its seed) and the actuator's delay in periods."""

    label: str
    m_scale: tuple = (1.0, 1.0, 1.0)
    J_scale: tuple = (1.0, 1.0, 1.0)
    sine_amplitude: tuple = (0.0, 0.0, 0.0)
    sine_omega: tuple = (0.0, 0.0, 0.0)
    sine_phase: tuple = (0.0, 0.0, 0.0)
    coulomb: tuple = (0.0, 0.0, 0.0)
    viscous: tuple = (0.0, 0.0, 0.0)
    q_step: tuple = (0.0, 0.0, 0.0)
    qd_sigma: tuple = (0.0, 0.0, 0.0)
    noise_seed: int = 0
    delay: int = 0


def _corners(share: float, tag: str) -> list[PlantCase]:
    lo, hi = 1.0 - share, 1.0 + share
    return [PlantCase(f"m{'-' if ms < 1 else '+'}{tag} J{'-' if js < 1 else '+'}{tag}",
                      m_scale=(ms,) * 3, J_scale=(js,) * 3) for ms in (lo, hi) for js in (lo, hi)]


def _disturbed(label: str, scale: float) -> list[PlantCase]:
    amplitude = tuple(round(scale * a, 12) for a in DISTURBANCE_AMPLITUDE)  # 0.6, not 0.600..01
    return [PlantCase(label, sine_amplitude=amplitude,
                      sine_omega=DISTURBANCE_OMEGA, sine_phase=DISTURBANCE_PHASE)]


#: name -> (what it is, its plants for a seed); the docs' table and the parser read this.
SCENARIOS = {
    'nominal': ('the Table 2 plant', lambda seed: [PlantCase('nominal')]),
    'corners': (f'the +-{100 * UNCERTAINTY:g} % box of Eq. 29-30 at its 4 corners: all masses '
                'x 0.96 or 1.04, all inertias x 0.96 or 1.04', lambda seed: _corners(
                    UNCERTAINTY, f'{100 * UNCERTAINTY:g}%')),
    'disturbance': (f'nominal plant, d_j(t) = A_j sin(omega t) on every joint (Eq. 3), A = '
                    f'{_text(DISTURBANCE_AMPLITUDE)} N m, N, N, omega = '
                    f'{DISTURBANCE_OMEGA[0]:g} rad/s',
                    lambda seed: _disturbed('disturbance', 1.0)),
    'noise': ('nominal plant, the controller sees q rounded to its encoder step '
              f'({NOISE_Q_STEP[0]:.4g} rad = 2 pi/4096, {NOISE_Q_STEP[1]:g} m, '
              f'{NOISE_Q_STEP[2]:g} m), and qd plus Gaussian noise of sigma '
              f'{_text(NOISE_QD_SIGMA)} '
              'rad/s, m/s, m/s, seeded by the tuning seed', lambda seed: [PlantCase(
                  'noise', q_step=NOISE_Q_STEP, qd_sigma=NOISE_QD_SIGMA, noise_seed=int(seed))]),
    'delay': (f'nominal plant, the actuators apply each effort {DELAY_PERIODS} control period '
              'late (zero in the first period)',
              lambda seed: [PlantCase('delay', delay=DELAY_PERIODS)]),
    'friction': (f'nominal plant with unmodelled joint friction -viscous qd - coulomb sgn(qd): '
                 f'coulomb {_text(FRICTION_COULOMB)} N m, N, N, viscous '
                 f'{_text(FRICTION_VISCOUS)} N m s/rad, '
                 'N s/m, N s/m', lambda seed: [PlantCase(
                     'friction', coulomb=FRICTION_COULOMB, viscous=FRICTION_VISCOUS)]),
    'uncertainty20': (f'the +-{100 * UNCERTAINTY_WIDE:g} % box at its 4 corners: all masses x '
                      '0.8 or 1.2, all inertias x 0.8 or 1.2', lambda seed: _corners(
                          UNCERTAINTY_WIDE, f'{100 * UNCERTAINTY_WIDE:g}%')),
    'payload': (f'a {PAYLOAD_MASS:g} kg payload on link 3 (m3 {NOMINAL_MASSES[2]:g} -> '
                f'{NOMINAL_MASSES[2] + PAYLOAD_MASS:g} kg, a point mass: J unchanged)',
                lambda seed: [PlantCase('payload', m_scale=(
                    1.0, 1.0, 1.0 + PAYLOAD_MASS / NOMINAL_MASSES[2]))]),
    'disturbance3x': (f'the disturbance scenario at {DISTURBANCE_SCALE:g}x its amplitude: A = '
                      f'{_text(DISTURBANCE_SCALE * a for a in DISTURBANCE_AMPLITUDE)} N m, N, N',
                      lambda seed: _disturbed('disturbance3x', DISTURBANCE_SCALE)),
}
RANDOM = 'random'  # random:N, the one name with an argument
RANDOM_TEXT = (f'N plants, each mass and inertia uniform within +-{100 * UNCERTAINTY:g} %, '
               'from numpy.random.default_rng(seed)')


def parse_scenarios(scenarios) -> list[str]:
    """'nominal,corners' or ['nominal', 'random:8'] -> a validated list of specs; ValueError
    with one line naming the first bad one."""
    if isinstance(scenarios, str):
        scenarios = [s for s in scenarios.split(',')]
    specs = [s.strip() for s in scenarios if s.strip()]
    if not specs:
        raise ValueError('no scenario given')
    for s in specs:
        kind, _, arg = s.partition(':')
        if kind in SCENARIOS and not arg:
            continue
        if kind == RANDOM:
            try:
                n = int(arg)
            except ValueError:
                n = 0
            if n >= 1:
                continue
            raise ValueError(f'scenario {s!r}: expected random:N with N >= 1')
        raise ValueError(f"unknown scenario {s!r}; expected one of {', '.join(SCENARIOS)} or "
                         f'random:N')
    return specs


def plant_cases(scenarios, seed=0) -> list[PlantCase]:
    """The plant scenarios of the specs, in order (module docstring)."""
    cases = []
    rng = np.random.default_rng(seed)
    for s in parse_scenarios(scenarios):
        kind, _, arg = s.partition(':')
        if kind == RANDOM:
            draws = rng.uniform(1.0 - UNCERTAINTY, 1.0 + UNCERTAINTY, size=(int(arg), 6))
            for k, d in enumerate(draws):
                cases.append(PlantCase(f'random {k + 1}', m_scale=tuple(d[:3]),
                                       J_scale=tuple(d[3:])))
        else:
            cases += SCENARIOS[kind][1](seed)
    return cases


def batched_plant(cases) -> PlantConfig:
    """ONE PlantConfig whose fields have shape (1, S, 3), scenario s = cases[s]."""
    def field(name):
        return np.array([getattr(c, name) for c in cases], dtype=float)[None]
    params = PlantParams(m=NOMINAL.m * field('m_scale'), J=NOMINAL.J * field('J_scale'),
                         g=NOMINAL.g)
    dist = Disturbance(sine_amplitude=field('sine_amplitude'), sine_omega=field('sine_omega'),
                       sine_phase=field('sine_phase'))
    return PlantConfig(params=params, disturbance=dist,
                       friction=Friction(field('coulomb'), field('viscous')),
                       noise=Noise(field('q_step'), field('qd_sigma'), field('noise_seed')),
                       delay=field('delay'))


def sim_parameters(case: PlantCase) -> dict:
    """The simulator node's parameters (sim_schema) that run `case` through ROS."""
    return {'plant.m_scale': list(case.m_scale), 'plant.J_scale': list(case.J_scale),
            'disturbance.sine_amplitude': list(case.sine_amplitude),
            'disturbance.sine_omega': list(case.sine_omega),
            'disturbance.sine_phase': list(case.sine_phase),
            'friction.coulomb': list(case.coulomb), 'friction.viscous': list(case.viscous),
            'noise.q_step': list(case.q_step), 'noise.qd_sigma': list(case.qd_sigma),
            'noise.seed': int(case.noise_seed), 'actuator.delay_periods': int(case.delay)}


def scenario_table() -> str:
    """The markdown table of the scenario names (msgs_docs/scenarios.md)."""
    rows = ['| name | plants | what |', '|---|---|---|']
    for name, (text, cases) in SCENARIOS.items():
        rows.append(f'| `{name}` | {len(cases(0))} | {text} |')
    rows.append(f'| `{RANDOM}:N` | N | {RANDOM_TEXT} |')
    return '\n'.join(rows) + '\n'
