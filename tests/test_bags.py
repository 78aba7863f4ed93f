"""MCAP bags: the main job's episode bags, the recorder executable, metrics from a bag.

Bags are read back with an independent reader (the mcap library's reader and the ROS 2 decoder
of mcap-ros2-support, which parses the ros2msg schema in the file and owes nothing to rclpy),
and compared with what the run itself received.
"""
from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from conftest import spin_future, spin_until
from cylarm_controller_node import schema
from cylarm_tuner import bag_report
from cylarm_tuner.bag import BagError, BagWriter, message_definition, read_bag
from cylarm_tuner.closed_loop import (BAG_TOPICS, executable, recording_metrics,
                                     run_ros_episode, stop_processes)
from cylarm_tuner.episode import Scenario, run_episode

VARIANT = 't2fsmc'
DURATION = 3.0


def decoded(path):
    """{topic: [(log_time, publish_time, decoded message)]} and the reader's summary."""
    out = {}
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time, message.publish_time, msg))
        return out, reader.get_header(), reader.get_summary(), list(reader.iter_metadata())


@pytest.fixture(scope='module')
def episode(ros_domain, tmp_path_factory):
    path = tmp_path_factory.mktemp('bags') / f'{VARIANT}.mcap'
    wall0 = time.time_ns()
    rec = run_ros_episode(VARIANT, DURATION, bag_path=str(path))
    return rec, path, wall0, time.time_ns()


def test_episode_bag_decodes_to_the_states_and_commands_of_the_run(episode):
    rec, path, wall0, wall1 = episode
    msgs, header, summary, metadata = decoded(path)
    assert set(msgs) <= set(BAG_TOPICS)
    assert {'/joint_states', '/effort_controller/commands', '/clock',
            '/cylarm_controller/status'} <= set(msgs)
    # states: every one the run received, the handshake's re-sent first state dropped the same way
    rows, last = [], None
    for _, _, m in msgs['/joint_states']:
        t = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
        if last is None or t > last:
            rows.append((t, m.name, m.position, m.velocity, m.effort))
            last = t
    assert len(rows) == len(rec.t) == int(round(DURATION / 0.01)) + 1
    assert [r[0] for r in rows] == rec.t.tolist()
    assert all(list(r[1]) == list(schema.DEFAULT_JOINTS) for r in rows)
    np.testing.assert_array_equal([r[2] for r in rows], rec.q)
    np.testing.assert_array_equal([r[3] for r in rows], rec.qd)
    np.testing.assert_array_equal([r[4] for r in rows], rec.effort)
    # commands: the same count and values, in order
    cmds = np.array([list(m.data) for _, _, m in msgs['/effort_controller/commands']])
    assert cmds.shape == rec.commands.shape and len(cmds) > len(rec.t)
    np.testing.assert_array_equal(cmds, rec.commands)
    # log time is the arrival time: within the run, non-decreasing per topic
    for topic, items in msgs.items():
        times = [lt for lt, _, _ in items]
        assert times == sorted(times) and wall0 <= times[0] and times[-1] <= wall1, topic
    # /clock follows the states' stamps
    clock = [m.clock.sec + 1e-9 * m.clock.nanosec for _, _, m in msgs['/clock']]
    assert set(clock) <= set(rec.t.tolist())


def test_episode_bag_has_the_layout_rosbag2_writes(episode):
    _, path, _, _ = episode
    msgs, header, summary, metadata = decoded(path)
    assert header.profile == 'ros2'
    schemas = {s.name: s for s in summary.schemas.values()}
    assert {'sensor_msgs/msg/JointState', 'std_msgs/msg/Float64MultiArray',
            'rosgraph_msgs/msg/Clock'} <= set(schemas)
    assert all(s.encoding == 'ros2msg' for s in schemas.values())
    js = schemas['sensor_msgs/msg/JointState'].data.decode()
    assert js.count('\nMSG: std_msgs/Header\n') == 1 and js.count('\nMSG: builtin_interfaces/Time\n') == 1
    topics = [c.topic for c in summary.channels.values()]
    assert len(topics) == len(set(topics)) == len(msgs)  # one channel per topic
    for c in summary.channels.values():
        assert c.message_encoding == 'cdr'
        assert c.metadata['topic_type_hash'].startswith('RIHS01_')
        qos = yaml.safe_load(c.metadata['offered_qos_profiles'])
        assert qos and all(q['reliability'] == 'reliable' for q in qos), c.topic
        assert {'history', 'depth', 'durability', 'deadline', 'lifespan', 'liveliness',
                'liveliness_lease_duration', 'avoid_ros_namespace_conventions'} <= set(qos[0])
    chunked = summary.chunk_indexes
    assert chunked and all(ci.compression == '' for ci in chunked)
    # the 'rosbag2' metadata record `ros2 bag info` reads
    (record,) = [m for m in metadata if m.name == 'rosbag2']
    info = yaml.safe_load(record.metadata['serialized_metadata'])
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy' and info['custom_data']['variant'] == VARIANT
    assert info['message_count'] == summary.statistics.message_count
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert counts == {topic: len(items) for topic, items in msgs.items()}
    assert info['starting_time']['nanoseconds_since_epoch'] == summary.statistics.message_start_time
    assert info['duration']['nanoseconds'] == (summary.statistics.message_end_time
                                               - summary.statistics.message_start_time)


@pytest.mark.parametrize('reference', ['status', 'paper'])
def test_metrics_from_the_bag_equal_the_metrics_of_the_run(episode, reference):
    rec, path, _, _ = episode
    run = bag_report.load_run(path, reference=reference)
    assert run.variant == VARIANT  # from the bag's metadata
    got = bag_report.run_metrics(run).as_dict()
    want = recording_metrics(rec, VARIANT, scenario=Scenario(duration=DURATION)).as_dict()
    ref = run_episode(schema.controller_params(schema.defaults(VARIANT)),
                      Scenario(duration=DURATION)).metrics.as_dict()
    for name in want:
        np.testing.assert_allclose(got[name], want[name], rtol=1e-12, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(got[name], ref[name], rtol=1e-9, atol=1e-9, err_msg=name)


def test_bag_report_cli_writes_the_figures(episode, tmp_path, capsys):
    _, path, _, _ = episode
    from cylarm_tuner import report
    assert report.main(['--bag', str(path), '--out-dir', str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert 'f_steady' in out and '301 states' in out
    for j in (1, 2, 3):
        assert (tmp_path / f'tracking_joint{j}.png').stat().st_size > 10_000
        assert (tmp_path / f'control_joint{j}.png').stat().st_size > 10_000


def test_any_joint_order_gives_the_same_metrics(episode, tmp_path):
    """A real arm's joint_state_broadcaster may list the joints in another order, with more."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    _, path, _, _ = episode
    src = read_bag(path)
    out = tmp_path / 'shuffled.mcap'
    with BagWriter(out) as w:
        w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        w.add_topic('/cylarm_controller/status', 'std_msgs/msg/Float64MultiArray')
        for t, m in src.decode('/joint_states'):
            order = [2, 0, 1]
            w.write_message('/joint_states', JointState(
                header=m.header, name=['gripper'] + [m.name[i] for i in order],
                position=[0.0] + [m.position[i] for i in order],
                velocity=[0.0] + [m.velocity[i] for i in order],
                effort=[0.0] + [m.effort[i] for i in order]), t)
        for t, m in src.decode('/cylarm_controller/status'):
            w.write_message('/cylarm_controller/status', Float64MultiArray(data=m.data), t)
    a = bag_report.run_metrics(bag_report.load_run(path, variant=VARIANT)).as_dict()
    b = bag_report.run_metrics(bag_report.load_run(out, variant=VARIANT)).as_dict()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_truncated_bag_is_refused_with_a_clear_error(episode, tmp_path, capsys):
    _, path, _, _ = episode
    data = path.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:len(data) // 2])
    with pytest.raises(BagError, match='truncated'):
        read_bag(cut)
    assert bag_report.main(['--bag', str(cut), '--no-plots']) == 2
    err = capsys.readouterr().err
    assert 'truncated' in err and '--allow-truncated' in err and len(err.splitlines()) == 1
    part = read_bag(cut, allow_truncated=True)
    full = read_bag(path)
    assert part.truncated and 0 < len(part.messages['/joint_states']) < len(
        full.messages['/joint_states'])
    for topic, items in part.messages.items():  # what survives is a prefix, byte for byte
        assert [m.data for m in items] == [m.data for m in full.messages[topic][:len(items)]]
    (tmp_path / 'head.mcap').write_bytes(data[:20])
    with pytest.raises(BagError, match='truncated before its first topic'):
        read_bag(tmp_path / 'head.mcap')
    (tmp_path / 'text.mcap').write_text('not a bag')
    with pytest.raises(BagError, match='not an MCAP bag'):
        read_bag(tmp_path / 'text.mcap')


def _bag_with(path, topics):
    with BagWriter(path) as w:
        for topic, (type_name, messages) in topics.items():
            w.add_topic(topic, type_name)
            for k, m in enumerate(messages):
                w.write_message(topic, m, 1_000_000_000 + k)
    return path


def _refusal(path, capsys, *args):
    assert bag_report.main(['--bag', str(path), '--no-plots', *args]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    return err


def test_bags_lacking_what_the_metrics_need_are_refused(tmp_path, capsys):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    chatter = _bag_with(tmp_path / 'chatter.mcap',
                        {'/chatter': ('std_msgs/msg/String', [String(data='hi')])})
    assert "no /joint_states messages (topics: /chatter)" in _refusal(chatter, capsys)

    def states(**fields):
        out = []
        for k in range(3):
            m = JointState(name=list(schema.DEFAULT_JOINTS), **fields)
            m.header.stamp.nanosec = 10_000_000 * k
            out.append(m)
        return out
    full = dict(position=[0.0] * 3, velocity=[0.0] * 3, effort=[0.0] * 3)
    no_effort = _bag_with(tmp_path / 'no_effort.mcap', {'/joint_states': (
        'sensor_msgs/msg/JointState', states(position=[0.0] * 3, velocity=[0.0] * 3))})
    assert 'has no effort field' in _refusal(no_effort, capsys, '--reference', 'paper')
    no_status = _bag_with(tmp_path / 'no_status.mcap', {'/joint_states': (
        'sensor_msgs/msg/JointState', states(**full))})
    err = _refusal(no_status, capsys)
    assert 'no /cylarm_controller/status messages' in err and '--reference paper' in err
    assert bag_report.main(['--bag', str(no_status), '--no-plots', '--reference', 'paper']) == 0
    err = _refusal(no_status, capsys, '--reference', 'paper', '--joints', 'a', 'b', 'c')
    assert 'lacks joint(s) a, b, c' in err
    assert 'no such file' in _refusal(tmp_path / 'absent.mcap', capsys)


def test_schema_text_is_the_msg_file_then_each_dependency_once():
    from ament_index_python.packages import get_package_share_directory
    text = message_definition('diagnostic_msgs/msg/DiagnosticArray')
    share = lambda pkg, name: (Path(get_package_share_directory(pkg)) / 'msg'  # noqa: E731
                               / f'{name}.msg').read_text()
    parts = text.split('=' * 80 + '\n')
    assert parts[0] == share('diagnostic_msgs', 'DiagnosticArray') + '\n'
    heads = [p.split('\n', 1)[0] for p in parts[1:]]
    assert sorted(heads) == sorted({'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time',
                                    'MSG: diagnostic_msgs/DiagnosticStatus',
                                    'MSG: diagnostic_msgs/KeyValue'})
    for part in parts[1:]:
        head, body = part.split('\n', 1)
        pkg, name = head[len('MSG: '):].split('/')
        assert body.rstrip('\n') == share(pkg, name).rstrip('\n')


# ------------------------------------------------------------------ the recorder executable
def _record(*args, **kw):
    return subprocess.Popen([executable('cylarm_tuner', 'record'), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


@pytest.fixture(scope='module')
def realtime_sim(ros_domain):
    sim = subprocess.Popen([executable('cylarm_sim_node', 'sim_node'), '--ros-args',
                            '-p', 'mode:=realtime'],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    yield sim
    stop_processes([sim])


def _wait_for_messages(path, timeout=20.0):
    """Until the recorder has flushed at least one chunk of /joint_states into `path`."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if read_bag(path, allow_truncated=True).messages.get('/joint_states'):
                return True
        except BagError:
            pass
        time.sleep(0.2)
    return False


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM, None])
def test_recorder_closes_the_bag_on_ctrl_c_sigterm_and_duration(realtime_sim, tmp_path, sig):
    out = tmp_path / 'run.mcap'
    duration = () if sig else ('--duration', '3')
    p = _record('--out', str(out), '--topics', '/joint_states', '/diagnostics',
                '/robot_description', *duration)
    if sig:
        time.sleep(3.0)
        p.send_signal(sig)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 0, err
    msgs, header, summary, metadata = decoded(out)  # a seeking reader: footer and summary
    assert len(msgs['/joint_states']) > 20, err
    assert summary.statistics.message_count == sum(len(v) for v in msgs.values())
    assert [m.name for m in metadata] == ['rosbag2']
    # the latched /robot_description, published before the recorder started, is in the bag
    from cylarm_sim_node.robot_description import urdf_text
    assert [m.data for _, _, m in msgs['/robot_description']] == [urdf_text()]
    (channel,) = [c for c in summary.channels.values() if c.topic == '/robot_description']
    (qos,) = yaml.safe_load(channel.metadata['offered_qos_profiles'])
    assert qos['durability'] == 'transient_local' and qos['reliability'] == 'reliable'
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, _, m in
              msgs['/joint_states']]
    assert stamps == sorted(stamps)


def test_killed_recorder_loses_at_most_the_last_chunk(realtime_sim, tmp_path):
    out = tmp_path / 'killed.mcap'
    p = _record('--out', str(out), '--topics', '/joint_states')
    assert _wait_for_messages(out), 'no chunk written within 20 s'
    time.sleep(1.0)
    p.kill()
    p.communicate(timeout=10)
    with pytest.raises(BagError, match='truncated'):
        read_bag(out)
    kept = read_bag(out, allow_truncated=True).decode('/joint_states')
    stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for _, m in kept])
    # everything up to the last complete chunk, in order and without a gap
    assert len(stamps) > 10
    np.testing.assert_allclose(np.diff(stamps), 0.01, atol=1e-9)


def test_recorder_refuses_bad_options_before_starting(tmp_path):
    existing = tmp_path / 'there.mcap'
    existing.write_bytes(b'')
    cases = {
        ('--out', str(tmp_path / 'none' / 'x.mcap')): 'does not exist',
        ('--out', str(tmp_path / 'x.bag')): 'must end in .mcap',
        ('--out', str(tmp_path)): 'is a directory',
        ('--out', str(existing)): '--overwrite',
        ('--out', str(tmp_path / 'x.mcap'), '--duration', '0'): '--duration must be > 0',
        ('--out', str(tmp_path / 'x.mcap'), '--topics', 'joint_states'): 'absolute topic',
        ('--topics', '/a'): '--out',
        ('--out', str(tmp_path / 'x.mcap'), '--duration', 'soon'): "invalid float value: 'soon'",
    }
    for args, reason in cases.items():
        p = _record(*args)
        out, err = p.communicate(timeout=30)
        assert p.returncode == 2, (args, err)
        assert len(err.strip().splitlines()) == 1 and reason in err, (args, err)
    assert not (tmp_path / 'x.mcap').exists()


def test_a_live_parameter_set_shows_in_the_bag(realtime_sim, tmp_path, ros_context, executor):
    """Sets while the recorder runs are in the bag, in order: all of them once its
    subscription is matched (when exactly is up to discovery, so several are sent)."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    out = tmp_path / 'params.mcap'
    p = _record('--out', str(out), '--topics', '/parameter_events', '/joint_states')
    node = Node('setter', context=ros_context)
    executor.add_node(node)
    client = AsyncParameterClient(node, '/cylarm_sim')
    assert client.wait_for_services(timeout_sec=10.0)
    assert spin_until(executor, lambda: any(
        i.node_name == 'cylarm_record'
        for i in node.get_subscriptions_info_by_topic('/parameter_events')), timeout=20.0)
    sent = [2, 3] * 6
    for value in sent:
        spin_until(executor, lambda: False, timeout=0.5)
        res = spin_future(executor, client.set_parameters([Parameter('substeps', value=value)]))
        assert res.results[0].successful
    spin_until(executor, lambda: False, timeout=1.0)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 0, err
    msgs, _, _, _ = decoded(out)
    got = [c.value.integer_value for _, _, e in msgs.get('/parameter_events', [])
           if e.node == '/cylarm_sim' for c in e.changed_parameters if c.name == 'substeps']
    assert got and got == sent[len(sent) - len(got):], (got, err)
    assert len(got) >= len(sent) // 2, got  # matched within 3 s of the subscription appearing
