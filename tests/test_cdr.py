"""cdr.py against rclpy.serialization: what the writers produce rclpy reads back as the intended
message; what the readers return from rclpy's bytes equals rclpy's own reading; no input, cut
short or garbled, makes a reader raise or return a value the message does not hold."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip('rclpy')

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension  # noqa: E402

from cylarm_common import cdr  # noqa: E402

NAMES = [('joint1', 'joint2', 'joint3'), ('a', 'bb', 'ccc'), ('θ1', 'l_c2', 'l_c3'),
         ('x' * 17, '', 'yz')]


def _name(rng) -> str:
    return ''.join(rng.choice(list('abcxyz_0123θ'), size=rng.integers(0, 12)))


def _joint_state(rng, n: int, m: int | None = None) -> JointState:
    m = n if m is None else m
    msg = JointState(name=[_name(rng) for _ in range(n)],
                     position=rng.normal(size=m).tolist(), velocity=rng.normal(size=m).tolist(),
                     effort=rng.normal(size=rng.integers(0, 4)).tolist())
    msg.header.stamp.sec = int(rng.integers(-2**31, 2**31))
    msg.header.stamp.nanosec = int(rng.integers(0, 10**9))
    msg.header.frame_id = _name(rng)
    return msg


def _command(rng, labels, n: int) -> Float64MultiArray:
    msg = Float64MultiArray(data=rng.normal(size=n).tolist())
    msg.layout.dim = [MultiArrayDimension(label=lb, size=int(rng.integers(0, 9)),
                                          stride=int(rng.integers(0, 9))) for lb in labels]
    msg.layout.data_offset = int(rng.integers(0, 5))
    return msg


@pytest.mark.parametrize('names', NAMES)
def test_joint_state_writer_is_read_back_by_rclpy(names):
    rng = np.random.default_rng(len(''.join(names)))
    writer = cdr.JointStateWriter(names)
    for _ in range(50):
        ns = int(rng.integers(0, 2**31 * 10**9))  # sec is an int32
        q, qd, tau = (rng.normal(size=3) * 10.0 ** rng.integers(-300, 300, 3) for _ in range(3))
        msg = deserialize_message(writer.pack(ns, q, qd, tau), JointState)
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == ns
        assert msg.header.frame_id == '' and list(msg.name) == list(names)
        for got, want in ((msg.position, q), (msg.velocity, qd), (msg.effort, tau)):
            np.testing.assert_array_equal(np.array(got), want)
    packed = writer.pack(5, [np.nan, np.inf, -0.0], [0.0] * 3, [0.0] * 3)
    got = np.array(deserialize_message(packed, JointState).position)
    assert np.isnan(got[0]) and got[1] == np.inf and np.signbit(got[2])


def test_read_joint_state_equals_rclpy_reading():
    rng = np.random.default_rng(3)
    for trial in range(300):
        n = int(rng.integers(1, 6))
        msg = _joint_state(rng, n, m=n if trial % 3 else int(rng.integers(1, 6)))
        got = cdr.read_joint_state(serialize_message(msg))
        assert got is not None
        ns, names, position, velocity = got
        assert ns == msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        assert names == list(msg.name)
        np.testing.assert_array_equal(position, np.array(msg.position))
        np.testing.assert_array_equal(velocity, np.array(msg.velocity))
        full = cdr.read_joint_state_full(serialize_message(msg))
        if len(msg.effort) == 0:
            assert full is None   # an empty effort: rclpy's reading, as for the others
            continue
        assert full[0] == ns and full[1] == names
        np.testing.assert_array_equal(full[4], np.array(msg.effort))


def test_reader_of_a_subscription_equals_read_joint_state():
    """JointStateReader keeps the last layout: states of one publisher (new stamps and values)
    take its shortcut, a change of names, frame_id, lengths or garbled bytes the full parse;
    either way the result is read_joint_state's."""
    rng = np.random.default_rng(8)
    reader = cdr.JointStateReader()
    writer = cdr.JointStateWriter(('joint1', 'joint2', 'joint3'))
    messages = []
    for k in range(200):
        if k % 7 == 3:    # another publisher, another layout
            messages.append(serialize_message(_joint_state(rng, int(rng.integers(1, 5)))))
        else:
            q, qd = rng.normal(size=3), rng.normal(size=3)
            messages.append(writer.pack(int(rng.integers(0, 2**40)), q, qd, np.zeros(3)))
        if k % 11 == 5:   # the last message garbled
            garbled = bytearray(messages[-1])
            garbled[int(rng.integers(0, len(garbled)))] = int(rng.integers(0, 256))
            messages.append(bytes(garbled))
    for data in messages:
        got, want = reader.read(data), cdr.read_joint_state(data)
        if want is None:
            assert got is None
        else:
            assert got[0] == want[0] and got[1] == want[1]
            np.testing.assert_array_equal(got[2], want[2])
            np.testing.assert_array_equal(got[3], want[3])


def test_read_joint_state_leaves_empty_sequences_to_rclpy():
    rng = np.random.default_rng(4)
    for msg in (JointState(), _joint_state(rng, 3, 0),
                JointState(name=['a'], position=[1.0], velocity=[])):
        assert cdr.read_joint_state(serialize_message(msg)) is None


def test_command_writer_is_read_back_by_rclpy():
    rng = np.random.default_rng(5)
    for label in ('', 'a', 'abc', 'abcd', 'answers_stamp_ns=0', 'answers_stamp_ns=10000000',
                  'answers_stamp_ns=' + '9' * 19, 'ünïcode'):
        for n in (0, 1, 3, 7):
            data = rng.normal(size=n)
            msg = deserialize_message(cdr.command(label, data), Float64MultiArray)
            assert [d.label for d in msg.layout.dim] == [label]
            assert (msg.layout.dim[0].size, msg.layout.dim[0].stride) == (n, n)
            assert msg.layout.data_offset == 0
            np.testing.assert_array_equal(np.array(msg.data), data)


def test_command_writer_packs_what_command_does():
    rng = np.random.default_rng(9)
    writer = cdr.CommandWriter()
    for _ in range(3):     # each struct made, then reused
        for label in ('', 'a', 'abcd', 'answers_stamp_ns=10000000', 'ünïcode',
                      'answers_stamp_ns=' + '9' * 19):
            for n in (0, 1, 3, 7):
                data = rng.normal(size=n)
                assert writer.pack(label, data) == cdr.command(label, data)


def test_read_command_equals_rclpy_reading():
    rng = np.random.default_rng(6)
    for _ in range(300):
        labels = [_name(rng) for _ in range(rng.integers(0, 4))]
        msg = _command(rng, labels, int(rng.integers(0, 6)))
        got = cdr.read_command(serialize_message(msg))
        assert got is not None
        label, data = got
        assert label == (labels[0] if labels else None)
        np.testing.assert_array_equal(data, np.array(msg.data))


@pytest.mark.parametrize('kind', ['state', 'command'])
def test_cut_or_garbled_bytes_never_raise_nor_invent_values(kind):
    """Every prefix of a message and 2000 random corruptions: None, or the fields the reader
    read, equal to the original's where those bytes are intact."""
    rng = np.random.default_rng(7)
    if kind == 'state':
        msg = _joint_state(rng, 3)
        read = cdr.read_joint_state
        want = (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                list(msg.name), list(msg.position), list(msg.velocity))
    else:
        msg = _command(rng, ['answers_stamp_ns=1234', 'joint'], 3)
        read = cdr.read_command
        want = ('answers_stamp_ns=1234', list(msg.data))
    data = serialize_message(msg)
    for cut in range(len(data)):
        got = read(data[:cut])
        if got is not None:   # only a cut in the fields the reader does not look at
            assert [list(x) if isinstance(x, np.ndarray) else x for x in got] == list(want)
    for _ in range(2000):
        garbled = bytearray(data)
        for i in rng.integers(0, len(data), rng.integers(1, 4)):
            garbled[i] = int(rng.integers(0, 256))
        read(bytes(garbled))   # must not raise
    assert read(b'') is None and read(b'\x00\x00\x00\x00' + data[4:]) is None  # big endian
