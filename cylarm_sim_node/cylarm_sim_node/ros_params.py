"""Parameter specifications (paramspec.Param) as ROS parameters: descriptors and values."""
from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.parameter import Parameter

from .paramspec import Param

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


def plain(value):
    """A parameter value as plain Python (arrays as lists) for the check functions."""
    if isinstance(value, (str, bool, int, float)):
        return value
    return list(value.tolist() if hasattr(value, 'tolist') else value)
