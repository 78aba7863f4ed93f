"""The verbs of the parameter CLI (list, get, set, describe, dump, load), each printing what
`ros2 param` prints; a value or file a verb cannot use is BadInput (one line, exit 2)."""
from __future__ import annotations

import sys

import yaml

from .param_session import LIST_TIMEOUT, Session

SEPARATOR = '.'


TYPE_NAMES = ('not set', 'boolean', 'integer', 'double', 'string', 'byte array',
              'boolean array', 'integer array', 'double array', 'string array')


class BadInput(Exception):
    """A value or file the verb cannot use: one line, exit status 2."""


def type_name(parameter_type: int) -> str:
    if 0 <= parameter_type < len(TYPE_NAMES):
        return TYPE_NAMES[parameter_type]
    return f'unknown type {parameter_type}'


def verb_list(s: Session, args):
    wanted = args.node_name
    if wanted:
        s.client(wanted, args.include_hidden_nodes, 0)  # 'Node not found' if it never shows
    elif not s.settle():
        why = (f' ({s.pending} endpoints of nodes whose names had not arrived)' if s.pending
               else '')
        print(f'param: the graph was still changing after {LIST_TIMEOUT:g} s{why}; listing the '
              'nodes discovered so far', file=sys.stderr)
    names = s.node_names(args.include_hidden_nodes)
    names = [n for n in names if n.full_name == wanted] if wanted else \
        [n for n in names if n.full_name != s.own]
    futures = {}
    for n in names:
        try:
            client = s.client(n.full_name, True, 0)
        except RuntimeError as exc:
            futures[n] = str(exc)
            continue
        futures[n] = (client, client.list_parameters(prefixes=args.param_prefixes))
    for n in sorted(futures):
        entry = futures[n]
        try:
            if isinstance(entry, str):
                raise RuntimeError(entry)
            client, future = entry
            params = sorted(s.call(n.full_name, future, 'list_parameters').result.names)
            if args.filter is not None:
                params = [p for p in params if args.filter.match(p)]
            types = {}
            if args.param_type and params:
                described = s.call(n.full_name, client.describe_parameters(params),
                                   'describe_parameters')
                types = {d.name: type_name(d.type) for d in described.descriptors}
                if set(types) != set(params):  # rclpy answers nothing if one name went away
                    raise RuntimeError(f'the parameters of {n.full_name} changed while they '
                                       'were listed; try again')
        except RuntimeError as exc:  # this node, named; the others are still listed
            print(exc, file=sys.stderr)
            continue
        if not args.node_name and params:
            print(f'{n.full_name}:')
        for p in params:
            print(f'  {p} (type: {types[p]})' if args.param_type else f'  {p}')


_GET = {  # ParameterType: (label, field, as list)
    1: ('Boolean value is:', 'bool_value', False),
    2: ('Integer value is:', 'integer_value', False),
    3: ('Double value is:', 'double_value', False),
    4: ('String value is:', 'string_value', False),
    5: ('Byte values are:', 'byte_array_value', False),
    6: ('Boolean values are:', 'bool_array_value', False),
    7: ('Integer values are:', 'integer_array_value', True),
    8: ('Double values are:', 'double_array_value', True),
    9: ('String values are:', 'string_array_value', False),
}


def verb_get(s: Session, args):
    client = s.client(args.node_name, args.include_hidden_nodes, args.timeout)
    response = s.call(args.node_name, client.get_parameters([args.parameter_name]),
                      'get_parameters')
    if not response.values:
        return 'Parameter not set'
    pvalue = response.values[0]
    if pvalue.type == 0:
        label, value = 'Parameter not set.', None
    elif pvalue.type in _GET:
        label, field, as_list = _GET[pvalue.type]
        value = getattr(pvalue, field)
        value = value.tolist() if as_list else value
    else:
        return f"Unknown parameter type '{pvalue.type}'"
    if args.hide_type:
        print(value)
    elif value is not None:
        print(label, value)
    else:
        print(label)


def _report(result, ok: str, failed: str):
    """The answer to one parameter of a set request; the node's reason verbatim."""
    if result.successful:
        print(ok + (': ' + result.reason if result.reason else ''))
    else:
        print(failed + (': ' + result.reason if result.reason else ''), file=sys.stderr)


def parameter_value(text: str):
    """The ParameterValue `ros2 param set` makes of `text` (YAML), or BadInput saying why
    there is none: YAML that does not scan, or a mapping, date or binary (no parameter type
    holds one; rclpy would put it in the string field and fail when sending it)."""
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rclpy.parameter import get_parameter_value
    try:
        value = get_parameter_value(string_value=text)
        loaded = yaml.safe_load(text)
    except yaml.YAMLError as exc:  # rclpy reads only a ParserError as a plain string
        raise BadInput(f'{text!r} is not a YAML value: {" ".join(str(exc).split())}') from None
    # rclpy makes a string of a list that mixes integers and floats ([7, 8.5, 6]); it means
    # the numbers, as a double array
    if (isinstance(loaded, list) and loaded and value.type == ParameterType.PARAMETER_STRING
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in loaded)):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                              double_array_value=[float(x) for x in loaded])
    return _held(value, repr(text))


def _held(value, what: str):
    """`value` if a parameter type holds it, else BadInput naming `what`."""
    if not isinstance(value.string_value, str):
        raise BadInput(f'{what} is not a parameter value: YAML reads it as a '
                       f'{type(value.string_value).__name__} (a parameter is a scalar or a '
                       'list of one type)')
    return value


def verb_set(s: Session, args):
    from rcl_interfaces.msg import Parameter
    parameter = Parameter(name=args.parameter_name, value=args.parameter_value)
    client = s.client(args.node_name, args.include_hidden_nodes, args.timeout)
    response = s.call(args.node_name, client.set_parameters([parameter]), 'set_parameters')
    if len(response.results) != 1:
        return f'{args.node_name} answered {len(response.results)} results for 1 parameter'
    _report(response.results[0], 'Set parameter successful', 'Setting parameter failed')


def verb_describe(s: Session, args):
    client = s.client(args.node_name, args.include_hidden_nodes, args.timeout)
    response = s.call(args.node_name, client.describe_parameters(args.parameter_names or None),
                      'describe_parameters')
    for d in response.descriptors:
        print('Parameter name:', d.name)
        print('  Type:', type_name(d.type))
        if d.description:
            print('  Description:', d.description)
        print('  Constraints:')
        if d.read_only:
            print('    Read only: true')
        ranges = list(d.floating_point_range) + list(d.integer_range)
        if ranges:
            print('    Min value:', ranges[0].from_value)
            print('    Max value:', ranges[0].to_value)
            if ranges[0].step:
                print('    Step:', ranges[0].step)
        if d.additional_constraints:
            print('    Additional constraints:', d.additional_constraints)


def _insert(tree: dict, key: str, value, full: str = ''):
    """Put `value` at the dotted `key` of a parameter file's tree; RuntimeError if the tree
    cannot hold it (a name that is both a value and the prefix of another)."""
    full = full or key
    head, _, rest = key.partition(SEPARATOR)
    if rest:
        branch = tree.setdefault(head, {})
        if not isinstance(branch, dict):
            raise RuntimeError(f'{full}: its prefix is a parameter too; a parameter file '
                               'cannot hold both')
        _insert(branch, rest, value, full)
    elif isinstance(tree.get(key), dict):
        raise RuntimeError(f'{full}: also the prefix of other parameters; a parameter file '
                           'cannot hold both')
    else:
        tree[key] = value


def verb_dump(s: Session, args):
    from rclpy.parameter import parameter_value_to_python
    full = args.node_name
    client = s.client(full, args.include_hidden_nodes, args.timeout)
    names = sorted(s.call(full, client.list_parameters(), 'list_parameters').result.names)
    response = s.call(full, client.get_parameters(names), 'get_parameters')
    if len(response.values) != len(names):  # rclpy answers nothing if one name went away
        return f'the parameters of {full} changed while they were read; try again'
    params = {}
    for name, value in zip(names, response.values):
        _insert(params, name, parameter_value_to_python(value))
    print(yaml.dump({full: {'ros__parameters': params}}, default_flow_style=False))


def parameter_file(path: str, use_wildcard: bool) -> list:
    """The parameters of a ROS parameter file (node sections of `ros__parameters`), as
    rcl_interfaces Parameters; BadInput names what makes the file unusable."""
    from rclpy.parameter import parameter_dict_from_yaml_file
    try:
        with open(path, encoding='utf-8') as f:
            doc = yaml.safe_load(f)
    except OSError as exc:   # no such file, a directory, no permission: bad input, named
        raise BadInput(f'{path}: {exc.strerror or exc}') from None
    except UnicodeDecodeError:
        raise BadInput(f'{path}: not a text file (a ROS parameter file is YAML)') from None
    except yaml.YAMLError as exc:
        raise BadInput(f'{path}: not YAML: {" ".join(str(exc).split())}') from None
    if not isinstance(doc, dict) or not doc:
        what = 'empty' if doc is None else f'a {type(doc).__name__}'
        raise BadInput(f'{path}: not a ROS parameter file ({what}, not node sections of '
                       'ros__parameters)')
    try:
        parameters = list(parameter_dict_from_yaml_file(path, use_wildcard).values())
    except RuntimeError as exc:  # rclpy's own check of the sections
        raise BadInput(f'{path}: {exc}') from None
    for p in parameters:
        _held(p.value, f'{path}: {p.name}')
    return parameters


def verb_load(s: Session, args):
    full, parameters = args.node_name, args.parameters
    client = s.client(full, args.include_hidden_nodes, args.timeout)
    response = s.call(full, client.set_parameters(parameters), 'set_parameters')
    if len(response.results) != len(parameters):
        return f'{full} answered {len(response.results)} results for {len(parameters)} parameters'
    for p, result in zip(parameters, response.results):
        _report(result, f'Set parameter {p.name} successful', f'Set parameter {p.name} failed')


VERBS = {'describe': verb_describe, 'dump': verb_dump, 'get': verb_get, 'list': verb_list,
         'load': verb_load, 'set': verb_set}
