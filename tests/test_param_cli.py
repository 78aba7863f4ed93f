"""`./cylarm param` against the real controller node (its executable, as `ros2 run` starts it).

Expected outputs follow ros2param's formats; the node's own answers (values, rejection reasons)
are fetched independently here with rclpy's AsyncParameterClient and compared verbatim.
"""
from __future__ import annotations

import signal
import subprocess
import time

import pytest
import yaml
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from conftest import (catches_sigterm, node_process, spin_future, spin_until,
                      stop_as_a_user_would)
from cylarm_controller_node import schema
from cylarm_tuner.tools import param_cli, param_session
from cylarm_tuner.ros_processes import executable, stop_processes

GRAPH_SETTLING = 'the graph was still changing after'  # param_verbs' line when it gives up

NODE = f'/{schema.NODE_NAME}'


@pytest.fixture(scope='module')
def controller(ros_domain):
    p = node_process('cylarm_controller_node', 'controller_node')
    yield p
    stop_processes([p])


@pytest.fixture
def client(controller, executor, ros_context):
    node = Node('param_test', context=ros_context)
    executor.add_node(node)
    c = AsyncParameterClient(node, NODE)
    assert c.wait_for_services(timeout_sec=20.0)
    return lambda future: spin_future(executor, future, timeout=10.0), c


def cli(capsys, *args):
    rc = param_cli.main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


def test_set_then_get_a_yaml_array(client, capsys):
    wait, c = client
    assert cli(capsys, 'set', NODE, 'gains.kp', '[7, 8, 6]') == (0, 'Set parameter successful\n',
                                                                 '')
    (value,) = wait(c.get_parameters(['gains.kp'])).values
    assert parameter_value_to_python(value) == [7.0, 8.0, 6.0]
    assert cli(capsys, 'get', NODE, 'gains.kp') == (0, 'Double values are: [7.0, 8.0, 6.0]\n',
                                                    '')
    assert cli(capsys, 'get', 'cylarm_controller', 'gains.kp', '--hide-type') == (
        0, '[7.0, 8.0, 6.0]\n', '')
    default = schema.defaults()['state_timeout']
    assert cli(capsys, 'get', NODE, 'state_timeout') == (0, f'Double value is: {default}\n', '')
    assert cli(capsys, 'get', NODE, 'variant') == (
        0, f"String value is: {schema.defaults()['variant']}\n", '')


@pytest.mark.parametrize('name, text, value', [
    ('gains.kp', '[7, 8]', [7, 8]),  # the node's own validation
    ('joints', '[a, b, c]', ['a', 'b', 'c']),  # read only, refused by rclpy
    ('gains.kp', '[0, 1, 1]', [0, 1, 1]),  # out of bounds
])
def test_a_rejected_set_prints_the_nodes_reason_verbatim(client, capsys, name, text, value):
    wait, c = client
    before = wait(c.get_parameters([name])).values[0]
    (result,) = wait(c.set_parameters([Parameter(name, value=value)])).results
    assert not result.successful and result.reason
    rc, out, err = cli(capsys, 'set', NODE, name, text)
    assert (rc, out, err) == (0, '', f'Setting parameter failed: {result.reason}\n')
    assert wait(c.get_parameters([name])).values[0] == before  # nothing changed


def test_list_and_describe(client, capsys, executor):
    wait, c = client
    names = sorted(wait(c.list_parameters()).result.names)
    assert set(schema.defaults()) <= set(names)
    assert cli(capsys, 'list', NODE) == (0, ''.join(f'  {n}\n' for n in names), '')
    rc, out, _ = cli(capsys, 'list', NODE, '--param-type', '--param-prefixes', 'gains')
    assert out == ''.join(f'  gains.{k} (type: double array)\n' for k in ('kd', 'ki', 'kp'))
    # every node: in a process of its own, while this one's node answers (it is listed too)
    p = subprocess.Popen([executable('cylarm_tuner', 'param'), 'list', '--filter', 'smc.*'],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    spin_until(executor, lambda: p.poll() is not None, timeout=60.0)
    out, err = p.communicate(timeout=5)
    assert (p.returncode, out) == (0, f'{NODE}:\n  smc.kr\n'), err
    (d,) = wait(c.describe_parameters(['joints'])).descriptors
    assert cli(capsys, 'describe', NODE, 'joints') == (0, (
        'Parameter name: joints\n  Type: string array\n'
        f'  Description: {d.description}\n  Constraints:\n    Read only: true\n'), '')
    rc, out, _ = cli(capsys, 'describe', NODE, 'state_timeout')
    assert out.splitlines()[:2] == ['Parameter name: state_timeout', '  Type: double']


def test_dump_is_a_params_file_load_accepts(client, capsys, tmp_path):
    wait, c = client
    rc, out, err = cli(capsys, 'dump', NODE)
    assert rc == 0 and err == '' and out.endswith('\n\n')  # print() of yaml.dump, as ros2
    doc = yaml.safe_load(out)
    params = doc[NODE]['ros__parameters']
    names = sorted(wait(c.list_parameters()).result.names)
    values = wait(c.get_parameters(names)).values
    for name, value in zip(names, values):
        node = params
        for part in name.split('.'):
            node = node[part]
        assert node == parameter_value_to_python(value), name
    path = tmp_path / 'dump.yaml'
    path.write_text(out)
    rc, out, err = cli(capsys, 'load', NODE, str(path))
    assert rc == 0
    read_only = {d.name for d in wait(c.describe_parameters(names)).descriptors if d.read_only}
    ok = {line.split()[2] for line in out.splitlines()}
    failed = {line.split()[2] for line in err.splitlines()}
    assert ok | failed == set(names) and failed == read_only
    assert all(line.endswith('successful') for line in out.splitlines())
    assert all(': Trying to set a read-only parameter' in line for line in err.splitlines())


def test_failures_exit_1_with_ros2s_messages(client, capsys, monkeypatch):
    assert cli(capsys, 'get', NODE, 'no.such.parameter') == (1, '', 'Parameter not set\n')
    # a node that never shows is 'Node not found' after the discovery wait: 1 s here, not 5
    # (only for the node that is not there: a live one may take longer to discover under load)
    monkeypatch.setattr(param_session, 'DISCOVERY_TIMEOUT', 1.0)
    assert cli(capsys, 'get', '/no_such_node', 'x') == (1, '', 'Node not found\n')
    assert cli(capsys, 'list', '/no_such_node') == (1, '', 'Node not found\n')
    monkeypatch.undo()
    # a parameter file that is not there is bad input: exit 2 (test_a_file_that_is_no_...)


def test_bad_arguments_exit_2(capsys):
    for args in (['get', NODE], ['set', NODE, 'x'], ['frobnicate'],
                 ['get', NODE, 'x', '--timeout', 'soon'],
                 # waits without a bound: nan or inf spin forever, -1 meant forever
                 ['get', NODE, 'x', '--timeout', '-1'], ['list', '--spin-time', 'nan'],
                 ['list', '--spin-time', 'inf'], ['dump', NODE, '--spin-time', '-1']):
        with pytest.raises(SystemExit) as exc:
            param_cli.main(args)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1 and err.startswith('ros2 param'), (args, err)


def test_the_executable_ros2_run_starts(controller):
    out = subprocess.run([executable('cylarm_tuner', 'param'), 'get', NODE, 'variant',
                          '--hide-type'], capture_output=True, text=True, timeout=60)
    assert (out.returncode, out.stdout) == (0, schema.defaults()['variant'] + '\n'), out.stderr


def test_a_reader_that_goes_away_ends_it_quietly(client):
    """`./cylarm param list | head -1`: once the reader has gone, the next line written fails
    (EPIPE); the command stops with the status of a tool ended by SIGPIPE, no traceback."""
    p = subprocess.Popen([executable('cylarm_tuner', 'param'), 'list', NODE],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    p.stdout.close()  # the reader is gone before the first line
    err = p.communicate(timeout=60)[1]
    assert p.returncode == 128 + 13, err  # SIGPIPE
    assert 'Traceback' not in err and 'BrokenPipe' not in err, err


# ------------------------------------------------------------------ bad input: one line, exit 2
@pytest.mark.parametrize('value', ['{a: 1}', "'abc", '@x', 'a: b: c'])
def test_a_value_that_is_no_parameter_value_is_one_line_exit_2(capsys, value):
    """Read before the graph is asked anything: no node is needed."""
    rc, out, err = cli(capsys, 'set', '/no_such_node', 'x', value)
    assert (rc, out) == (2, '') and len(err.splitlines()) == 1, err
    assert err.startswith(f'param: error: {value!r} is not a'), err


def test_a_list_that_mixes_integers_and_floats_is_a_double_array():
    """rclpy's YAML reading makes a string of [7, 8.5, 6]; a user means three numbers."""
    from rcl_interfaces.msg import ParameterType

    from cylarm_tuner.tools.param_verbs import parameter_value
    v = parameter_value('[7, 8.5, 6]')
    assert v.type == ParameterType.PARAMETER_DOUBLE_ARRAY
    assert list(v.double_array_value) == [7.0, 8.5, 6.0]
    assert parameter_value('[7, 8, 6]').type == ParameterType.PARAMETER_INTEGER_ARRAY
    for mixed in ("[1, 'a']", '[true, 1.5]'):   # not numbers only: left as rclpy reads them
        assert parameter_value(mixed).type == ParameterType.PARAMETER_STRING


def test_a_file_that_is_no_parameter_file_is_one_line_exit_2(capsys, tmp_path):
    cases = {'empty.yaml': (b'', 'empty'), 'scalar.yaml': (b'5\n', 'a int'),
             'list.yaml': (b'[1, 2]\n', 'a list'), 'binary.yaml': (bytes(range(256)), 'not a text'),
             'broken.yaml': (b"a: 'b\n", 'not YAML'),
             'section.yaml': (b'/cylarm_controller: 5\n', 'not a valid ROS parameter file'),
             'value.yaml': (b'/cylarm_controller:\n  ros__parameters:\n    a: 2024-01-01\n',
                            ': a is not a parameter value: YAML reads it as a date')}
    for name, (data, reason) in cases.items():
        (tmp_path / name).write_bytes(data)
        rc, out, err = cli(capsys, 'load', '/no_such_node', str(tmp_path / name))
        assert (rc, out) == (2, ''), (name, err)
        assert len(err.splitlines()) == 1 and reason in err, (name, err)
    for path, reason in ((tmp_path, 'Is a directory'),
                         (tmp_path / 'none.yaml', 'No such file or directory')):
        rc, out, err = cli(capsys, 'load', '/no_such_node', str(path))
        assert (rc, out) == (2, '') and err == f'param: error: {path}: {reason}\n', err


def test_a_bad_filter_is_one_line_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        param_cli.main(['list', '--filter', '['])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "'[' is not a regular expression" in err, err


# ------------------------------------------------------------------ the node's own reasons
def test_an_undeclared_name_gets_the_nodes_reason(client, capsys, tmp_path):
    rc, out, err = cli(capsys, 'set', NODE, 'nope', '1')
    assert (rc, out) == (0, '') and err == (
        'Setting parameter failed: rejected, previous values stay in force: nope: no such '
        'parameter (undeclared parameters are refused)\n'), err
    path = tmp_path / 'nope.yaml'
    path.write_text(f'{NODE}:\n  ros__parameters:\n    nope: 1\n    gains.kp: [7, 8, 6]\n')
    rc, out, err = cli(capsys, 'load', NODE, str(path))
    assert rc == 0 and out == 'Set parameter gains.kp successful\n', out
    assert err == ('Set parameter nope failed: rejected, previous values stay in force: nope: '
                   'no such parameter (undeclared parameters are refused)\n'), err


# ------------------------------------------------------------------ discovery and timeouts
def test_a_node_that_does_not_answer_is_named_in_a_timeout(client, capsys, ros_context,
                                                            monkeypatch):
    """A node whose services are on the graph but that serves nothing (its process hangs or
    died without leaving the graph): here one in this process that nobody spins."""
    monkeypatch.setattr(param_session, 'CALL_TIMEOUT', 1.0)
    silent = Node('silent_node', context=ros_context)
    try:
        rc, out, err = cli(capsys, 'get', '/silent_node', 'use_sim_time')
        assert (rc, out) == (1, '') and err == (
            "Timed out after 1 s waiting for node '/silent_node' to answer get_parameters "
            '(has it exited?)\n'), err
        # listing every node: the silent one is named, the others are listed
        rc, out, err = cli(capsys, 'list', '--filter', 'use_sim_time')
        assert rc == 0 and f'{NODE}:\n  use_sim_time\n' in out, (out, err)
        assert "waiting for node '/silent_node' to answer list_parameters" in err, err
    finally:
        silent.destroy_node()


def test_a_list_whose_graph_never_settles_says_what_was_missing(capsys):
    """The line of a `list` that gave up waiting counts the endpoints whose node names never
    arrived (what kept the graph from settling), and says nothing of them when there were
    none."""
    from types import SimpleNamespace

    from cylarm_tuner.tools import param_verbs

    args = SimpleNamespace(node_name=None, include_hidden_nodes=False, param_prefixes=[],
                           filter=None, param_type=False)
    for pending, needle in ((2, ' s (2 endpoints of nodes whose names had not arrived); '),
                            (0, ' s; listing')):
        session = SimpleNamespace(own='/_ros2cli_1', pending=pending, settle=lambda: False,
                                  node_names=lambda hidden: [])
        param_verbs.verb_list(session, args)
        out, err = capsys.readouterr()
        assert out == '' and err.startswith('param: ' + GRAPH_SETTLING) and needle in err, err


def _listed(out: str) -> set[str]:
    return {line[:-1] for line in out.splitlines() if not line.startswith(' ')}


def test_list_keeps_the_live_nodes_after_a_node_crashed(client, executor, ros_context):
    """`kill -9` of a node, before and while `param list` discovers the graph: every live
    node is listed each time; the dead one, if still on the graph, is named in a timeout."""
    watcher = Node('param_test_watch', context=ros_context)
    executor.add_node(watcher)
    live = {NODE, '/param_test', '/param_test_watch'}
    cmd = [executable('cylarm_tuner', 'param'), 'list', '--filter', 'use_sim_time']
    for during in (False, True):
        extra = node_process('cylarm_controller_node', 'controller_node', '--ros-args',
                             '-r', '__node:=extra_ctrl')
        assert spin_until(executor, lambda: '/extra_ctrl' in
                          watcher.get_fully_qualified_node_names(), timeout=60.0)
        p = None
        if during:  # while the list's own node is being discovered
            p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            assert spin_until(executor, lambda: any(
                n.startswith('/_ros2cli_') for n in watcher.get_fully_qualified_node_names()),
                timeout=60.0)
        extra.kill()  # SIGKILL: it leaves the graph only when its lease runs out
        extra.wait(timeout=10)
        if p is None:
            p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert spin_until(executor, lambda: p.poll() is not None, timeout=90.0)
        out, err = p.communicate(timeout=5)
        assert p.returncode == 0, err
        listed = _listed(out)
        assert live <= listed <= live | {'/extra_ctrl'}, (during, out, err)
        if '/extra_ctrl' not in listed:   # or, under load, a graph that did not settle
            assert err == '' or "'/extra_ctrl'" in err or GRAPH_SETTLING in err, err


# ------------------------------------------------------------------ signals
@pytest.mark.parametrize('verb, delay, sig', [
    ('wait', 0.0, signal.SIGINT), ('wait', 0.2, signal.SIGTERM), ('wait', 0.5, signal.SIGINT),
    ('wait', 1.2, signal.SIGTERM), ('wait', 3.0, signal.SIGINT),
    ('list', 1.0, signal.SIGTERM), ('list', 2.5, signal.SIGINT), ('get', 0.8, signal.SIGINT)])
def test_ctrl_c_or_sigterm_at_any_moment_is_one_line_and_status_0(controller, verb, delay, sig):
    """While it imports, discovers, waits for a node that never comes or for an answer:
    Ctrl-C (SIGINT to the process group) or SIGTERM gives status 0 and one line (or the verb's
    own output if it was done first), never a traceback."""
    args = {'wait': ['get', '/no_such_node', 'x', '--timeout', '60'], 'list': ['list'],
            'get': ['get', NODE, 'variant']}[verb]
    p = subprocess.Popen([executable('cylarm_tuner', 'param'), *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    assert catches_sigterm(p.pid)
    time.sleep(delay)
    stop_as_a_user_would(p, sig)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    assert err in ('param: interrupted\n', 'param: interrupted while starting; nothing done\n',
                   ''), err
    if verb == 'wait':
        assert err and out == '', (out, err)


def _cli_process(executor, *args):
    """The CLI in a process of its own, while this process's nodes answer it."""
    p = subprocess.Popen([executable('cylarm_tuner', 'param'), *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    assert spin_until(executor, lambda: p.poll() is not None, timeout=90.0)
    out, err = p.communicate(timeout=5)
    return p.returncode, out, err


def test_dump_of_parameters_a_file_cannot_hold_is_one_line(executor, ros_context):
    """`a` and `a.b` both declared: a parameter file has no place for both."""
    node = Node('nested', context=ros_context)
    node.declare_parameter('a', 1)
    node.declare_parameter('a.b', 2)
    executor.add_node(node)
    rc, out, err = _cli_process(executor, 'dump', '/nested')
    assert (rc, out) == (1, '') and err == (
        'a.b: its prefix is a parameter too; a parameter file cannot hold both\n'), err


class _Phantom(Node):
    """Lists a parameter it does not have, as a node does whose parameter went away between
    the list and the get: rclpy's get_parameters then answers no value at all."""

    def list_parameters(self, prefixes, depth):
        result = super().list_parameters(prefixes, depth)
        result.names.append('gone')
        return result


def test_answers_that_do_not_match_the_request_are_not_paired_by_index(executor, ros_context):
    executor.add_node(_Phantom('phantom', context=ros_context))
    rc, out, err = _cli_process(executor, 'dump', '/phantom')
    assert (rc, out, err) == (1, '', 'the parameters of /phantom changed while they were '
                                     'read; try again\n')
    rc, out, err = _cli_process(executor, 'list', '/phantom', '--param-type')
    assert (rc, out, err) == (0, '', 'the parameters of /phantom changed while they were '
                                     'listed; try again\n')


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_the_import_of_rclpy_is_held_until_it_is_done(monkeypatch, sig):
    """A signal that comes while rclpy's C extension initialises interrupts the verb after
    the import, not inside it (where the extension made an ImportError of it: a clean-clone
    run under load printed that traceback)."""
    import builtins
    import os
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    real_import = builtins.__import__
    imported = []

    def import_with_a_signal(name, *args, **kwargs):
        if name == 'rclpy':
            os.kill(os.getpid(), sig)           # delivered while the import runs
            imported.append(name)
        return real_import(name, *args, **kwargs)
    monkeypatch.setattr(builtins, '__import__', import_with_a_signal)
    try:
        with pytest.raises(param_cli.Interrupted, match=signal.Signals(sig).name):
            param_cli._import_rclpy()
        assert imported == ['rclpy']    # the import went on after the signal
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)
