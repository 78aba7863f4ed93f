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

Without a daemon that holds the graph, each call discovers it (param_session.Session; README,
"Running the nodes"):
a named node is waited for until it and its parameter services are discovered; `list` of all
nodes waits one discovery announcement period (ANNOUNCED s), then until the graph has not
changed for SETTLED s (other nodes, their services, endpoints of nodes not known yet; the CLI's
own node aside), at most LIST_TIMEOUT s; a node that does not answer a request within
CALL_TIMEOUT s is named in a timeout message.
"""
from __future__ import annotations

if __name__ == '__main__':  # an executable: a signal during the imports ends it at once
    from cylarm_common.exits import exit_on_signals
    exit_on_signals('param: interrupted while starting; nothing done')

import argparse
import re
import signal
import sys

from ..cli import EXIT_BAD_INPUT, EXIT_OK, OneLineParser, broken_pipe, finite_at_least, on_signals
from .param_session import (ANNOUNCED, CALL_TIMEOUT, DISCOVERY_TIMEOUT, LIST_TIMEOUT, SETTLED,
                            Session)
from .param_verbs import VERBS, BadInput, parameter_file, parameter_value


class Interrupted(Exception):
    """Ctrl-C or SIGTERM: the verb stops where it is."""


def _interrupt(signum, _frame):
    on_signals(signal.SIG_IGN)  # the clean-up after it runs once, in peace
    raise Interrupted(signal.Signals(signum).name)


def _import_rclpy():
    """Import rclpy with a signal held until the import is done: its C extension turns an
    exception raised inside its initialisation (as _interrupt raises) into an ImportError."""
    held = []
    on_signals(lambda signum, _frame: held.append(signum))
    try:
        import rclpy  # noqa: F401
    finally:
        on_signals(_interrupt)
    if held:
        _interrupt(held[0], None)


def absolute(node_name):
    if not node_name:
        return None
    return node_name if node_name.startswith('/') else '/' + node_name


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
                              '(its reason on stderr, as ros2 param exits); 1 a verb that failed '
                              '(Node not found, a timeout, ...); 2 bad input. Every wait is '
                              f'bounded: a node answers each request within {CALL_TIMEOUT:g} s; '
                              f'a named node is looked for at least {DISCOVERY_TIMEOUT:g} s '
                              f'(--timeout); `list` of all nodes waits {ANNOUNCED:g} s for '
                              f'their announcements, then until the graph is still for '
                              f'{SETTLED:g} s, {LIST_TIMEOUT:g} s at most.')
    sub = ap.add_subparsers(dest='verb', metavar='Commands', parser_class=OneLineParser)
    p = sub.add_parser('list', help='Output a list of available parameters',
                       epilog=f'Without a node name it waits for every live node: {ANNOUNCED:g} '
                       f's, then until the graph is still for {SETTLED:g} s ({LIST_TIMEOUT:g} s '
                       f'at most); each node answers within {CALL_TIMEOUT:g} s.')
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
    _import_rclpy()
    session = None
    try:
        session = Session(args)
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
