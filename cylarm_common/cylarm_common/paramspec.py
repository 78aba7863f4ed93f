"""Declarative parameter specifications and their checks, shared by the cylarm nodes. No ROS.

A `Param` says what a node parameter is (name, type, default, bounds, unit, description,
whether it may change live, and for the tuner whether and where it may be searched);
`check_value` says why a value is not acceptable, naming the parameter and the rule; a
`Constraint` is a rule between parameters, and `validate` checks a whole set against both. The
simulator's table lives in sim_schema.py, the controller's in cylarm_controller_node/schema.py.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

TYPES = ('string', 'string_array', 'double', 'double_array', 'integer', 'bool')
_NUMBER = (int, float, np.integer, np.floating)


def _infer_type(default) -> str:
    if isinstance(default, bool):
        return 'bool'
    if isinstance(default, str):
        return 'string'
    if isinstance(default, (int, np.integer)):
        return 'integer'
    if isinstance(default, (float, np.floating)):
        return 'double'
    if default and all(isinstance(x, str) for x in default):
        return 'string_array'
    return 'double_array'


@dataclass(frozen=True)
class Param:
    """One parameter. Bounds are inclusive (the lower one excluded if strict_lower) and apply to
    every array element. `type=None` takes the type from the default."""

    name: str
    type: str | None
    default: Any
    description: str
    unit: str = ''
    lower: float | None = None
    upper: float | None = None
    length: int | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False
    strict_lower: bool = False
    tunable: bool = False
    search: tuple[float, float] | None = None  # tuner range; defaults to (lower, upper)
    variants: tuple[str, ...] = ()  # the control laws that use it; () means all

    def __post_init__(self):
        if self.type is None:
            object.__setattr__(self, 'type', _infer_type(self.default))
        if self.type not in TYPES:
            raise ValueError(f'{self.name}: unknown parameter type {self.type!r}')

    def used_by(self, variant: str) -> bool:
        return not self.variants or variant in self.variants

    @property
    def search_range(self) -> tuple[float, float]:
        return self.search if self.search is not None else (self.lower, self.upper)

    @property
    def size(self) -> int:
        return self.length if self.length is not None else 1

    @property
    def is_array(self) -> bool:
        return self.type.endswith('_array')

    def bounds_text(self) -> str:
        if self.choices:
            return 'one of ' + ', '.join(self.choices)
        if self.lower is None:
            return ''
        lo = '(' if self.strict_lower else '['
        return f'{lo}{self.lower:g}, {self.upper:g}]' + (' each' if self.is_array else '')


def check_value(p: Param, value) -> str | None:
    """Why `value` is not acceptable for parameter `p`, or None if it is."""
    name = p.name
    if p.type == 'string':
        if not isinstance(value, str):
            return f'{name}: expected a string, got {type(value).__name__}'
        if p.choices and value not in p.choices:
            return f"{name}: {value!r} is not one of {', '.join(p.choices)}"
        return None
    if p.type == 'string_array':
        if not isinstance(value, (list, tuple)) or not all(isinstance(x, str) for x in value):
            return f'{name}: expected an array of strings'
        if p.length is not None and len(value) != p.length:
            return f'{name}: expected {p.length} names, got {len(value)}'
        if not all(value) or len(set(value)) != len(value):
            return f'{name}: names must be distinct and non-empty, got {list(value)}'
        return None
    if p.type == 'bool':
        return None if isinstance(value, bool) else f'{name}: expected true or false'
    if p.type in ('double', 'integer'):
        if isinstance(value, bool) or not isinstance(value, _NUMBER) or (
                p.type == 'integer' and not isinstance(value, (int, np.integer))):
            kind = 'an integer' if p.type == 'integer' else 'a number'
            return f'{name}: expected {kind}, got {type(value).__name__}'
        elements = [float(value)]
    else:  # double_array
        if isinstance(value, (str, bytes)) or not hasattr(value, '__len__'):
            return f'{name}: expected an array of {p.length} numbers, got {type(value).__name__}'
        if any(isinstance(x, bool) or not isinstance(x, _NUMBER) for x in value):
            return f'{name}: expected an array of numbers'
        if p.length is not None and len(value) != p.length:
            return f'{name}: expected {p.length} values, got {len(value)}'
        elements = [float(x) for x in value]
    for i, x in enumerate(elements):
        where = f'{name}[{i}]' if p.is_array else name
        if not math.isfinite(x):
            return f'{where} = {x} is not finite'
        too_low = p.lower is not None and (x < p.lower or (p.strict_lower and x == p.lower))
        if too_low or (p.upper is not None and x > p.upper):
            return f'{where} = {x:g} is out of bounds {p.bounds_text()}'
    return None


@dataclass(frozen=True)
class Constraint:
    """A rule between parameters; `holds(values)` is vectorised over leading batch axes."""

    names: tuple[str, ...]
    rule: str
    holds: Callable[[dict], np.ndarray]


def _shown(value):
    value = np.asarray(value)
    return value.tolist() if value.ndim else value.item()


def validate(by_name: dict, constraints, values: dict) -> list[str]:
    """Every reason the complete set `values` breaks a bound or a constraint; empty if valid."""
    reasons = [f'{name}: unknown parameter' if name not in by_name else r
               for name, v in values.items()
               if name not in by_name or (r := check_value(by_name[name], v)) is not None]
    if reasons:
        return reasons
    for c in constraints:
        if not bool(np.all(c.holds(values))):
            shown = ', '.join(f'{n} = {_shown(values[n])}' for n in c.names)
            reasons.append(f"{' and '.join(c.names)}: broken constraint {c.rule} ({shown})")
    return reasons


def plain(value):
    """A value as plain Python, for the checks, YAML and JSON: NumPy scalars as Python
    scalars, arrays and other sequences (rclpy's array.array, tuples) as lists, dicts (a value
    set) entry by entry."""
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (str, bool, int, float)):
        return value
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if hasattr(value, 'tolist'):
        return value.tolist()
    return [plain(x) for x in value]


def _cell(text: str) -> str:
    return str(text).replace('|', '\\|')


def _default_text(default) -> str:
    if isinstance(default, list):
        return '[' + ', '.join(f'{x:g}' if isinstance(x, float) else str(x) for x in default) + ']'
    return str(default)


def markdown_table(params, constraint_rules=(), tuned_column: bool = False) -> str:
    """A markdown table of `params`, then the constraints between them."""
    head = ['name', 'type', 'default', 'bounds', 'unit', 'live'] + (['tuned'] if tuned_column
                                                                    else []) + ['description']
    rows = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for p in params:
        cells = [f'`{p.name}`', p.type, f'`{_default_text(p.default)}`', p.bounds_text(),
                 p.unit, 'no' if p.read_only else 'yes']
        if tuned_column:
            cells.append(f'{p.search_range[0]:g}..{p.search_range[1]:g}' if p.tunable else '')
        cells.append(p.description)
        rows.append('| ' + ' | '.join(_cell(c) for c in cells) + ' |')
    if constraint_rules:
        rows += ['', 'Constraints between parameters (checked on every set, all-or-nothing):', '']
        rows += [f'- {rule}' for rule in constraint_rules]
    return '\n'.join(rows) + '\n'
