"""Parameter specifications (paramspec.Param) as ROS parameters: descriptors, values, and the
one mechanism both nodes use to declare and guard them (`SchemaParameters`)."""
from __future__ import annotations

from typing import Any, Callable

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.parameter import Parameter

from . import paramspec
from .paramspec import Param, plain

_TYPES = {
    'string': ParameterType.PARAMETER_STRING,
    'string_array': ParameterType.PARAMETER_STRING_ARRAY,
    'double': ParameterType.PARAMETER_DOUBLE,
    'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
    'integer': ParameterType.PARAMETER_INTEGER,
    'bool': ParameterType.PARAMETER_BOOL,
}


def descriptor(p: Param, constraint_rules=()) -> ParameterDescriptor:
    """The ParameterDescriptor `ros2 param describe` shows for `p`.

    rclpy enforces FloatingPointRange / IntegerRange for scalars only; array bounds, strict
    lower bounds and constraints between parameters are enforced by the node's on-set callback
    and stated in `additional_constraints`. Types are checked there too (dynamic_typing), so a
    wrong type is rejected with a reason that names the parameter.
    """
    unit = f' [{p.unit}]' if p.unit else ''
    extra = [f'{p.length} values, joint order'] if p.type == 'double_array' and p.length else []
    if p.bounds_text():
        extra.append(p.bounds_text())
    extra += list(constraint_rules)
    d = ParameterDescriptor(
        name=p.name, type=_TYPES[p.type], description=p.description + unit,
        additional_constraints='; '.join(extra), read_only=p.read_only, dynamic_typing=True)
    if p.type == 'double' and p.lower is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(p.lower),
                                                     to_value=float(p.upper), step=0.0)]
    if p.type == 'integer' and p.lower is not None:
        d.integer_range = [IntegerRange(from_value=int(p.lower), to_value=int(p.upper), step=1)]
    return d


def as_double(param: Parameter, p: Param | None) -> Parameter:
    """An integer (array) given for a double (array) parameter, as the double it means.

    `ros2 param set` parses its value as YAML, so `5` arrives as an integer and `[7, 8, 6]` as
    an integer array; rclpy would reject both against a double descriptor.
    """
    if p is None:
        return param
    if p.type == 'double' and param.type_ == Parameter.Type.INTEGER:
        return Parameter(param.name, Parameter.Type.DOUBLE, float(param.value))
    if p.type == 'double_array' and param.type_ == Parameter.Type.INTEGER_ARRAY:
        return Parameter(param.name, Parameter.Type.DOUBLE_ARRAY, [float(x) for x in param.value])
    return param


def coerce_overrides(node, specs: dict) -> None:
    """Convert integer overrides (a params file or -p) for double parameters before declaring.

    rclpy refuses them at declaration, before any parameter callback runs; the overrides live
    in the node's `_parameter_overrides`, which rclpy offers no public way to edit.
    """
    overrides = getattr(node, '_parameter_overrides', None)
    if isinstance(overrides, dict):
        for name, param in list(overrides.items()):
            overrides[name] = as_double(param, specs.get(name))


class SchemaParameters:
    """Declares a schema's parameters on `node` and guards every later request to change them.

    Declaration: integer overrides for doubles are converted, every parameter is declared with
    its descriptor, the whole set is validated (bounds, then `constraints`) and handed to
    `build(values)`, which returns what the node runs on (or raises ValueError saying why the
    set is unusable); a bad start-up set raises ValueError naming every problem.

    Requests: a parameter delete (type NOT_SET), an empty or undeclared name, a wrong type or
    value, a broken constraint or a set `build` refuses is rejected whole with a reason (and a
    warning); the node keeps its values. An accepted set is committed exactly as validated:
    `values` and `built` change together, then `on_commit(names)` runs. Parameters outside the
    schema that rclpy declares itself (use_sim_time) pass through to rclpy.
    """

    def __init__(self, node, params, constraints=(), build: Callable[[dict], Any] = None,
                 on_commit: Callable[[list], None] = None, initial: dict | None = None):
        self._node = node
        self.by_name = {p.name: p for p in params}
        self._constraints = tuple(constraints)
        self._build = build if build is not None else (lambda values: None)
        self._on_commit = on_commit
        coerce_overrides(node, self.by_name)
        initial = initial or {}
        for p in params:
            rules = [c.rule for c in self._constraints if p.name in c.names]
            node.declare_parameter(p.name, initial.get(p.name, p.default), descriptor(p, rules))
        values = {p.name: plain(node.get_parameter(p.name).value) for p in params}
        reasons = paramspec.validate(self.by_name, self._constraints, values)
        if reasons:
            raise ValueError('; '.join(reasons))
        self.built = self._build(values)
        self.values = values
        self._pending = None
        node.add_pre_set_parameters_callback(self._pre_set)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)
        # rclpy refuses an undeclared name before any callback runs, with a reason that lists
        # no name ("Invalid access to undeclared parameter(s): []": it lists a generator that
        # its own any() has consumed). The parameter services call set_parameters_atomically
        # for `ros2 param set`, `load` and atomic sets alike: the node's own reason goes first.
        rclpy_set = node.set_parameters_atomically

        def set_parameters_atomically(parameter_list):
            undeclared = [r for p in parameter_list if (r := self._undeclared(p)) is not None]
            if undeclared:
                return self._refused(undeclared)
            return rclpy_set(parameter_list)
        node.set_parameters_atomically = set_parameters_atomically

    def _pre_set(self, params):
        return [as_double(p, self.by_name.get(p.name)) for p in params]

    def _undeclared(self, param: Parameter) -> str | None:
        if not param.name:
            return 'a parameter needs a name'
        if param.name not in self.by_name and not self._node.has_parameter(param.name):
            return f'{param.name}: no such parameter (undeclared parameters are refused)'
        return None

    def _refusal(self, param: Parameter) -> str | None:
        if param.type_ == Parameter.Type.NOT_SET and param.name:
            return f'{param.name}: parameters of this node cannot be deleted'
        return self._undeclared(param)

    def _refused(self, reasons) -> SetParametersResult:
        reason = 'rejected, previous values stay in force: ' + '; '.join(reasons)
        self._node.get_logger().warning(reason)
        return SetParametersResult(successful=False, reason=reason)

    def _on_set(self, params) -> SetParametersResult:
        reasons = [r for p in params if (r := self._refusal(p)) is not None]
        ours = [p for p in params if p.name in self.by_name]
        # With dynamic_typing rclpy has already set each descriptor's type to the request's,
        # even for a request refused below (`describe` then showed a double array as a
        # string): the type is the schema's, whatever was asked.
        for p in ours:
            self._node.describe_parameter(p.name).type = _TYPES[self.by_name[p.name].type]
        self._pending = None
        if not reasons and ours:
            merged = dict(self.values)
            merged.update({p.name: plain(p.value) for p in ours})
            reasons = paramspec.validate(self.by_name, self._constraints, merged)
            if not reasons:
                try:  # build now, so what goes live is exactly what was checked
                    self._pending = (merged, self._build(merged))
                except ValueError as exc:
                    reasons = [str(exc)]
        if reasons:
            return self._refused(reasons)
        return SetParametersResult(successful=True)

    def _post_set(self, params):
        if self._pending is None:
            return
        (self.values, self.built), self._pending = self._pending, None
        names = [p.name for p in params if p.name in self.by_name]
        changed = ', '.join(f'{n}={self.values[n]}' for n in names)
        self._node.get_logger().info(f'parameters set: {changed}')
        if self._on_commit is not None:
            self._on_commit(names)
