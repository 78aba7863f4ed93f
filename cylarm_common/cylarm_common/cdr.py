"""The loop's two messages as serialized bytes, without building rclpy message objects.

rclpy converts every message it takes or publishes between Python objects and C structs, and
for a JointState that conversion costs more than the control update (docs/design.md §8).
The loop threads therefore take and publish serialized messages and
read or write here the fields the loop uses: JointState (stamp, names, position, velocity,
effort) and Float64MultiArray (the first dimension's label, which carries the lock-step tag, and
data).

The bytes are plain little-endian CDR (XCDR1), as rmw serializes ROS 2 messages: a 4-byte
encapsulation header, then each field in order, a primitive aligned to its own size counted
from the end of the header, a string as uint32 length (with its NUL) + bytes + NUL, a sequence
as uint32 count + elements. Readers return None for anything they do not recognise (big-endian
data, a length past the end, an empty sequence): the caller then deserializes with rclpy, so a
well-formed message from any publisher is read correctly either way. tests/test_cdr.py holds
every writer and reader to rclpy.serialization.
"""
from __future__ import annotations

import struct

import numpy as np

_HEADER_LE = b'\x00\x01\x00\x00'  # CDR, little endian, no options
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iII')   # sec, nanosec, frame_id length
_SEC_NANOSEC = struct.Struct('<iI')
_F64 = np.dtype('<f8')


def _pad(off: int, size: int) -> int:
    """Bytes of padding before a primitive of `size` at buffer offset `off` (the alignment
    counts from the end of the 4-byte encapsulation header)."""
    return -(off - 4) % size


def _string(text: str, off: int) -> tuple[bytes, int]:
    """A CDR string at buffer offset `off` (aligned already): its bytes and the next offset."""
    raw = text.encode() + b'\x00'
    return _U32.pack(len(raw)) + raw, off + 4 + len(raw)


class JointStateWriter:
    """Serialized JointState with fixed joint names and an empty frame_id, three values per
    array: one precompiled struct, so a state costs one `pack`."""

    def __init__(self, names):
        self.names = tuple(names)
        off = 20   # header, stamp, frame_id '' (length 1, its NUL), padding to 4
        names_cdr = [_U32.pack(len(self.names))]
        off += 4
        for name in self.names:   # each string starts 4-aligned: pad after the one before
            raw, off = _string(name, off)
            names_cdr.append(raw + b'\x00' * _pad(off, 4))
            off += _pad(off, 4)
        self._names = b''.join(names_cdr)
        fmt = [f'<4siII c3x{len(self._names)}s']
        n = len(self.names)
        for _ in range(3):   # position, velocity, effort: count, padding to 8, values
            off += 4
            fmt.append(f'I{_pad(off, 8)}x{n}d')
            off += _pad(off, 8) + 8 * n
            fmt.append(f'{_pad(off, 4)}x')
            off += _pad(off, 4)
        self._struct = struct.Struct(''.join(fmt))

    def pack(self, stamp_ns: int, position, velocity, effort) -> bytes:
        n = len(self.names)
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        return self._struct.pack(_HEADER_LE, sec, nanosec, 1, b'\x00', self._names,
                                 n, *position, n, *velocity, n, *effort)


def read_joint_state(buf: bytes):
    """(stamp_ns, names, position, velocity) of a serialized JointState, or None.

    position and velocity are read-only float64 views into `buf`; effort is not read.
    """
    read = _parse_joint_state(buf, 2)
    return None if read is None else read[0]


def read_joint_state_full(buf: bytes):
    """(stamp_ns, names, position, velocity, effort) of a serialized JointState, or None
    (read-only float64 views into `buf`, as read_joint_state)."""
    read = _parse_joint_state(buf, 3)
    return None if read is None else read[0]


class JointStateReader:
    """read_joint_state for the messages of one subscription. A publisher's states differ in
    their stamp and values only, so the layout of the last one is kept: a message of the same
    length whose bytes from the frame_id to the first position and from the velocity count to
    the first velocity equal the last one's is read from the same offsets, without parsing the
    names again."""

    def __init__(self):
        self._layout = None   # (length, header, position at, prefix, velocity count at, its bytes)

    def read(self, buf: bytes):
        lay = self._layout
        if (lay is not None and len(buf) == lay[0] and buf[:4] == lay[1]
                and buf[12:lay[2]] == lay[3] and buf[lay[4]:lay[4] + len(lay[5])] == lay[5]):
            sec, nanosec = _SEC_NANOSEC.unpack_from(buf, 4)
            n = lay[6]
            return (sec * 1_000_000_000 + nanosec, lay[7], np.frombuffer(buf, _F64, n, lay[2]),
                    np.frombuffer(buf, _F64, n, lay[4] + len(lay[5])))
        read = _parse_joint_state(buf, 2)
        if read is None:
            self._layout = None
            return None
        state, position_at, velocity_count_at, velocity_at = read
        self._layout = (len(buf), buf[:4], position_at, buf[12:position_at], velocity_count_at,
                        buf[velocity_count_at:velocity_at], len(state[2]), state[1])
        return state


def _parse_joint_state(buf: bytes, n_arrays: int):
    """(read_joint_state's tuple, or read_joint_state_full's with n_arrays 3; offset of the first
    position, of the velocity count, of the first velocity), or None."""
    if len(buf) < 20 or buf[:2] != _HEADER_LE[:2]:
        return None
    try:
        sec, nanosec, length = _STAMP.unpack_from(buf, 4)
        off = 16 + length
        off += _pad(off, 4)
        (count,) = _U32.unpack_from(buf, off)
        off += 4
        names = []
        for _ in range(count):
            off += _pad(off, 4)
            (length,) = _U32.unpack_from(buf, off)
            if length == 0 or off + 4 + length > len(buf):
                return None
            names.append(buf[off + 4:off + 3 + length].decode())
            off += 4 + length
        arrays, offsets = [], []
        for _ in range(n_arrays):   # position, velocity(, effort)
            off += _pad(off, 4)
            count_at = off
            (n,) = _U32.unpack_from(buf, off)
            off += 4
            if n == 0:
                return None   # the alignment of an empty sequence is the rmw's business
            off += _pad(off, 8)
            if off + 8 * n > len(buf):
                return None
            arrays.append(np.frombuffer(buf, _F64, n, off))
            offsets += [count_at, off]
            off += 8 * n
    except (struct.error, UnicodeDecodeError):
        return None
    return (sec * 1_000_000_000 + nanosec, names, *arrays), offsets[1], offsets[2], offsets[3]


class CommandWriter:
    """command() with one precompiled struct per label length and data length, so a command
    costs one `pack` (the lock-step tag's length changes once in a long while)."""

    def __init__(self):
        self._structs = {}

    def pack(self, label: str, data) -> bytes:
        raw, n = label.encode(), len(data)
        packer = self._structs.get((len(raw), n))
        if packer is None:
            off = 8 + 4 + len(raw) + 1             # after the dimension count and the label
            pad = _pad(off, 4)
            pad8 = _pad(off + pad + 12 + 4, 8)     # size, stride, data_offset, data count
            packer = self._structs[len(raw), n] = struct.Struct(
                f'<4sII{len(raw) + 1}s{pad}xIIII{pad8}x{n}d')
        return packer.pack(_HEADER_LE, 1, len(raw) + 1, raw, n, n, 0, n, *data)


def command(label: str, data) -> bytes:
    """A serialized Float64MultiArray: one dimension (`label`, size and stride len(data)),
    data_offset 0, `data`."""
    n = len(data)
    raw, off = _string(label, 8)
    parts = [_HEADER_LE, _U32.pack(1), raw]
    pad = _pad(off, 4)
    parts.append(b'\x00' * pad + struct.pack('<III', n, n, 0))   # size, stride, data_offset
    off += pad + 12
    pad = _pad(off + 4, 8)
    parts.append(struct.pack(f'<I{pad}x{n}d', n, *data))
    return b''.join(parts)


def read_command(buf: bytes):
    """(label of the first dimension or None, data) of a serialized Float64MultiArray, or None.

    data is a read-only float64 view into `buf` (length 0 for an empty array).
    """
    if len(buf) < 12 or buf[:2] != _HEADER_LE[:2]:
        return None
    try:
        (dims,) = _U32.unpack_from(buf, 4)
        off = 8
        label = None
        for i in range(dims):
            off += _pad(off, 4)
            (length,) = _U32.unpack_from(buf, off)
            if length == 0 or off + 4 + length > len(buf):
                return None
            if i == 0:
                label = buf[off + 4:off + 3 + length].decode()
            off += 4 + length
            off += _pad(off, 4) + 8   # size, stride
        off += _pad(off, 4) + 4       # data_offset
        (n,) = _U32.unpack_from(buf, off)
        off += 4
        if n == 0:
            return label, np.empty(0)
        off += _pad(off, 8)
        if off + 8 * n > len(buf):
            return None
        return label, np.frombuffer(buf, _F64, n, off)
    except (struct.error, UnicodeDecodeError):
        return None
