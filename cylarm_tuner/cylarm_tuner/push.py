"""Send a tuned parameter set to a live controller node, all-or-nothing.

A small rclpy client in its own Context (or in the caller's): one
SetParametersAtomically request through ``rclpy.parameter_client.AsyncParameterClient``, once
its services are there; the wait for them and for the answer is bounded by one timeout and
ends early when the caller's ``stop()`` becomes true (a Ctrl-C the caller noted). Only
parameters the controller may change while it runs are sent (schema ``Param.read_only`` False:
``joints`` is skipped), typed as the schema says, so an integer-looking double still travels as
a double.
"""
from __future__ import annotations

import math
import os
import re
import time

from cylarm_controller_node import schema

DEFAULT_TIMEOUT = 5.0  # s
POLL = 0.05  # s between looks at the services, the answer and stop()
#: One token of a ROS node name (rcl's rules): a letter or '_', then letters, digits or '_'.
_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')


def node_name_problem(name: str) -> str | None:
    """Why ``name`` is not a ROS node name ('/ns/node', 'node', '~' not allowed), or None."""
    tokens = name[1:].split('/') if name.startswith('/') else name.split('/')
    if not name or not all(_TOKEN.fullmatch(t) for t in tokens):
        return (f'{name!r} is not a ROS node name (tokens of letters, digits and _, not starting '
                f'with a digit, separated by /; e.g. /cylarm_controller)')
    return None


def live_values(values: dict) -> dict:
    """The entries of ``values`` that the controller accepts while running (not read-only)."""
    return {name: v for name, v in values.items()
            if name in schema.BY_NAME and not schema.BY_NAME[name].read_only}


def parameter_list(values: dict) -> list:
    """rclpy Parameters of the live entries of ``values``, typed by the schema."""
    from rclpy.parameter import Parameter
    types = {'double': Parameter.Type.DOUBLE, 'double_array': Parameter.Type.DOUBLE_ARRAY,
             'string': Parameter.Type.STRING, 'string_array': Parameter.Type.STRING_ARRAY,
             'bool': Parameter.Type.BOOL}
    out = []
    for name, v in live_values(values).items():
        p = schema.BY_NAME[name]
        if p.type == 'double':
            v = float(v)
        elif p.type == 'double_array':
            v = [float(x) for x in v]
        elif p.type == 'string_array':
            v = [str(x) for x in v]
        out.append(Parameter(name, types[p.type], v))
    return out


def push_parameters(node_name: str, values: dict, timeout: float = DEFAULT_TIMEOUT,
                    context=None, stop=lambda: False) -> tuple[bool, list[str]]:
    """Set the live parameters of ``values`` on node ``node_name`` atomically.

    Returns (ok, reasons): (True, []) when the node accepted the whole set, otherwise False and
    why (a ``timeout`` that is not a finite number > 0, no parameter service within
    ``timeout`` s, no answer, the node's rejection reason, or ``stop()`` true before the end of
    the wait). Nothing is changed on the node unless ok (or perhaps when stopped after the
    request went out: the reason says so). ``context``: an initialised rclpy Context to use
    (tests); by default a private one is initialised (ROS_DOMAIN_ID from the environment; no
    signal handlers of rclpy's) and shut down again.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter_client import AsyncParameterClient

    reason = node_name_problem(node_name)
    if reason:
        return False, [reason]
    if not 0 < timeout < math.inf:  # nan too: every wait on the node needs a bound
        return False, [f'timeout {timeout:g} s: give a finite number of seconds > 0']
    params = parameter_list(values)
    own = context is None
    ctx = rclpy.Context() if own else context
    if own:
        rclpy.init(args=[], context=ctx)
    node = executor = None
    try:
        node = rclpy.create_node(f'cylarm_tuner_push_{os.getpid()}', context=ctx,
                                 start_parameter_services=False)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        client = AsyncParameterClient(node, node_name)
        deadline = time.monotonic() + timeout
        while not client.services_are_ready():
            if stop():
                return False, [f'stopped while waiting for {node_name}: nothing was sent']
            if time.monotonic() > deadline:
                return False, [f'no parameter service for {node_name} within {timeout:g} s: '
                               f'is the controller running?']
            executor.spin_once(timeout_sec=POLL)
        future = client.set_parameters_atomically(params)
        deadline = max(deadline, time.monotonic() + POLL)
        while not future.done():
            if stop():
                return False, [f'stopped while waiting for the answer of {node_name}: the set '
                               f'may or may not have been applied']
            if time.monotonic() > deadline:
                return False, [f'{node_name} did not answer the SetParametersAtomically '
                               f'request within {timeout:g} s']
            executor.spin_once(timeout_sec=POLL)
        if future.exception() is not None:
            return False, [f'{node_name}: request failed: {future.exception()}']
        result = future.result().result
        if not result.successful:
            return False, [f'{node_name} rejected the parameter set: '
                           f'{result.reason or "(no reason given)"}']
        return True, []
    finally:
        if executor is not None:
            if node is not None:
                executor.remove_node(node)
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        if own and ctx.ok():
            rclpy.shutdown(context=ctx)
