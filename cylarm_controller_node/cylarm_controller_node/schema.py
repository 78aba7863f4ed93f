"""The one source of truth for the controller's parameters.

Each entry gives the ROS name, type, default, bounds, unit, description, whether it may change
while the node runs, and whether the tuner may tune it (with its search range). The controller
node builds its ParameterDescriptors from this table, the tuner its search space, msgs_docs/ its
parameter table, and tests keep them equal. Constraints between parameters are listed too.

Values travel as a plain dict {name: value}. Numeric values may carry leading batch axes (the
tuner passes a whole population at once); `controller_params` turns such a dict into the
batched `laws.ControllerParams`.
"""
from __future__ import annotations

from dataclasses import replace
from importlib import resources

import numpy as np
import yaml

from cylarm_common import paramspec
from cylarm_common.paramspec import Constraint, Param
from cylarm_common.dynamics import NOMINAL_INERTIAS, NOMINAL_MASSES, PlantParams

from . import fuzzy, laws, reference
from .laws import SWITCHING, VARIANTS, ControllerParams

NODE_NAME = 'cylarm_controller'
DEFAULT_JOINTS = ('joint1', 'joint2', 'joint3')
FUZZY_VARIANTS = tuple(v for v in VARIANTS if v != 'smc')


def _d3(name, default, description, unit, lower, upper, **kw) -> Param:
    return Param(name, 'double_array', list(default), description, unit, lower, upper, 3, **kw)


PARAMS: tuple[Param, ...] = (
    Param('variant', 'string', 't2fsmc',
          'Control law: smc (constant K_r), t1fsmc (type-1 fuzzy K_r), t2fsmc (interval type-2 '
          'fuzzy K_r, Eq. 15-19), ot2fsmc (the t2fsmc law; its shipped parameter file holds the '
          'WOA-tuned set). Changing it live switches the law, not the other parameters.',
          choices=VARIANTS),
    Param('joints', 'string_array', list(DEFAULT_JOINTS),
          'Names of the revolute joint theta1 and the prismatic joints l_c2, l_c3, in this '
          'order; looked up by name in /joint_states.', read_only=True, length=3),
    # Sliding surface (Eq. 5): the paper's WOA-optimised gains are the defaults.
    _d3('gains.kp', (7.41, 8.25, 6.66),
        'Proportional gain Kp of the PID sliding surface S (Eq. 5).', '1', 0.0, 1000.0,
        strict_lower=True, tunable=True, search=(0.5, 30.0)),
    _d3('gains.ki', (43.69, 41.12, 48.69), 'Integral gain Ki of the sliding surface S (Eq. 5).',
        '1/s', 0.0, 10000.0, strict_lower=True, tunable=True, search=(1.0, 100.0)),
    _d3('gains.kd', (0.2, 0.5, 0.3), 'Derivative gain Kd of the sliding surface S (Eq. 5); it '
        'divides the equivalent control, so it must be positive.',
        's', 0.0, 100.0, strict_lower=True, tunable=True, search=(0.05, 2.0)),
    # Reaching law (Eq. 14).
    _d3('smc.kr', (1.5, 1.5, 1.5), 'Constant reaching gain K_r of the smc variant (Eq. 14); '
        'reaching needs K_r > sup |d| per joint.', 'N m, N, N', 0.0, 100.0, tunable=True,
        search=(0.05, 5.0), variants=('smc',)),
    Param('switching.function', 'string', 'sign',
          'Switching function sw(S): sign (the paper, Eq. 14), or the boundary layers sat(S/phi) '
          'and tanh(S/phi).', choices=SWITCHING),
    _d3('switching.phi', (0.05, 0.05, 0.05), 'Boundary-layer width phi of sat and tanh, in units '
        'of S.', 'rad, m, m', 0.0, 100.0, strict_lower=True),
    _d3('limits.effort', (10.0, 10.0, 10.0), 'Effort limit: every command is clipped to '
        '+-limit.', 'N m, N, N', 0.0, 1000.0, strict_lower=True),
    # Interval type-2 fuzzy reaching gain (Sec. 3.2).
    _d3('fuzzy.e_scale', (0.2, 0.2, 0.2), 'Input scaling E: the fuzzy input is clip(e/E, -1, 1).',
        'rad, m, m', 0.0, 100.0, strict_lower=True),
    _d3('fuzzy.de_scale', (1.0, 1.0, 1.0), 'Input scaling DE: the fuzzy input is '
        'clip(e_dot/DE, -1, 1).', 'rad/s, m/s, m/s', 0.0, 1000.0, strict_lower=True),
    _d3('fuzzy.kr_scale', (2.0, 2.0, 2.0), 'Output scaling: K_r = kr_scale * (y_l + y_r)/2 '
        '(Eq. 19), with y_l, y_r on the normalised output sets: with them it places the output '
        'sets in effort units.', 'N m, N, N', 0.0, 100.0, strict_lower=True, tunable=True,
        search=(0.1, 5.0)),
    Param('fuzzy.e_sets.c', 'double', 0.5, 'Centre c of the N and P sets of e (centres '
          '-1, -c, 0, c, 1).', '1', 0.05, 0.95, tunable=True),
    Param('fuzzy.e_sets.sigma_lower', 'double', 0.2, 'Standard deviation of the lower '
          'membership functions of e (Gaussian with uncertain deviation).', '1', 0.02, 2.0,
          tunable=True, search=(0.05, 0.6)),
    Param('fuzzy.e_sets.sigma_upper', 'double', 0.35, 'Standard deviation of the upper '
          'membership functions of e.', '1', 0.02, 2.0, tunable=True, search=(0.05, 0.6)),
    Param('fuzzy.de_sets.c', 'double', 0.5, 'Centre c of the N and P sets of e_dot.', '1',
          0.05, 0.95, tunable=True),
    Param('fuzzy.de_sets.sigma_lower', 'double', 0.2, 'Standard deviation of the lower '
          'membership functions of e_dot.', '1', 0.02, 2.0, tunable=True, search=(0.05, 0.6)),
    Param('fuzzy.de_sets.sigma_upper', 'double', 0.35, 'Standard deviation of the upper '
          'membership functions of e_dot.', '1', 0.02, 2.0, tunable=True, search=(0.05, 0.6)),
    Param('fuzzy.kr_sets.lower', 'double_array', [0.0, 0.2, 0.45, 0.7, 0.9],
          'Left endpoints of the interval centroids of the output sets VS, S, M, B, VB.', '1',
          0.0, 1.0, 5, tunable=True),
    Param('fuzzy.kr_sets.upper', 'double_array', [0.1, 0.3, 0.55, 0.8, 1.0],
          'Right endpoints of the interval centroids of VS, S, M, B, VB.', '1', 0.0, 1.0, 5,
          tunable=True),
    # Nominal model inverted by the equivalent control; the simulator's uncertainty is not here.
    _d3('model.m', NOMINAL_MASSES, 'Link masses m1, m2, m3 of the nominal model (Table 2).',
        'kg', 0.0, 100.0, strict_lower=True),
    _d3('model.J', NOMINAL_INERTIAS, 'Link inertias J1, J2, J3 of the nominal model (Table 2).',
        'kg m^2', 0.0, 100.0, strict_lower=True),
    # Built-in reference generator (overridden by messages on ~/reference).
    Param('reference.kind', 'string', 'paper', 'Built-in reference: paper (the scenario of '
          'docs/design.md §2), sine (offset + amplitude sin(omega t + phase)) or step '
          '(initial, then final from step_time on).', choices=reference.KINDS),
    _d3('reference.offset', (0.0, 0.0, 0.0), 'Sine reference: offset.', 'rad, m, m', -1e3, 1e3),
    _d3('reference.amplitude', (0.0, 0.0, 0.0), 'Sine reference: amplitude.', 'rad, m, m',
        -1e3, 1e3),
    _d3('reference.omega', (0.0, 0.0, 0.0), 'Sine reference: angular frequency.', 'rad/s',
        0.0, 1e3),
    _d3('reference.phase', (0.0, 0.0, 0.0), 'Sine reference: phase.', 'rad', -1e3, 1e3),
    _d3('reference.initial', (0.0, 0.0, 0.0), 'Step reference: value before step_time.',
        'rad, m, m', -1e3, 1e3),
    _d3('reference.final', (0.0, 0.0, 0.0), 'Step reference: value from step_time on.',
        'rad, m, m', -1e3, 1e3),
    _d3('reference.step_time', (0.0, 0.0, 0.0), 'Step reference: switching time, from the '
        'first joint state.', 's', 0.0, 1e6),
    Param('state_timeout', 'double', 0.5, 'No joint state for this long: stop commanding and '
          'warn; the integrators restart when states resume.', 's', 0.0, 3600.0,
          strict_lower=True),
)

# The fuzzy sets and scales belong to the fuzzy laws only.
PARAMS = tuple(replace(p, variants=FUZZY_VARIANTS) if p.name.startswith('fuzzy.') else p
               for p in PARAMS)
BY_NAME = {p.name: p for p in PARAMS}


def _sorted(x) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    return np.all(np.diff(x, axis=-1) >= 0.0, axis=-1)


#: Largest Kp/Kd and Ki/Kd: the equivalent control divides by Kd (Eq. 8), and the ratios must
#: stay finite with margin (1e6 already saturates any effort limit for errors of 1e-5).
MAX_GAIN_RATIO = 1e6


def _ratio_bounded(num: str):
    return lambda v: np.all(np.asarray(v[num], dtype=float)
                            <= MAX_GAIN_RATIO * np.asarray(v['gains.kd'], dtype=float), axis=-1)


CONSTRAINTS: tuple[Constraint, ...] = (
    Constraint(('gains.kp', 'gains.kd'), f'Kp/Kd <= {MAX_GAIN_RATIO:g} per joint (the '
               'equivalent control divides by Kd)', _ratio_bounded('gains.kp')),
    Constraint(('gains.ki', 'gains.kd'), f'Ki/Kd <= {MAX_GAIN_RATIO:g} per joint',
               _ratio_bounded('gains.ki')),
    Constraint(('fuzzy.e_sets.sigma_lower', 'fuzzy.e_sets.sigma_upper'),
               'sigma_lower < sigma_upper (the lower membership function lies under the upper)',
               lambda v: np.asarray(v['fuzzy.e_sets.sigma_lower'])
               < np.asarray(v['fuzzy.e_sets.sigma_upper'])),
    Constraint(('fuzzy.de_sets.sigma_lower', 'fuzzy.de_sets.sigma_upper'),
               'sigma_lower < sigma_upper (the lower membership function lies under the upper)',
               lambda v: np.asarray(v['fuzzy.de_sets.sigma_lower'])
               < np.asarray(v['fuzzy.de_sets.sigma_upper'])),
    Constraint(('fuzzy.kr_sets.lower', 'fuzzy.kr_sets.upper'),
               'lower[i] <= upper[i] for every output set (an interval centroid)',
               lambda v: np.all(np.asarray(v['fuzzy.kr_sets.lower'])
                                <= np.asarray(v['fuzzy.kr_sets.upper']), axis=-1)),
    Constraint(('fuzzy.kr_sets.lower',), 'ordered: VS <= S <= M <= B <= VB',
               lambda v: _sorted(v['fuzzy.kr_sets.lower'])),
    Constraint(('fuzzy.kr_sets.upper',), 'ordered: VS <= S <= M <= B <= VB',
               lambda v: _sorted(v['fuzzy.kr_sets.upper'])),
)


# ---------------------------------------------------------------------------------------------
# Presets and parameter files

def config_path(variant: str):
    """The shipped parameter file of a variant (a ROS --params-file).

    Installed both as package data (found here) and under share/cylarm_controller_node/config.
    """
    return resources.files('cylarm_controller_node').joinpath('config', f'{variant}.yaml')


def load_params_file(path, node_name: str = NODE_NAME) -> dict:
    """{name: value} from a ROS parameter file (nested keys joined with dots)."""
    with open(path) as f:
        doc = yaml.safe_load(f) or {}
    section = doc.get(node_name, doc.get('/**', {}))
    return _flatten(section.get('ros__parameters', {}))


def _flatten(tree: dict, prefix: str = '') -> dict:
    out = {}
    for k, v in tree.items():
        key = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(_flatten(v, key + '.'))
        else:
            out[key] = v
    return out


def _nest(values: dict) -> dict:
    tree: dict = {}
    for name, value in values.items():
        node = tree
        *parents, leaf = name.split('.')
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return tree


def dump_params(values: dict, node_name: str = NODE_NAME, header: str = '') -> str:
    """A ROS parameter file (loadable with --ros-args --params-file) holding `values`."""
    body = yaml.safe_dump({node_name: {'ros__parameters': _nest(paramspec.plain(values))}},
                          sort_keys=False, default_flow_style=None, width=100)
    lines = ''.join(f'# {line}\n' if line else '#\n' for line in header.splitlines())
    return lines + body


def defaults(variant: str | None = None, preset: bool = True) -> dict:
    """Schema defaults with `variant` set, overlaid with its shipped parameter file if `preset`.

    The t2fsmc file holds the schema defaults (the T2-FSMC set before tuning); the smc, t1fsmc
    and ot2fsmc files hold the best WOA-tuned set of their law from a campaign (their headers say
    which; cylarm_tuner.install_best writes them). `preset=False` gives the untuned starting
    point of any variant (what the tuner uses).
    """
    values = {p.name: p.default for p in PARAMS}
    if variant is not None:
        if variant not in VARIANTS:
            raise ValueError(f"unknown variant {variant!r}; expected one of {', '.join(VARIANTS)}")
        path = config_path(variant)
        if preset and path.is_file():
            values.update(load_params_file(path))
        values['variant'] = variant
    return values


# ---------------------------------------------------------------------------------------------
# Validation

def check_value(name: str, value) -> str | None:
    """Why `value` is not acceptable for parameter `name`, or None if it is."""
    p = BY_NAME.get(name)
    return f'{name}: unknown parameter' if p is None else paramspec.check_value(p, value)


def validate(values: dict) -> list[str]:
    """Every reason `values` (a complete set, scalar values) is invalid; empty if valid."""
    return paramspec.validate(BY_NAME, CONSTRAINTS, values)


# ---------------------------------------------------------------------------------------------
# Building the law

def fuzzy_params(values: dict) -> fuzzy.FuzzyParams:
    """The fuzzy system of a value dict; numeric values may carry leading batch axes."""
    a = lambda n: np.asarray(values[n], dtype=float)  # noqa: E731
    return fuzzy.FuzzyParams(
        e_scale=a('fuzzy.e_scale'), de_scale=a('fuzzy.de_scale'), kr_scale=a('fuzzy.kr_scale'),
        e_c=a('fuzzy.e_sets.c'), e_sigma_lower=a('fuzzy.e_sets.sigma_lower'),
        e_sigma_upper=a('fuzzy.e_sets.sigma_upper'),
        de_c=a('fuzzy.de_sets.c'), de_sigma_lower=a('fuzzy.de_sets.sigma_lower'),
        de_sigma_upper=a('fuzzy.de_sets.sigma_upper'),
        kr_lower=a('fuzzy.kr_sets.lower'), kr_upper=a('fuzzy.kr_sets.upper'))


def controller_params(values: dict) -> ControllerParams:
    """The law selected by values['variant'] with its parameters (batched or not)."""
    a = lambda n: np.asarray(values[n], dtype=float)  # noqa: E731
    variant = values['variant']
    return ControllerParams(
        variant=variant, kp=a('gains.kp'), ki=a('gains.ki'), kd=a('gains.kd'), kr=a('smc.kr'),
        switching=values['switching.function'], phi=a('switching.phi'),
        effort_limit=a('limits.effort'),
        fuzzy=fuzzy.prepare(fuzzy_params(values)),
        model=PlantParams(m=a('model.m'), J=a('model.J')))


def reference_of(values: dict):
    """The built-in reference generator described by the reference.* parameters."""
    a = lambda n: np.asarray(values[f'reference.{n}'], dtype=float)  # noqa: E731
    return reference.make(values['reference.kind'], offset=a('offset'), amplitude=a('amplitude'),
                          omega=a('omega'), phase=a('phase'), initial=a('initial'),
                          final=a('final'), step_time=a('step_time'))


#: (q, qd, e, e_dot) of the probe updates `unsound` runs: rest, small and large errors, and
#: exactly zero error (where 0 * inf would appear).
_PROBES = (((0.0, 0.2, 0.1), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
           ((0.5, 0.2, 0.1), (0.3, -0.2, 0.1), (0.05, -0.02, 0.01), (-0.1, 0.1, 0.2)),
           ((-3.0, 0.45, -0.05), (5.0, 1.0, -1.0), (3.0, -0.3, 0.3), (-5.0, 2.0, -2.0)))


def unsound(law: ControllerParams) -> str | None:
    """Why the law gives a non-finite effort at a representative state, or None if it does not.

    Two updates 10 ms apart per probe state, so the integral and the fuzzy gain take part.
    """
    for q, qd, e, e_dot in _PROBES:
        q, qd = np.array(q), np.array(qd)
        r, r_dot = q + np.array(e), qd + np.array(e_dot)
        state = laws.ControllerState.initial()
        for t in (0.0, 0.01):
            with np.errstate(all='ignore'):  # an overflow is what this looks for
                out, state = laws.update(law, state, t, q, qd, r, r_dot, np.zeros(3))
            bad = [f for f in ('u', 'S', 'K_r', 'u_eq', 'u_r')
                   if not np.all(np.isfinite(getattr(out, f)))]
            if bad:
                return (f"the law is not numerically sound: {', '.join(bad)} non-finite at "
                        f'q = {q.tolist()}, qd = {qd.tolist()}, e = {list(e)}, '
                        f'e_dot = {list(e_dot)} (u = {out.u.tolist()})')
    return None


def markdown_table() -> str:
    """The parameter table of msgs_docs/, generated from this schema."""
    rules = [f"{', '.join(f'`{n}`' for n in c.names)}: {c.rule}" for c in CONSTRAINTS]
    return paramspec.markdown_table(PARAMS, rules, tuned_column=True)


def main(argv=None):
    """Write the shipped per-variant parameter files, or print the docs table."""
    import argparse
    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument('--table', action='store_true', help='print the markdown parameter table')
    ap.add_argument('--params', metavar='VARIANT', help='print the parameter file of VARIANT')
    args = ap.parse_args(argv)
    if args.table:
        print(markdown_table(), end='')
    if args.params:
        print(dump_params(defaults(args.params)), end='')


if __name__ == '__main__':
    main()
