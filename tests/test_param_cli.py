"""`./cylarm param` against the real controller node (its executable, as `ros2 run` starts it).

Expected outputs follow ros2param's formats; the node's own answers (values, rejection reasons)
are fetched independently here with rclpy's AsyncParameterClient and compared verbatim.
"""
from __future__ import annotations

import subprocess

import pytest
import yaml
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from conftest import spin_future, spin_until
from cylarm_controller_node import schema
from cylarm_tuner import param_cli
from cylarm_tuner.closed_loop import executable, stop_processes

NODE = f'/{schema.NODE_NAME}'


@pytest.fixture(scope='module')
def controller(ros_domain):
    p = subprocess.Popen([executable('cylarm_controller_node', 'controller_node')],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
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


def test_failures_exit_1_with_ros2s_messages(client, capsys):
    assert cli(capsys, 'get', NODE, 'no.such.parameter') == (1, '', 'Parameter not set\n')
    assert cli(capsys, 'get', '/no_such_node', 'x') == (1, '', 'Node not found\n')
    assert cli(capsys, 'list', '/no_such_node') == (1, '', 'Node not found\n')
    rc, out, err = cli(capsys, 'load', NODE, '/no/such/file.yaml')
    assert rc == 1 and out == '' and 'No such file' in err


def test_bad_arguments_exit_2(capsys):
    for args in (['get', NODE], ['set', NODE, 'x'], ['frobnicate'],
                 ['get', NODE, 'x', '--timeout', 'soon']):
        with pytest.raises(SystemExit) as exc:
            param_cli.main(args)
        assert exc.value.code == 2
    capsys.readouterr()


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
