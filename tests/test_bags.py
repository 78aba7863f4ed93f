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

from conftest import (catches_sigterm, how_it_is, node_process, spin_future, spin_until,
                      stop_as_a_user_would)
from cylarm_controller_node import schema
from cylarm_tuner import bag_report
from cylarm_tuner import metrics as metrics_mod
from cylarm_tuner.bag import BagError, BagWriter, message_definition, read_bag
from cylarm_tuner.ros_episode import BAG_TOPICS, recording_metrics, run_ros_episode
from cylarm_tuner.ros_processes import executable, stop_processes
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
    assert js.count('\nMSG: std_msgs/Header\n') == 1
    assert js.count('\nMSG: builtin_interfaces/Time\n') == 1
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
    assert 'f_steady' in out and '300 of 301 states' in out
    for j in (1, 2, 3):
        assert (tmp_path / f'tracking_joint{j}.png').stat().st_size > 10_000
        assert (tmp_path / f'control_joint{j}.png').stat().st_size > 10_000


def test_report_options_with_bag_are_refused_with_one_line(episode, tmp_path, capsys):
    """report --bag parses its options once: one of the Monte Carlo report's is named."""
    _, path, _, _ = episode
    from cylarm_tuner import report
    with pytest.raises(SystemExit) as exc:
        report.main(['--bag', str(path), '--samples', '5', '--out-dir', str(tmp_path)])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count('\n') == 1, err
    assert '--samples: not an option of --bag' in err, err
    assert not any(tmp_path.iterdir())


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
            w.write_message('/cylarm_controller/status',
                            Float64MultiArray(layout=m.layout, data=m.data), t)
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


def test_a_write_that_fails_in_any_record_gives_a_bag_error_and_keeps_the_chunks(
        tmp_path, monkeypatch):
    """The file stops taking bytes (disk full, file size limit) when a new topic's schema
    completes a chunk, not a message: BagError, as for a message; the chunks written are read
    back, and nothing more is written."""
    import errno

    from std_msgs.msg import String

    from cylarm_tuner import bag as bag_mod
    path = tmp_path / 'full.mcap'
    w = BagWriter(path, chunk_size=1024)
    w.add_topic('/chatter', 'std_msgs/msg/String')
    for k in range(40):     # a few complete chunks, the last one open
        w.write_message('/chatter', String(data=f'message {k:04d}'), 1_000_000_000 + k)
    limit = path.stat().st_size
    real_write = bag_mod._WriteThrough.write

    def write_within_limit(self, data):
        if self.tell() + len(data) > limit:
            raise OSError(errno.EFBIG, 'File too large')
        return real_write(self, data)
    monkeypatch.setattr(bag_mod._WriteThrough, 'write', write_within_limit)
    with pytest.raises(BagError, match='File too large.*complete chunks are readable'):
        w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')   # a schema of > 1 KB
    with pytest.raises(BagError, match='not written after a failed write'):
        w.add_topic('/other', 'std_msgs/msg/String')
    with pytest.raises(BagError, match='not written after a failed write'):
        w.write_message('/chatter', String(data='late'), 2_000_000_000)
    w.close()
    kept = read_bag(path, allow_truncated=True)
    assert kept.truncated and 0 < len(kept.messages['/chatter']) < 40
    assert path.stat().st_size == limit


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
_STARTED = []  # the recorders a test started, killed at its end if still running


def _record(*args, **kw):
    p = subprocess.Popen([executable('cylarm_tuner', 'record'), *args],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)
    _STARTED.append(p)
    return p


@pytest.fixture(autouse=True)
def _no_recorder_left():
    """A recorder a failed test left running would stay in a ROS domain that the coordinator
    hands to the next run, and subscribe there (seen: strays of a run whose Ctrl-C did not reach
    them made another run's simulator step before its listener came)."""
    yield
    while _STARTED:
        p = _STARTED.pop()
        if p.poll() is None:
            p.kill()
            p.wait()


@pytest.fixture(scope='module')
def realtime_sim(ros_domain):
    sim = node_process('cylarm_sim_node', 'sim_node', '--ros-args', '-p', 'mode:=realtime')
    yield sim
    stop_processes([sim])


def _wait_for_messages(path, timeout=60.0):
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
        assert _wait_for_messages(out), 'no chunk written within 60 s'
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
    assert _wait_for_messages(out), 'no chunk written within 60 s'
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
        ('--out', str(tmp_path / 'x.mcap'), '--duration', '0'): '--duration must be a finite',
        ('--out', str(tmp_path / 'x.mcap'), '--duration', 'nan'): '--duration must be a finite',
        ('--out', str(tmp_path / '.mcap')): 'the file name is only the extension',
        # root may write to /proc by os.access, but nothing can be made there: the file is
        # created before the recording starts
        ('--out', '/proc/x.mcap'): '/proc/x.mcap: cannot be written',
        ('--out', str(tmp_path / 'x.mcap'), '--ros-args', '--log-level', 'loud'): 'log level',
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


def _own_lines(err: str) -> list[str]:
    """The recorder's own lines, without rclpy's log lines and Fast DDS's transport notes."""
    return [line for line in err.splitlines() if line.startswith('record:')
            or 'Traceback' in line or 'Error' in line and 'RTPS_' not in line]


@pytest.mark.parametrize('delay, sig', [(0.0, signal.SIGINT), (0.1, signal.SIGTERM),
                                        (0.3, signal.SIGINT), (0.7, signal.SIGTERM),
                                        (1.5, signal.SIGINT), (None, signal.SIGTERM)])
def test_recorder_stopped_at_any_moment_exits_0_with_one_line(realtime_sim, tmp_path, delay,
                                                               sig):
    """Ctrl-C (SIGINT to the process group) or SIGTERM while it imports, subscribes or records
    (None: once a chunk is in the file): status 0, one line, and a bag that is closed (read
    with its summary) whenever one was begun."""
    out = tmp_path / 'stopped.mcap'
    p = _record('--out', str(out), '--topics', '/joint_states', start_new_session=True)
    assert catches_sigterm(p.pid)
    if delay is None:
        assert _wait_for_messages(out), 'no chunk written within 60 s'
    else:
        time.sleep(delay)
    stop_as_a_user_would(p, sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    lines = _own_lines(err)
    assert len(lines) == 1 and lines[0].startswith('record: '), err
    if out.exists():
        bag = read_bag(out)  # not truncated: closed with its summary
        assert not bag.truncated
        assert f'{sum(len(v) for v in bag.messages.values())} messages' in lines[0], err
    if delay is None:
        assert bag.messages['/joint_states']


def test_a_full_disk_ends_the_recording_with_one_line_and_keeps_the_chunks(live_controller,
                                                                           tmp_path):
    """`ulimit -f` below what the run writes: the write that fails ends the recording with
    exit 1 and one line; the chunks written before it are read back."""
    import resource
    out = tmp_path / 'small.mcap'
    limit = 96 * 1024  # one and a half chunks
    p = _record('--out', str(out), '--duration', '60',
                preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit)))
    _, err = p.communicate(timeout=120)
    assert p.returncode == 1, err
    lines = _own_lines(err)
    assert len(lines) == 1 and 'File too large' in lines[0], err
    assert 'complete chunks are readable' in lines[0], err
    with pytest.raises(BagError, match='truncated'):
        read_bag(out)
    kept = read_bag(out, allow_truncated=True)
    assert kept.truncated and sum(len(v) for v in kept.messages.values()) > 50
    assert out.stat().st_size <= limit


def _substeps_in_bag(path, complete=True):
    """The values of /cylarm_sim's substeps changes on /parameter_events in the bag."""
    if complete:
        msgs = {t: [m for _, _, m in v] for t, v in decoded(path)[0].items()}
    else:
        try:
            msgs = {t: [m for _, m in read_bag(path, allow_truncated=True).decode(t)]
                    for t in ('/parameter_events',)}
        except (BagError, KeyError):
            return []
    return [c.value.integer_value for e in msgs.get('/parameter_events', [])
            if e.node == '/cylarm_sim' for c in e.changed_parameters if c.name == 'substeps']


def test_a_live_parameter_set_shows_in_the_bag(realtime_sim, tmp_path, ros_context, executor):
    """Sets while the recorder runs are in the bag, in order: from the moment its subscription
    is matched (up to discovery) every one. Sets are sent until one shows in a chunk of the
    bag, then six more, which must all be there."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    out = tmp_path / 'params.mcap'
    p = _record('--out', str(out), '--topics', '/parameter_events', '/joint_states')
    node = Node('setter', context=ros_context)
    executor.add_node(node)
    client = AsyncParameterClient(node, '/cylarm_sim')
    assert client.wait_for_services(timeout_sec=30.0)
    sent = []

    def one_set():
        sent.append(5 - sent[-1] if sent else 2)  # 2, 3, 2, ...: each one a change
        res = spin_future(executor, client.set_parameters(
            [Parameter('substeps', value=sent[-1])]), timeout=30.0)
        assert res.results[0].successful
        spin_until(executor, lambda: False, timeout=0.3)
    deadline = time.monotonic() + 90.0
    while not _substeps_in_bag(out, complete=False):
        assert time.monotonic() < deadline, 'no parameter change in the bag within 90 s'
        one_set()
    after = len(sent)
    for _ in range(6):
        one_set()
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 0, err
    got = _substeps_in_bag(out)
    assert got == sent[len(sent) - len(got):] and len(got) >= len(sent) - after + 1, (got, sent)


# ------------------------------------------------------------------ pairing by stamp
PERIOD_NS = 10_000_000
STATUS = '/cylarm_controller/status'


def _state(k, q, effort):
    from sensor_msgs.msg import JointState
    m = JointState(name=list(schema.DEFAULT_JOINTS), position=list(q), velocity=[0.0] * 3,
                   effort=list(effort))
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * PERIOD_NS, 10**9)
    return m


def _status(k, e, tag=True):
    """A status as msgs_docs/README.md describes it: rows x joints, the answered state's
    stamp in the label of the last dimension."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    dims = [MultiArrayDimension(label='quantity:e,e_dot,S,K_r,u_eq,u_r,u', size=7, stride=21),
            MultiArrayDimension(label='joint', size=3, stride=3)]
    if tag:
        dims.append(MultiArrayDimension(label=f'answers_stamp_ns={k * PERIOD_NS}', size=1,
                                        stride=1))
    msg = Float64MultiArray(data=list(e) + [0.0] * 18)
    msg.layout.dim = dims
    return msg


def _live_like_bag(path, states, statuses, q, effort, e, tag=True):
    """States k in `states` and statuses answering k in `statuses`, written interleaved in
    arrival order (each status a little after its state), as a recorder of a live run would."""
    from sensor_msgs.msg import JointState  # noqa: F401 (registers the type)
    with BagWriter(path) as w:
        w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        w.add_topic(STATUS, 'std_msgs/msg/Float64MultiArray')
        events = [(k * PERIOD_NS, 0, k) for k in states] + [(k * PERIOD_NS + 1, 1, k)
                                                           for k in statuses]
        for when, kind, k in sorted(events):
            if kind == 0:
                w.write_message('/joint_states', _state(k, q[k], effort[k]), 10**18 + when)
            else:
                w.write_message(STATUS, _status(k, e[k], tag), 10**18 + when)
    return path


def _arrays(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), 0.01 * rng.normal(size=(n, 3))


def test_states_and_statuses_recorded_from_different_moments_pair_by_stamp(tmp_path):
    """The status topic recorded from state 1207 on, the states from 1200 to 1499, the last
    statuses after the last state: e of state k is the status that answers k, whatever the
    counts; the states without an answer at either end are left out and said so."""
    q, effort, e = _arrays(1600)
    path = _live_like_bag(tmp_path / 'live.mcap', range(1200, 1500), range(1207, 1503),
                          q, effort, e)
    run = bag_report.load_run(path)
    np.testing.assert_array_equal(np.rint(run.t / 0.01), np.arange(1207, 1499))
    np.testing.assert_array_equal(run.e, e[1207:1499])
    np.testing.assert_array_equal(run.q, q[1207:1499])
    np.testing.assert_array_equal(run.u, effort[1208:1500])  # applied after each state
    assert run.recorded == 300 and run.dt == pytest.approx(0.01, abs=1e-15)
    (note,) = run.notes
    assert note.startswith('7 state(s) from t = 12.000 s') and 't = 12.070 s' in note
    # the states recorded after the last status: left out at the end
    path = _live_like_bag(tmp_path / 'late.mcap', range(1200, 1500), range(1190, 1480),
                          q, effort, e)
    run = bag_report.load_run(path)
    np.testing.assert_array_equal(np.rint(run.t / 0.01), np.arange(1200, 1480))
    np.testing.assert_array_equal(run.e, e[1200:1480])
    assert run.notes == ['19 state(s) after t = 14.800 s have no /cylarm_controller/status '
                         'answer in the bag (recorded after it): left out']


def test_states_without_an_answer_or_a_successor_inside_the_run_are_left_out(tmp_path,
                                                                              capsys):
    """A real-time controller that missed a period answers no state then; a bag that lost a
    state holds no effort for the period before it. Those states are left out of every sum,
    and said so; the metrics are those of the other states."""
    q, effort, e = _arrays(400)
    answers = [k for k in range(100, 300) if k not in (150, 151)]
    lost = _live_like_bag(tmp_path / 'lost.mcap', range(100, 300), answers, q, effort, e)
    run = bag_report.load_run(lost)
    keep = [k for k in range(100, 299) if k not in (150, 151)]
    np.testing.assert_array_equal(np.rint(run.t / 0.01), keep)
    np.testing.assert_array_equal(run.e, e[keep])
    np.testing.assert_array_equal(run.u, effort[[k + 1 for k in keep]])
    assert run.notes == ['2 state(s) inside the run have no /cylarm_controller/status answer '
                         'in the bag (t = 1.500, 1.510 s; not answered, or lost): left out']
    states = [k for k in range(100, 300) if k != 200]
    gap = _live_like_bag(tmp_path / 'gap.mcap', states, range(100, 300), q, effort, e)
    run = bag_report.load_run(gap)
    keep = [k for k in range(100, 299) if k not in (199, 200)]
    np.testing.assert_array_equal(np.rint(run.t / 0.01), keep)
    np.testing.assert_array_equal(run.u, effort[[k + 1 for k in keep]])
    (note,) = run.notes
    assert note.startswith('1 state(s) are not followed by the next state in the bag '
                           '(t = 1.990 s, then a step of 0.02 s'), note
    # the sums run over the states kept; the steady state still starts at its stamp
    m = bag_report.run_metrics(run, settle_time=1.5)
    want = metrics_mod.compute(e[keep], effort[[k + 1 for k in keep]], 0.01,
                               settle_time=0.0, effort_limit=np.inf)
    steady = [k for k in keep if k >= 150]
    assert float(m.cost) == pytest.approx(float(want.cost), rel=1e-12)
    assert float(m.cost_steady) == pytest.approx(
        np.sqrt(np.sum(e[steady] ** 2) * 0.01), rel=1e-12)
    assert bag_report.main(['--bag', str(gap), '--no-plots']) == 0
    out = capsys.readouterr().out
    assert '197 of 199 states from t = 1.000 s' in out and 'note: 1 state(s)' in out
    untagged = _live_like_bag(tmp_path / 'untagged.mcap', range(100, 300), range(100, 300),
                              q, effort, e, tag=False)
    err = _refusal(untagged, capsys)
    assert 'names no state it answers' in err and '--reference paper' in err


def test_the_papers_reference_runs_on_the_recorded_stamps(tmp_path, capsys):
    """A recording that starts at t = 12 s: q_d at each state is the reference at its stamp,
    not a reference restarted at the first recorded state; --reference-origin shifts it."""
    q, effort, e = _arrays(1600)
    path = _live_like_bag(tmp_path / 'paper.mcap', range(1200, 1500), [], q, effort, e)
    run = bag_report.load_run(path, reference='paper')
    ref = schema.reference_of(schema.defaults('ot2fsmc'))
    t = np.arange(1200, 1499) * 0.01
    np.testing.assert_allclose(run.e, ref(t)[0] - q[1200:1499], rtol=0, atol=1e-12)
    shifted = bag_report.load_run(path, reference='paper', origin=2.5)
    np.testing.assert_allclose(shifted.e, ref(t - 2.5)[0] - q[1200:1499], rtol=0, atol=1e-12)
    # the steady state starts at the stamp origin + settle time: all of this run, here
    m = bag_report.run_metrics(run)
    assert float(m.cost_steady) == pytest.approx(float(m.cost), rel=1e-12)
    assert float(m.cost_transient) == 0.0
    assert run.notes == []
    # a state the bag lost right after the first: the first has no applied effort, and the
    # note says why (not that it lacks a reference)
    gap = _live_like_bag(tmp_path / 'gap.mcap', [1200] + list(range(1202, 1500)), [],
                         q, effort, e)
    run = bag_report.load_run(gap, reference='paper')
    assert run.t[0] == pytest.approx(12.02) and len(run.notes) == 1
    assert run.notes[0].startswith('1 state(s) are not followed by the next state in the bag '
                                   '(t = 12.000 s, then a step of 0.02 s'), run.notes
    # from t = 12.00 s with the origin at 10 s: steady from t = 15 s, after the recording
    m = bag_report.run_metrics(bag_report.load_run(path, reference='paper', origin=10.0),
                               settle_time=5.0)
    assert float(m.cost_transient) == pytest.approx(float(m.cost), rel=1e-12)
    assert np.isnan(m.cost_steady)
    assert bag_report.main(['--bag', str(path), '--no-plots', '--reference', 'paper',
                            '--reference-origin', '10']) == 0
    out = capsys.readouterr().out
    assert '299 of 300 states from t = 12.000 s' in out and 'steady state from t = 15 s' in out
    row = out.splitlines()[-1].split()
    assert row[3] == 'n/a' and row[5] == 'n/a', out  # f_steady, max|e| ss: no steady state


def test_bad_bags_and_options_are_one_line_exit_2(tmp_path, capsys):
    from std_msgs.msg import String
    q, effort, e = _arrays(50)
    good = _live_like_bag(tmp_path / 'good.mcap', range(0, 50), range(0, 50), q, effort, e)
    string = _bag_with(tmp_path / 'string.mcap',
                       {'/joint_states': ('std_msgs/msg/String', [String(data='hi')])})
    assert ('/joint_states holds std_msgs/msg/String, expected sensor_msgs/msg/JointState'
            in _refusal(string, capsys))
    garbage = tmp_path / 'garbage.mcap'
    with BagWriter(garbage) as w:
        w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        w.write('/joint_states', b'\x00\x01\x00\x00garbage', 1)
    assert ('/joint_states message 0 (11 bytes) is not a valid sensor_msgs/msg/JointState'
            in _refusal(garbage, capsys))
    text = tmp_path / 'six.mcap'
    text.write_text('hello\n')
    assert 'is not an MCAP bag' in _refusal(text, capsys)
    assert 'is a directory, not a bag file' in _refusal(tmp_path, capsys)
    a_file = tmp_path / 'a_file'
    a_file.write_text('')
    for out_dir, reason in ((a_file, 'is a file, not a folder'),
                            ('/proc/x', 'cannot write there')):
        assert bag_report.main(['--bag', str(good), '--out-dir', str(out_dir)]) == 2
        out, err = capsys.readouterr()
        assert out == '' and len(err.strip().splitlines()) == 1 and reason in err, err
    for value in ('nan', 'inf', '-1', 'soon'):
        with pytest.raises(SystemExit) as exc:
            bag_report.main(['--bag', str(good), '--settle-time', value])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and '--settle-time' in err, err


def test_bag_report_into_a_closed_pipe_ends_quietly(tmp_path):
    q, effort, e = _arrays(50)
    good = _live_like_bag(tmp_path / 'good.mcap', range(0, 50), range(0, 50), q, effort, e)
    import sys
    p = subprocess.Popen([sys.executable, '-m', 'cylarm_tuner.bag_report', '--bag', str(good),
                          '--no-plots'], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()  # the reader (`| head`) is gone before the first line
    err = p.communicate(timeout=60)[1].decode()
    assert p.returncode == 128 + signal.SIGPIPE and 'Traceback' not in err, err


# ------------------------------------------------------------- a live run: record, then bag_report
LIVE_TOPICS = ('/joint_states', STATUS, '/effort_controller/commands')


@pytest.fixture(scope='module')
def live_controller(realtime_sim):
    """The controller on the real-time simulator: the README's recording recipe."""
    p = node_process('cylarm_controller_node', 'controller_node')
    yield p
    stop_processes([p])


class _Stream:
    """Every state and status of the live loop as this process receives them, by stamp; the
    status's stamp read from its layout as msgs_docs/README.md describes it."""

    def __init__(self, node):
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from cylarm_common.interface import RECORDING_QOS
        self.effort, self.errors = {}, {}
        node.create_subscription(JointState, '/joint_states', self._state, RECORDING_QOS)
        node.create_subscription(Float64MultiArray, STATUS, self._status, RECORDING_QOS)

    def _state(self, m):
        ns = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        self.effort.setdefault(ns, np.array(m.effort))

    def _status(self, m):
        label = m.layout.dim[2].label
        assert label.startswith('answers_stamp_ns='), label
        self.errors.setdefault(int(label.split('=')[1]), np.array(m.data[:3]))


def _paired_in_bag(path):
    """Stamps of the bag's states that have a status in the bag and the next state (one
    period on) after them, read with the independent reader."""
    msgs = decoded(path)[0]
    states = []
    for _, _, m in msgs.get('/joint_states', []):
        ns = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        if not states or ns > states[-1]:
            states.append(ns)
    answered = {int(m.layout.dim[2].label.split('=')[1]) for _, _, m in msgs.get(STATUS, [])}
    return [ns for ns, after in zip(states, states[1:])
            if ns in answered and after - ns < 1.5 * PERIOD_NS]


def _spin_until_in_bag(executor, path, topics, timeout=60.0, least=1):
    """Spin until the recorder has flushed `least` messages of every one of `topics`."""
    last = [0.0]

    def flushed():
        if time.monotonic() - last[0] < 0.2:
            return False
        last[0] = time.monotonic()
        try:
            msgs = read_bag(path, allow_truncated=True).messages
        except BagError:
            return False
        return all(len(msgs.get(t, ())) >= least for t in topics)
    return spin_until(executor, flushed, timeout=timeout)


def test_record_then_bag_report_gives_the_metrics_of_the_live_run(
        realtime_sim, live_controller, ros_context, executor, tmp_path):
    """10 recordings started at random moments of a running loop (half stopped by --duration,
    half by Ctrl-C at a random moment): each of the 10 reports the metrics of the status stream
    for exactly the recorded states that have their answer in the bag."""
    from rclpy.node import Node

    from cylarm_tuner.episode import episode_metrics
    node = Node('live_check', context=ros_context)
    executor.add_node(node)
    stream = _Stream(node)
    assert spin_until(executor, lambda: min(len(stream.errors), len(stream.effort)) > 20,
                      timeout=60.0), (
        f'the controller does not answer the simulator: {len(stream.effort)} states and '
        f'{len(stream.errors)} statuses in 60 s\nsimulator: {how_it_is(realtime_sim)}\n'
        f'controller: {how_it_is(live_controller)}')
    rng = np.random.default_rng(22)

    def check(i, path):
        """Bag i against the status stream this process heard."""
        run = bag_report.load_run(path)
        stamps = np.rint(run.t * 1e9).astype(np.int64).tolist()
        # >= 10 of the 100-200 periods: a bag with something in it, not a rate (a loaded machine
        # steps the real-time simulator late, and late states do not pair)
        assert stamps == _paired_in_bag(path) and len(stamps) >= 10, (i, len(stamps))
        # The bag holds the state after its last paired one, so the recorder had it; this
        # process's subscriptions take what they get only while the executor spins here.
        assert spin_until(executor, lambda: max(stream.effort) > stamps[-1]
                          and all(s in stream.errors for s in stamps), timeout=60.0), \
            f'run {i}: states or statuses of the bag never reached this process'
        ordered = sorted(stream.effort)
        after = {s: ordered[ordered.index(s) + 1] for s in stamps}  # the state that follows
        e = np.array([stream.errors[s] for s in stamps])
        u = np.array([stream.effort[after[s]] for s in stamps])
        np.testing.assert_array_equal(run.e, e, err_msg=f'run {i}')
        np.testing.assert_array_equal(run.u, u, err_msg=f'run {i}')
        ctrl = schema.controller_params(schema.defaults(run.variant))
        want = episode_metrics(e, u, ctrl, Scenario(dt=run.dt, settle_time=0.0)).as_dict()
        got = bag_report.run_metrics(run, settle_time=0.0).as_dict()
        for name in want:
            np.testing.assert_allclose(got[name], want[name], rtol=1e-12, atol=1e-15,
                                       err_msg=f'run {i}: {name}')

    # Two recordings at a time, started at random moments 0-0.5 s apart: recorder i by
    # --duration, recorder i + 1 by Ctrl-C at a random moment once its bag has a chunk (each
    # recorder process takes ~3 s to start and discover; in pairs the 10 take half as long).
    for i in range(0, 10, 2):
        spin_until(executor, lambda: False, timeout=float(rng.uniform(0.0, 0.5)))
        timed = _record('--out', str(tmp_path / f'live{i}.mcap'), '--topics', *LIVE_TOPICS,
                        '--duration', f'{rng.uniform(1.0, 1.5):.2f}')
        spin_until(executor, lambda: False, timeout=float(rng.uniform(0.0, 0.5)))
        path = tmp_path / f'live{i + 1}.mcap'
        stopped = _record('--out', str(path), '--topics', *LIVE_TOPICS)
        assert _spin_until_in_bag(executor, path, LIVE_TOPICS[:2], least=50), \
            f'run {i + 1}: no chunk with 50 states and statuses'
        spin_until(executor, lambda: False, timeout=float(rng.uniform(0.0, 0.5)))
        stopped.send_signal(signal.SIGINT)
        for k, p in ((i, timed), (i + 1, stopped)):
            assert spin_until(executor, lambda: p.poll() is not None, timeout=60.0), f'run {k}'
            err = p.communicate(timeout=10)[1]
            assert p.returncode == 0, err
            check(k, tmp_path / f'live{k}.mcap')


def test_non_finite_values_in_a_bag_are_named_not_reported_as_nan(tmp_path, capsys):
    q, effort, e = _arrays(50)
    q[20, 1] = np.nan
    path = _live_like_bag(tmp_path / 'nan.mcap', range(0, 50), range(0, 50), q, effort, e)
    err = _refusal(path, capsys)
    assert 'non-finite position, effort or e at 1 state(s) (t = 0.200 s)' in err, err


def test_a_duration_with_no_message_at_all_still_ends(tmp_path, monkeypatch):
    """Nothing published on the named topic: --duration counts from START_LIMIT after the
    start, so the recorder ends and says so (it waited for a first message forever)."""
    from cylarm_tuner.tools import record
    monkeypatch.setattr(record, 'START_LIMIT', 0.5)
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    out = tmp_path / 'nothing.mcap'
    try:
        start = time.monotonic()
        assert record.main(['--out', str(out), '--topics', '/nobody_publishes_this',
                            '--duration', '0.2']) == 0
        assert time.monotonic() - start < 30.0
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)
    bag = read_bag(out)
    assert bag.messages == {} and not bag.truncated
