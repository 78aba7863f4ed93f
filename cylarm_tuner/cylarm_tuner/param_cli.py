"""`ros2 param` for machines without ROS tools: the same verbs, arguments, output and exits.

    ./cylarm param list [NODE] [--param-type] [--filter REGEX] [--param-prefixes P ...]
    ./cylarm param get NODE NAME [--hide-type]
    ./cylarm param set NODE NAME VALUE          (VALUE in YAML: 5, 0.5, true, "[7, 8, 6]")
    ./cylarm param describe NODE NAME [NAME ...]
    ./cylarm param dump NODE
    ./cylarm param load NODE FILE [--no-use-wildcard]
    (also: ros2 run cylarm_tuner param ...)

Built on rclpy's AsyncParameterClient. As ros2cli does: a verb that fails returns its message,
printed on stderr with exit status 1 ("Node not found", "Parameter not set"); a set or load the
node rejects prints "Setting parameter failed: <the node's reason>" on stderr and exits 0; the
node's reason is printed verbatim. Bad input (an option, a value that is not YAML or not a
parameter value, a file that is not a ROS parameter file, a bad --filter) is one line and exit
2; Ctrl-C or SIGTERM at any moment is one line, "param: interrupted", and exit 0. Options every
verb takes: --timeout N (s to wait for the node, at least DISCOVERY_TIMEOUT), --include-hidden-
nodes, --spin-time S (discovery before the first query, default 0.5), -s/--use-sim-time,
--no-daemon (accepted; there is no daemon here).

Without a daemon that holds the graph, each call discovers it (README, "Running the nodes"):
a named node is waited for until it and its parameter services are discovered; `list` of all
nodes waits one discovery announcement period (ANNOUNCED s), then until the graph has not
changed for SETTLED s (other nodes, their services, endpoints of nodes not known yet; the CLI's
own node aside), at most LIST_TIMEOUT s; a node that does not answer a request within
CALL_TIMEOUT s is named in a timeout message.
"""
from __future__ import annotations

if __name__ == '__main__':  # an executable: a signal during the imports ends it at once
    from cylarm_tuner.cli import exit_on_signals
    exit_on_signals('param')

import argparse
import os
import re
import signal
import sys
import time
from collections import namedtuple

import yaml

from .cli import EXIT_OK, EXIT_BAD_INPUT, OneLineParser, broken_pipe, finite_at_least, on_signals

NodeName = namedtuple('NodeName', ('name', 'namespace', 'full_name'))
#: s: a named node and its parameter services are looked for at least this long (ros2's
#: --timeout, default 1 s, assumes a daemon that already holds the graph).
DISCOVERY_TIMEOUT = 5.0
#: s: `list` of all nodes first gives every live participant the time the discovery protocol
#: gives it to answer: it hears this CLI's initial announcements (Fast DDS: 5, 0.1 s apart) and
#: sends its own to every participant it knows once per announcement period (Fast DDS's
#: default, as rmw_fastrtps runs it: 3 s). A shorter wait dropped live nodes whose answer came
#: late (up to 3.3 s here on a loaded machine, with or without a node killed just before).
ANNOUNCED = 0.5 + 3.0
#: s: ... then until the graph has not changed for this long with no participant's nodes
#: pending (their endpoints seen before their node names).
SETTLED = 1.0
LIST_TIMEOUT = 10.0  # s: at most this long for `list` of all nodes to settle
CALL_TIMEOUT = 10.0  # s for a node to answer one request (ros2 waits forever)
SPIN_STEP = 0.05  # s: waits spin in steps this short, so Ctrl-C is served at once
SEPARATOR = '.'
TYPE_NAMES = ('not set', 'boolean', 'integer', 'double', 'string', 'byte array',
              'boolean array', 'integer array', 'double array', 'string array')


class Interrupted(Exception):
    """Ctrl-C or SIGTERM: the verb stops where it is."""


class BadInput(Exception):
    """A value or file the verb cannot use: one line, exit status 2."""


def _interrupt(signum, _frame):
    on_signals(signal.SIG_IGN)  # the clean-up after it runs once, in peace
    raise Interrupted(signal.Signals(signum).name)


class _Session:
    """A hidden node on its own context, after `spin_time` s of discovery."""

    def __init__(self, args):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)
        self.node = self.executor = None
        self.node = rclpy.create_node(
            f'_ros2cli_{os.getpid()}', context=self.context, start_parameter_services=False,
            parameter_overrides=[Parameter('use_sim_time', value=args.use_sim_time)],
            automatically_declare_parameters_from_overrides=True)
        self.own = self.node.get_fully_qualified_name()
        self.started = time.monotonic()  # this participant announces itself from here
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.spin_for(args.spin_time)

    def close(self):
        import rclpy
        if self.executor is not None:
            self.executor.shutdown()
        if self.node is not None:
            self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def spin_for(self, seconds: float, done=lambda: False) -> bool:
        """Spin in short steps until done() or `seconds` have passed; returns done()."""
        end = time.monotonic() + seconds
        while not done():
            if time.monotonic() > end:
                return bool(done())
            self.executor.spin_once(timeout_sec=SPIN_STEP)
        return True

    def call(self, node_name: str, future, what: str):
        """The response to a request, or RuntimeError naming the node that did not answer."""
        if not self.spin_for(CALL_TIMEOUT, future.done):
            future.cancel()
            raise RuntimeError(f'Timed out after {CALL_TIMEOUT:g} s waiting for node '
                               f"'{node_name}' to answer {what} (has it exited?)")
        if future.exception() is not None:
            raise RuntimeError(f"Exception while calling {what} service of node '{node_name}': "
                               f'{future.exception()}')
        return future.result()

    def node_names(self, include_hidden: bool):
        return [NodeName(n, ns, ns + ('' if ns.endswith('/') else '/') + n)
                for n, ns in self.node.get_node_names_and_namespaces()
                if include_hidden or (n and not n.startswith('_'))]

    def _graph(self):
        """What discovery has found besides this node: the nodes, the service names, and the
        endpoints of a participant whose nodes are not known yet (rmw names them
        _NODE_NAME_UNKNOWN_ until the participant's node list arrives)."""
        # here, as rclpy: with the session, not for --help or a bad option (interface imports rclpy)
        from cylarm_common.interface import PARAMETER_EVENTS_TOPIC, ROSOUT_TOPIC
        nodes = frozenset(n.full_name for n in self.node_names(True)) - {self.own}
        services = frozenset(name for name, _ in self.node.get_service_names_and_types())
        pending = sum(i.node_name.startswith('_NODE_NAME_UNKNOWN')
                      for topic in (ROSOUT_TOPIC, PARAMETER_EVENTS_TOPIC)
                      for i in self.node.get_publishers_info_by_topic(topic))
        return nodes, services, pending

    def settle(self) -> bool:
        """Wait until ANNOUNCED s have passed since this node started, and the graph has not
        changed for SETTLED s with no participant's nodes pending (at most LIST_TIMEOUT s);
        True if it settled."""
        since = time.monotonic()
        seen = None
        while True:
            now = time.monotonic()
            graph = self._graph()
            if graph != seen:
                seen, since = graph, now
            elif (now - self.started >= ANNOUNCED and not seen[2]
                  and now - since >= SETTLED):
                return True
            if now - self.started > LIST_TIMEOUT:
                return False
            self.executor.spin_once(timeout_sec=SPIN_STEP)

    def client(self, full_name: str, include_hidden: bool, timeout: float):
        """A parameter client once `full_name` and its parameter services are discovered
        (within max(timeout, DISCOVERY_TIMEOUT) s); RuntimeError says which is missing."""
        from rclpy.parameter_client import AsyncParameterClient
        client = AsyncParameterClient(self.node, full_name)

        def present():
            return full_name in {n.full_name for n in self.node_names(include_hidden)}
        wait = max(timeout, DISCOVERY_TIMEOUT)
        if self.spin_for(wait, lambda: present() and client.services_are_ready()):
            return client
        if not present():
            raise RuntimeError('Node not found')
        raise RuntimeError('Wait for service timed out waiting for parameter services for '
                           f'node {full_name}')


def absolute(node_name):
    if not node_name:
        return None
    return node_name if node_name.startswith('/') else '/' + node_name


def type_name(parameter_type: int) -> str:
    if 0 <= parameter_type < len(TYPE_NAMES):
        return TYPE_NAMES[parameter_type]
    return f'unknown type {parameter_type}'


# ------------------------------------------------------------------ verbs
def verb_list(s: _Session, args):
    wanted = args.node_name
    if wanted:
        s.client(wanted, args.include_hidden_nodes, 0)  # 'Node not found' if it never shows
    elif not s.settle():
        print(f'param: the graph was still changing after {LIST_TIMEOUT:g} s; listing the '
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


def verb_get(s: _Session, args):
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
    from rclpy.parameter import get_parameter_value
    try:
        value = get_parameter_value(string_value=text)
    except yaml.YAMLError as exc:  # rclpy reads only a ParserError as a plain string
        raise BadInput(f'{text!r} is not a YAML value: {" ".join(str(exc).split())}') from None
    return _held(value, repr(text))


def _held(value, what: str):
    """`value` if a parameter type holds it, else BadInput naming `what`."""
    if not isinstance(value.string_value, str):
        raise BadInput(f'{what} is not a parameter value: YAML reads it as a '
                       f'{type(value.string_value).__name__} (a parameter is a scalar or a '
                       'list of one type)')
    return value


def verb_set(s: _Session, args):
    from rcl_interfaces.msg import Parameter
    parameter = Parameter(name=args.parameter_name, value=args.parameter_value)
    client = s.client(args.node_name, args.include_hidden_nodes, args.timeout)
    response = s.call(args.node_name, client.set_parameters([parameter]), 'set_parameters')
    if len(response.results) != 1:
        return f'{args.node_name} answered {len(response.results)} results for 1 parameter'
    _report(response.results[0], 'Set parameter successful', 'Setting parameter failed')


def verb_describe(s: _Session, args):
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


def verb_dump(s: _Session, args):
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


def verb_load(s: _Session, args):
    full, parameters = args.node_name, args.parameters
    client = s.client(full, args.include_hidden_nodes, args.timeout)
    response = s.call(full, client.set_parameters(parameters), 'set_parameters')
    if len(response.results) != len(parameters):
        return f'{full} answered {len(response.results)} results for {len(parameters)} parameters'
    for p, result in zip(parameters, response.results):
        _report(result, f'Set parameter {p.name} successful', f'Set parameter {p.name} failed')


VERBS = {'describe': verb_describe, 'dump': verb_dump, 'get': verb_get, 'list': verb_list,
         'load': verb_load, 'set': verb_set}


# ------------------------------------------------------------------ CLI
def _common(p: argparse.ArgumentParser, timeout: bool = True):
    p.add_argument('--spin-time', type=finite_at_least(0.0), default=0.5,
                   help='Spin time in seconds to wait for discovery (default 0.5)')
    p.add_argument('-s', '--use-sim-time', action='store_true',
                   help='Enable ROS simulation time')
    p.add_argument('--no-daemon', action='store_true', help='Accepted; there is no daemon')
    p.add_argument('--include-hidden-nodes', action='store_true',
                   help='Consider hidden nodes as well')
    if timeout:
        p.add_argument('--timeout', metavar='N', type=_seconds, default=1,
                       help='Wait for N seconds until node becomes available (default 1 sec; '
                            f'at least {DISCOVERY_TIMEOUT:g} s here, without a daemon)')


def _seconds(text: str) -> int:
    """--timeout: whole seconds >= 0 (every wait on a node has a bound)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a whole number of seconds') from None
    if value < 0:
        raise argparse.ArgumentTypeError(f'{text!r}: the wait needs a bound (>= 0 s)')
    return value


def _regex(text: str):
    try:
        return re.compile(text)
    except re.error as exc:
        raise argparse.ArgumentTypeError(f'{text!r} is not a regular expression ({exc})')


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog='ros2 param', description=__doc__.splitlines()[0],
                       epilog='Exit status: 0 done, interrupted, or a set the node refused '
                              '(its reason on stderr); 1 a verb that failed (Node not found, '
                              'a timeout, ...); 2 bad input.')
    sub = ap.add_subparsers(dest='verb', metavar='Commands', parser_class=OneLineParser)
    p = sub.add_parser('list', help='Output a list of available parameters')
    _common(p, timeout=False)
    p.add_argument('node_name', nargs='?', help='Name of the ROS node')
    p.add_argument('--filter', type=_regex,
                   help='Only parameters matching the regex expression')
    p.add_argument('--param-prefixes', nargs='+', default=[],
                   help='Only list parameters with the provided prefixes')
    p.add_argument('--param-type', action='store_true',
                   help='Print parameter types with parameter names')
    p = sub.add_parser('get', help='Get parameter')
    _common(p)
    p.add_argument('node_name', help='Name of the ROS node')
    p.add_argument('parameter_name', help='Name of the parameter')
    p.add_argument('--hide-type', action='store_true', help='Hide the type information')
    p = sub.add_parser('set', help='Set parameter')
    _common(p)
    p.add_argument('node_name', help='Name of the ROS node')
    p.add_argument('parameter_name', help='Name of the parameter')
    p.add_argument('value', help='Value of the parameter')
    p = sub.add_parser('describe', help='Show descriptive information about declared parameters')
    _common(p)
    p.add_argument('node_name', help='Name of the ROS node')
    p.add_argument('parameter_names', nargs='+', help='Names of the parameters')
    p = sub.add_parser('dump', help='Show all of the parameters of a node in a YAML file format')
    _common(p)
    p.add_argument('node_name', help='Name of the ROS node')
    p = sub.add_parser('load', help='Load parameter file for a node')
    _common(p)
    p.add_argument('node_name', help='Name of the ROS node')
    p.add_argument('parameter_file', help='Parameter file')
    p.add_argument('--no-use-wildcard', action='store_true',
                   help="Do not load parameters in the '/**' namespace into the node")
    return ap


def run(argv=None):
    """The verb's result as ros2cli takes it: None (exit 0) or a message (stderr, exit 1)."""
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.verb is None:
        ap.print_help()
        return None
    if getattr(args, 'node_name', None):
        args.node_name = absolute(args.node_name)
    # What the user gave is read before anything is asked of the graph.
    if args.verb == 'set':
        args.parameter_value = parameter_value(args.value)
    if args.verb == 'load':
        try:
            args.parameters = parameter_file(args.parameter_file, not args.no_use_wildcard)
        except OSError as exc:
            return f'{args.parameter_file}: {exc.strerror or exc}'
    session = None
    try:
        session = _Session(args)
        return VERBS[args.verb](session, args)
    except RuntimeError as exc:
        return str(exc)
    finally:
        if session is not None:
            session.close()


def main(argv=None) -> int:
    """Exit status: 0 done or interrupted, 1 a verb that failed, 2 bad input; a reader that
    goes away (`| head`) ends it as SIGPIPE would (141)."""
    on_signals(_interrupt)
    try:
        if hasattr(sys.stdout, 'reconfigure'):
            sys.stdout.reconfigure(line_buffering=True)  # as ros2cli: output line by line
        rc = run(argv)
    except Interrupted:
        print('param: interrupted', file=sys.stderr)
        return EXIT_OK
    except BadInput as exc:
        print(f'param: error: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # the reader went away (`... | head`): stop quietly
        return broken_pipe()
    if isinstance(rc, str):
        print(rc, file=sys.stderr)
        return 1
    return EXIT_OK if rc is None else int(rc)


if __name__ == '__main__':
    from cylarm_common.exits import run_main
    run_main(main)
