"""MCAP bags as rosbag2 writes them by default in Jazzy, and reading them back.

Layout (what `ros2 bag info`, `ros2 bag play`, Foxglove and PlotJuggler read):

- header profile ``ros2``; chunked, uncompressed (rosbag2's default storage options);
- one schema per message type, encoding ``ros2msg``, named ``pkg/msg/Type``, whose data is the
  .msg text followed by each dependency's text after a line of 80 ``=`` and ``MSG: pkg/Type``
  (the .msg files come from <prefix>/share/<pkg>/msg/ of the installed interface packages);
- one channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles`` (YAML list
  of the publishers' QoS) and ``topic_type_hash`` (RIHS01_...);
- messages: CDR bytes as rclpy serialises them, log time = arrival time (ns since the epoch);
- at close, a metadata record named ``rosbag2`` whose ``serialized_metadata`` is the YAML of the
  bag's metadata (version 9: duration, starting time, per-topic counts and QoS, ros_distro).

The writer flushes every finished chunk to the OS, so a killed process loses at most the chunk
in progress: `read_bag` reads such a file up to its last complete record if asked to.
"""
from __future__ import annotations

import os
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from cylarm_common.prefix import include_own_prefix

ROS_DISTRO = 'jazzy'
CHUNK_SIZE = 64 * 1024  # bytes: a killed recorder loses at most this much
PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
              'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}
SEPARATOR = '=' * 80 + '\n'
BAG_METADATA_VERSION = 9


class BagError(Exception):
    """A bag that cannot be written or read as asked; the message says why."""


MAGIC = b'\x89MCAP0\r\n'  # the first (and last) 8 bytes of every MCAP file


def full_type_name(type_name: str) -> str:
    """'pkg/msg/Type' for 'pkg/Type' or 'pkg/msg/Type' (bags and graphs use either form)."""
    parts = type_name.split('/')
    return f'{parts[0]}/msg/{parts[-1]}' if len(parts) == 2 else type_name


# ------------------------------------------------------------------ schemas
def _msg_text(type_name: str) -> tuple[str, str]:
    """(package, .msg text) of 'pkg/msg/Type' or 'pkg/Type' from the installed share folder."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    include_own_prefix()
    parts = type_name.split('/')
    package, name = parts[0], parts[-1]
    try:
        path = Path(get_package_share_directory(package)) / 'msg' / f'{name}.msg'
        return package, path.read_text()
    except (PackageNotFoundError, OSError) as exc:
        raise BagError(f'no message definition for {type_name}: {exc}') from None


def _dependencies(text: str, package: str) -> list[str]:
    """The non-primitive field types of a .msg text, as 'pkg/Type', sorted."""
    deps = set()
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        ftype = re.split(r'[\[<\s]', line, maxsplit=1)[0]
        if ftype in PRIMITIVES or '=' in line.split(None, 1)[0]:
            continue
        deps.add(ftype if '/' in ftype else f'{package}/{ftype}')
    return sorted(deps)


def message_definition(type_name: str) -> str:
    """The ros2msg schema text of `type_name`: its .msg text, then each dependency once."""
    seen = set()

    def full(t: str) -> str:
        package, text = _msg_text(t)
        for dep in _dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                text += '\n' + SEPARATOR + f'MSG: {dep}\n' + full(dep)
        return text

    return full(type_name)


def message_class(type_name: str):
    """The Python class of 'pkg/msg/Type' (or 'pkg/Type')."""
    import importlib
    parts = type_name.split('/')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.msg'), parts[-1])
    except (ImportError, AttributeError) as exc:
        raise BagError(f'message type {type_name} is not installed ({exc})') from None


# ------------------------------------------------------------------ QoS as rosbag2 stores it
def _duration(d) -> dict:
    ns = int(d.nanoseconds)
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def qos_dict(q) -> dict:
    """One rclpy QoSProfile as rosbag2 (metadata version 9) writes it."""
    return {
        'history': q.history.name.lower(), 'depth': int(q.depth),
        'reliability': q.reliability.name.lower(), 'durability': q.durability.name.lower(),
        'deadline': _duration(q.deadline), 'lifespan': _duration(q.lifespan),
        'liveliness': q.liveliness.name.lower(),
        'liveliness_lease_duration': _duration(q.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(q.avoid_ros_namespace_conventions),
    }


def _dump(value) -> str:
    return yaml.safe_dump(value, sort_keys=False, default_flow_style=False)


# ------------------------------------------------------------------ writing
@dataclass
class _Topic:
    name: str
    type: str
    channel_id: int
    qos: list
    type_hash: str
    count: int = 0


class _WriteThrough:
    """A file the mcap writer does not buffer: each finished chunk reaches the OS at once, so
    it survives a killed process (the writer would wrap a raw file in a BufferedWriter)."""

    def __init__(self, raw):
        self._raw = raw

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            view = view[self._raw.write(view):]
        return len(data)

    def tell(self) -> int:
        return self._raw.tell()

    def flush(self):
        pass


class BagWriter:
    """An MCAP file open for writing; `close` (or the with block) finishes it."""

    def __init__(self, path, custom_data: dict | None = None, chunk_size: int = CHUNK_SIZE):
        from mcap.writer import CompressionType, Writer
        self.path = Path(path)
        check_output(self.path)
        try:  # the real test of the folder: os.access says yes to root where nothing can be made
            self._file = open(self.path, 'wb', buffering=0)
        except OSError as exc:
            raise BagError(f'{self.path}: cannot be written ({exc.strerror or exc})') from None
        self._failed = False
        self._writer = Writer(_WriteThrough(self._file), chunk_size=chunk_size,
                              compression=CompressionType.NONE)
        from importlib.metadata import version
        self._writer.start(profile='ros2', library=f'cylarm_tuner; mcap {version("mcap")}')
        self._schemas: dict[str, int] = {}
        self.topics: dict[str, _Topic] = {}
        self.custom_data = dict(custom_data or {})
        self._first = self._last = None
        self._closed = False

    def add_topic(self, topic: str, type_name: str, qos_profiles=(), type_hash: str = ''):
        """A channel for `topic` (once): `qos_profiles` are the publishers' rclpy QoSProfiles."""
        if topic in self.topics:
            return
        if self._failed:
            raise BagError(f'{self.path}: not written after a failed write')
        qos = [qos_dict(q) for q in qos_profiles]
        try:  # a schema or channel record can complete a chunk, which is then written
            if type_name not in self._schemas:
                self._schemas[type_name] = self._writer.register_schema(
                    type_name, 'ros2msg', message_definition(type_name).encode())
            cid = self._writer.register_channel(
                topic, 'cdr', self._schemas[type_name],
                {'offered_qos_profiles': _dump(qos) if qos else '', 'topic_type_hash': type_hash})
        except OSError as exc:
            raise self._failure(exc) from None
        self.topics[topic] = _Topic(topic, type_name, cid, qos, type_hash)

    def _failure(self, exc: OSError) -> BagError:
        """A write that failed (disk full, file size limit): the file is left as it is, so
        its complete chunks stay readable, and nothing more is written to it."""
        self._failed = True
        return BagError(f'writing {self.path} failed ({exc.strerror or exc}); its complete '
                        'chunks are readable (bag_report --allow-truncated, or `mcap recover`)')

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None):
        """One CDR-serialised message on a topic added before (BagError if the file cannot
        take it)."""
        t = self.topics[topic]
        if self._failed:
            raise BagError(f'{self.path}: not written after a failed write')
        try:
            self._writer.add_message(t.channel_id, log_time=log_time_ns, data=data,
                                     publish_time=log_time_ns if publish_time_ns is None
                                     else publish_time_ns, sequence=t.count)
        except OSError as exc:
            raise self._failure(exc) from None
        t.count += 1
        self._first = log_time_ns if self._first is None else min(self._first, log_time_ns)
        self._last = log_time_ns if self._last is None else max(self._last, log_time_ns)

    def write_message(self, topic: str, msg, log_time_ns: int):
        from rclpy.serialization import serialize_message
        self.write(topic, serialize_message(msg), log_time_ns)

    def metadata(self) -> dict:
        """The bag's metadata as rosbag2 serialises it (version 9)."""
        start = self._first or 0
        duration = (self._last or 0) - start
        count = sum(t.count for t in self.topics.values())
        topics = [{'topic_metadata': {'name': t.name, 'type': t.type,
                                      'serialization_format': 'cdr',
                                      'offered_qos_profiles': t.qos,
                                      'type_description_hash': t.type_hash},
                   'message_count': t.count} for t in self.topics.values()]
        return {
            'version': BAG_METADATA_VERSION, 'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count, 'topics_with_message_count': topics,
            'compression_format': '', 'compression_mode': '',
            'relative_file_paths': [self.path.name],
            'files': [{'path': self.path.name,
                       'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': count}],
            'custom_data': {str(k): str(v) for k, v in self.custom_data.items()},
            'ros_distro': os.environ.get('ROS_DISTRO', ROS_DISTRO),
        }

    def close(self):
        """Finish the file (summary, footer). After a failed write, or if finishing fails, the
        file is only closed and BagError says so; the complete chunks stay readable."""
        if self._closed:
            return
        self._closed = True
        try:
            if not self._failed:
                self._writer.add_metadata('rosbag2',
                                          {'serialized_metadata': _dump(self.metadata())})
                self._writer.finish()
        except OSError as exc:
            raise self._failure(exc) from None
        finally:
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def check_output(path: Path):
    """Refuse an output path that cannot be written, before anything starts."""
    path = Path(path)
    if path.is_dir():
        raise BagError(f'{path} is a directory; give a file name such as {path / "run.mcap"}')
    if path.name == '.mcap':
        raise BagError(f'{path}: the file name is only the extension; give a name before '
                       f'.mcap, such as {path.with_name("run.mcap")}')
    if path.suffix != '.mcap':
        raise BagError(f'{path}: the bag file name must end in .mcap')
    parent = path.parent if str(path.parent) else Path('.')
    if not parent.is_dir():
        raise BagError(f'{path}: folder {parent} does not exist')
    if not os.access(parent, os.W_OK):
        raise BagError(f'{path}: folder {parent} is not writable')


# ------------------------------------------------------------------ reading
@dataclass
class BagMessage:
    log_time: int  # ns
    data: bytes


@dataclass
class Bag:
    """What a bag holds: per topic its type and messages (CDR bytes) in log-time order."""

    path: Path
    types: dict = field(default_factory=dict)  # topic -> 'pkg/msg/Type'
    messages: dict = field(default_factory=dict)  # topic -> [BagMessage]
    metadata: dict = field(default_factory=dict)  # the 'rosbag2' record, if any
    truncated: bool = False

    def require_type(self, topic: str, type_name: str):
        """Refuse a `topic` whose channel holds another type than `type_name`."""
        got = full_type_name(self.types.get(topic, ''))
        if got != full_type_name(type_name):
            raise BagError(f'{self.path}: {topic} holds {got or "messages of no named type"}, '
                           f'expected {full_type_name(type_name)}')

    def decode(self, topic: str) -> list[tuple[int, object]]:
        """(log time ns, rclpy message) of every message on `topic` (BagError naming the first
        message that is not valid CDR of the channel's type)."""
        from rclpy.serialization import deserialize_message
        cls = message_class(self.types[topic])
        out = []
        for i, m in enumerate(self.messages[topic]):
            try:
                out.append((m.log_time, deserialize_message(m.data, cls)))
            except RuntimeError:  # rclpy's RMWError: the bytes are not this type's CDR
                raise BagError(f'{self.path}: {topic} message {i} ({len(m.data)} bytes) is not '
                               f'a valid {self.types[topic]} (CDR)') from None
        return out


def _metadata(text: str) -> dict:
    """The rosbag2 metadata record as a dict; one that is not YAML of a mapping counts as
    absent (it only names the variant: the messages are the bag)."""
    try:
        doc = yaml.safe_load(text or '{}')
    except yaml.YAMLError:
        return {}
    return doc if isinstance(doc, dict) else {}


def read_bag(path, allow_truncated: bool = False) -> Bag:
    """Read every record of an MCAP file front to back (a file without summary too).

    A file that ends early (a killed recorder) is refused unless `allow_truncated`, in which
    case the messages of its complete chunks are returned and `truncated` is set.
    """
    from mcap.exceptions import EndOfFile, McapError
    from mcap.records import Channel, DataEnd, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    path = Path(path)
    if path.is_dir():
        raise BagError(f'{path} is a directory, not a bag file (a rosbag2 folder holds '
                       'the .mcap file to give)')
    if not path.is_file():
        raise BagError(f'{path}: no such file')
    try:
        with open(path, 'rb') as f:
            head = f.read(len(MAGIC))
    except OSError as exc:
        raise BagError(f'{path}: cannot be read ({exc.strerror or exc})') from None
    if not head:
        raise BagError(f'{path} is empty (0 bytes), not an MCAP bag')
    if not MAGIC.startswith(head):
        raise BagError(f'{path} is not an MCAP bag (it does not start with the MCAP magic '
                       'bytes)')
    bag = Bag(path)
    schemas, channels = {}, {}
    complete = False
    with open(path, 'rb') as f:
        try:
            for rec in StreamReader(f, emit_chunks=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                    bag.types[rec.topic] = schemas.get(rec.schema_id, '')
                    bag.messages.setdefault(rec.topic, [])
                elif isinstance(rec, Message):
                    bag.messages[channels[rec.channel_id]].append(
                        BagMessage(rec.log_time, rec.data))
                elif isinstance(rec, Metadata) and rec.name == 'rosbag2':
                    bag.metadata = _metadata(rec.metadata.get('serialized_metadata', ''))
                elif isinstance(rec, (DataEnd, Footer)):
                    complete = True
        except (McapError, EOFError, struct.error, ValueError, KeyError, OSError) as exc:
            if not bag.types and not complete:
                if isinstance(exc, (EndOfFile, EOFError, struct.error)):
                    raise BagError(f'{path} is truncated before its first topic') from None
                raise BagError(f'{path} is not an MCAP bag ({type(exc).__name__}: {exc})') \
                    from None
            bag.truncated = True
    if not complete:
        bag.truncated = True
    if bag.truncated and not allow_truncated:
        n = sum(len(v) for v in bag.messages.values())
        raise BagError(f'{path} is truncated (the recorder did not close it): {n} messages in '
                       'its complete chunks are readable; pass --allow-truncated to use them '
                       '(or repair it with `mcap recover`)')
    for msgs in bag.messages.values():
        msgs.sort(key=lambda m: m.log_time)
    return bag
