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
node's reason is printed verbatim. Options every verb takes: --timeout N (s to wait for the
node, default 1), --include-hidden-nodes, --spin-time S (discovery before the first query,
default 0.5), -s/--use-sim-time, --no-daemon (accepted; there is no daemon here).
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import sys
import time
from collections import namedtuple

import yaml

NodeName = namedtuple('NodeName', ('name', 'namespace', 'full_name'))
SERVICE_TIMEOUT = 5.0  # s, as ros2param waits for a node's parameter services
#: s: without a daemon that knows the graph, discovery happens in each call; a node is looked
#: for at least this long (ros2's --timeout assumes the daemon's graph) before "Node not found".
DISCOVERY_TIMEOUT = 3.0
SETTLED = 1.0  # s without a new node: the graph is taken as discovered
CALL_TIMEOUT = 10.0  # s for a node to answer one request
SEPARATOR = '.'
TYPE_NAMES = ('not set', 'boolean', 'integer', 'double', 'string', 'byte array',
              'boolean array', 'integer array', 'double array', 'string array')


class _Session:
    """A hidden node on its own context, after `spin_time` s of discovery."""

    def __init__(self, args):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)
        self.node = rclpy.create_node(
            f'_ros2cli_{os.getpid()}', context=self.context, start_parameter_services=False,
            parameter_overrides=[Parameter('use_sim_time', value=args.use_sim_time)],
            automatically_declare_parameters_from_overrides=True)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        end = time.monotonic() + args.spin_time
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=max(0.0, end - time.monotonic()))

    def close(self):
        import rclpy
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)

    def wait(self, future):
        # ros2param waits without limit; a node that never answers would hang the command
        self.executor.spin_until_future_complete(future, timeout_sec=CALL_TIMEOUT)
        if not future.done():
            future.cancel()

    def settle(self):
        """Wait until other nodes are seen and no new one appeared for SETTLED s (a
        participant's nodes appear with it; participants announce themselves at start)."""
        end = time.monotonic() + DISCOVERY_TIMEOUT
        seen, since = set(), time.monotonic()
        while time.monotonic() < end:
            now = set(self.node.get_node_names_and_namespaces())
            if now != seen:
                seen, since = now, time.monotonic()
            elif len(seen) > 1 and time.monotonic() - since > SETTLED:
                return
            time.sleep(0.05)

    def node_names(self, include_hidden: bool):
        return [NodeName(n, ns, ns + ('' if ns.endswith('/') else '/') + n)
                for n, ns in self.node.get_node_names_and_namespaces()
                if include_hidden or (n and not n.startswith('_'))]

    def wait_for_node(self, full_name: str, include_hidden: bool, timeout: float) -> bool:
        deadline = time.time() + (float('inf') if timeout < 0 else
                                  max(timeout, DISCOVERY_TIMEOUT))
        while full_name not in {n.full_name for n in self.node_names(include_hidden)}:
            if time.time() > deadline:
                return False
            time.sleep(0.1)
        return True

    def client(self, node_name: str):
        from rclpy.parameter_client import AsyncParameterClient
        client = AsyncParameterClient(self.node, node_name)
        if not client.wait_for_services(timeout_sec=SERVICE_TIMEOUT):
            return None
        return client

    def call(self, client, node_name: str, future):
        self.wait(future)
        if future.result() is None:
            raise RuntimeError(f'Exception while calling service of node {node_name}: '
                               f'{future.exception()}')
        return future.result()

    def require_client(self, node_name: str):
        client = self.client(node_name)
        if client is None:
            raise RuntimeError('Wait for service timed out waiting for parameter services for '
                               f'node {node_name}')
        return client


def absolute(node_name):
    if not node_name:
        return None
    return node_name if node_name.startswith('/') else '/' + node_name


def type_name(parameter_type: int) -> str:
    return TYPE_NAMES[parameter_type]


# ------------------------------------------------------------------ verbs
def verb_list(s: _Session, args):
    wanted = absolute(args.node_name)
    if wanted:
        if not s.wait_for_node(wanted, args.include_hidden_nodes, 0):
            return 'Node not found'
    else:
        s.settle()
    names = s.node_names(args.include_hidden_nodes)
    if wanted:
        names = [n for n in names if n.full_name == wanted]
    regex = re.compile(args.filter[0]) if args.filter is not None else None
    futures = {}
    for n in names:
        client = s.client(n.full_name)
        futures[n] = None if client is None else (client, client.list_parameters(
            prefixes=args.param_prefixes))
    for n in sorted(futures):
        entry = futures[n]
        if entry is None:
            print('Wait for service timed out waiting for parameter services for node '
                  f'{n}')
            continue
        client, future = entry
        s.wait(future)
        if future.result() is None:
            print(f"Exception while calling service of node '{n.full_name}': "
                  f'{future.exception()}', file=sys.stderr)
            continue
        params = sorted(future.result().result.names)
        if regex is not None:
            params = [p for p in params if regex.match(p)]
        if not args.node_name and params:
            print(f'{n.full_name}:')
        types = {}
        if args.param_type:
            described = s.call(client, n.full_name, client.describe_parameters(params))
            types = {d.name: type_name(d.type) for d in described.descriptors}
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
    client = s.require_client(args.node_name)
    response = s.call(client, args.node_name, client.get_parameters([args.parameter_name]))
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


def verb_set(s: _Session, args):
    from rcl_interfaces.msg import Parameter
    from rclpy.parameter import get_parameter_value
    client = s.require_client(args.node_name)
    parameter = Parameter(name=args.parameter_name,
                          value=get_parameter_value(string_value=args.value))
    response = s.call(client, args.node_name, client.set_parameters([parameter]))
    assert len(response.results) == 1
    _report(response.results[0], 'Set parameter successful', 'Setting parameter failed')


def verb_describe(s: _Session, args):
    client = s.require_client(args.node_name)
    response = s.call(client, args.node_name,
                      client.describe_parameters(args.parameter_names or None))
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


def _insert(tree: dict, key: str, value):
    head, _, rest = key.partition(SEPARATOR)
    if rest:
        _insert(tree.setdefault(head, {}), rest, value)
    else:
        tree[key] = value


def verb_dump(s: _Session, args):
    from rclpy.parameter import parameter_value_to_python
    full = absolute(args.node_name)
    client = s.client(full)
    if client is None:
        print('Wait for service timed out waiting for parameter services for node '
              f'{full}', file=sys.stderr)
        return None
    future = client.list_parameters()
    s.wait(future)
    if future.result() is None:
        print(f"Exception while calling list_parameters service of node '{full}': "
              f'{future.exception()}', file=sys.stderr)
        return None
    names = sorted(future.result().result.names)
    try:
        response = s.call(client, full, client.get_parameters(names))
    except RuntimeError as exc:
        print(f"Exception while calling get_parameters service of node '{full}': {exc}",
              file=sys.stderr)
        return None
    params = {}
    for name, value in zip(names, response.values):
        _insert(params, name, parameter_value_to_python(value))
    print(yaml.dump({full: {'ros__parameters': params}}, default_flow_style=False))


def verb_load(s: _Session, args):
    from rclpy.parameter import parameter_dict_from_yaml_file
    full = absolute(args.node_name)
    client = s.require_client(full)
    use_wildcard = not args.no_use_wildcard
    try:
        parameters = list(parameter_dict_from_yaml_file(args.parameter_file,
                                                        use_wildcard).values())
    except (OSError, RuntimeError, yaml.YAMLError) as exc:
        return f'{args.parameter_file}: {exc}'
    response = s.call(client, full, client.load_parameter_file(args.parameter_file,
                                                               use_wildcard))
    assert len(response.results) == len(parameters), 'Not all parameters set'
    for p, result in zip(parameters, response.results):
        _report(result, f'Set parameter {p.name} successful', f'Set parameter {p.name} failed')


VERBS = {'describe': verb_describe, 'dump': verb_dump, 'get': verb_get, 'list': verb_list,
         'load': verb_load, 'set': verb_set}
#: Verbs that first wait up to --timeout s for their node to appear on the graph.
WAITS = ('describe', 'dump', 'get', 'load', 'set')


# ------------------------------------------------------------------ CLI
def _common(p: argparse.ArgumentParser, timeout: bool = True):
    p.add_argument('--spin-time', type=float, default=0.5,
                   help='Spin time in seconds to wait for discovery (default 0.5)')
    p.add_argument('-s', '--use-sim-time', action='store_true',
                   help='Enable ROS simulation time')
    p.add_argument('--no-daemon', action='store_true', help='Accepted; there is no daemon')
    p.add_argument('--include-hidden-nodes', action='store_true',
                   help='Consider hidden nodes as well')
    if timeout:
        p.add_argument('--timeout', metavar='N', type=int, default=1,
                       help='Wait for N seconds until node becomes available (default 1 sec)')


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='ros2 param', description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest='verb', metavar='Commands')
    p = sub.add_parser('list', help='Output a list of available parameters')
    _common(p, timeout=False)
    p.add_argument('node_name', nargs='?', help='Name of the ROS node')
    p.add_argument('--filter', nargs=1, help='Only parameters matching the regex expression')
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
    session = _Session(args)
    try:
        if args.verb in WAITS and not session.wait_for_node(
                absolute(args.node_name), args.include_hidden_nodes, args.timeout):
            return 'Node not found'
        return VERBS[args.verb](session, args)
    except RuntimeError as exc:
        return str(exc)
    finally:
        session.close()


def main(argv=None) -> int:
    try:
        if hasattr(sys.stdout, 'reconfigure'):
            sys.stdout.reconfigure(line_buffering=True)  # as ros2cli: output line by line
        rc = run(argv)
    except KeyboardInterrupt:
        return int(signal.SIGINT)
    except BrokenPipeError:
        # The reader went away (`... | head`): stop quietly, as a tool ended by SIGPIPE does.
        # stdout now points at /dev/null so that the interpreter's last flush does not fail too.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + int(signal.SIGPIPE)
    if isinstance(rc, str):
        print(rc, file=sys.stderr)
        return 1
    return 0 if rc is None else int(rc)


if __name__ == '__main__':
    raise SystemExit(main())
