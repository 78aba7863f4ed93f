"""Schema entries as ROS parameters: descriptors, and values as ROS users type them."""
from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType
from rclpy.parameter import Parameter

from . import schema

_TYPES = {
    'string': ParameterType.PARAMETER_STRING,
    'string_array': ParameterType.PARAMETER_STRING_ARRAY,
    'double': ParameterType.PARAMETER_DOUBLE,
    'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
    'bool': ParameterType.PARAMETER_BOOL,
}


def _bounds_text(p: schema.Param) -> str:
    if p.choices:
        return 'one of ' + ', '.join(p.choices)
    if p.lower is None:
        return ''
    lo = '(' if p.strict_lower else '['
    each = ' each' if p.type == 'double_array' else ''
    return f'{lo}{p.lower:g}, {p.upper:g}]{each}'


def descriptor(p: schema.Param) -> ParameterDescriptor:
    """The ParameterDescriptor `ros2 param describe` shows for schema entry `p`.

    rclpy enforces FloatingPointRange for scalar doubles only; array bounds, strict lower
    bounds and constraints between parameters are enforced by the node's on-set callback and
    stated in `additional_constraints`. Types are checked there too (dynamic_typing), so that a
    wrong type is rejected with a reason that names the parameter.
    """
    unit = f' [{p.unit}]' if p.unit else ''
    extra = [_bounds_text(p)] if _bounds_text(p) else []
    if p.length is not None:
        extra.insert(0, f'{p.length} values')
    extra += [c.rule for c in schema.CONSTRAINTS if p.name in c.names]
    d = ParameterDescriptor(
        name=p.name, type=_TYPES[p.type], description=p.description + unit,
        additional_constraints='; '.join(extra), read_only=p.read_only, dynamic_typing=True)
    if p.type == 'double' and p.lower is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(p.lower),
                                                     to_value=float(p.upper), step=0.0)]
    return d


def as_double(param: Parameter) -> Parameter:
    """An integer (array) given for a double (array) schema entry, as the double it means.

    `ros2 param set` parses its value as YAML, so `5` arrives as an integer and `[7, 8, 6]` as
    an integer array; rclpy would reject both against a double descriptor.
    """
    p = schema.BY_NAME.get(param.name)
    if p is None:
        return param
    if p.type == 'double' and param.type_ == Parameter.Type.INTEGER:
        return Parameter(param.name, Parameter.Type.DOUBLE, float(param.value))
    if p.type == 'double_array' and param.type_ == Parameter.Type.INTEGER_ARRAY:
        return Parameter(param.name, Parameter.Type.DOUBLE_ARRAY, [float(x) for x in param.value])
    return param


def plain(value):
    """A parameter value as plain Python (arrays as lists) for the schema functions."""
    if isinstance(value, (list, tuple)) or hasattr(value, 'tolist'):
        return list(value.tolist() if hasattr(value, 'tolist') else value)
    return value
