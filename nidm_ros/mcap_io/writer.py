"""
BagWriter: a rosbag2 bag folder written from serialized CDR messages.

The folder (metadata.yaml version 9 + one zstd-chunked .mcap) is written the way rosbag2's mcap
storage plugin writes it.

Made to survive the recorder being killed: every completed chunk goes straight to the operating
system (no user-space buffering), chunks are completed when they reach ``chunk_size`` bytes or
``flush_interval`` seconds after their first message, and metadata.yaml is rewritten (atomically)
after every chunk to describe exactly the messages that are safely in the file. After SIGKILL the
folder is therefore a readable bag of everything up to the last chunk, whose .mcap lacks only its
summary (BagReader reads it and says it is truncated; repair_bag completes it).
"""

from __future__ import annotations

from dataclasses import dataclass
import operator
import os
from pathlib import Path
import shutil
import threading
import time
from typing import Callable, Mapping, Sequence

from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
import yaml

from nidm_ros import __version__
from nidm_ros.mcap_io.definitions import DefinitionSource, MessageDefinition, split_type_name
from nidm_ros.mcap_io.errors import (
    BagClosedError,
    BagError,
    BagExistsError,
    TopicNotRegisteredError,
    TopicTypeMismatchError,
)
from nidm_ros.mcap_io.metadata import BagMetadata, FileMetadata, METADATA_FILE, ROS_DISTRO, TopicMetadata
from nidm_ros.mcap_io.qos import dump_profiles, parse_profiles, QosProfile

LIBRARY = f'nidm_ros.mcap_io/{__version__}'
"""The MCAP header's library field."""
DEFAULT_CHUNK_SIZE = 1024 * 1024
"""Uncompressed bytes of messages after which a chunk is completed."""
DEFAULT_FLUSH_INTERVAL = 1.0
"""Seconds after a chunk's first message after which the chunk is completed at the next write."""
MESSAGE_RECORD_OVERHEAD = 31
"""Bytes of an MCAP message record besides its data (opcode, length, channel, sequence, times)."""
COMPRESSIONS = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4, 'none': CompressionType.NONE}
"""Chunk compressions by name."""


class _DirectStream:
    """The file-like object mcap's Writer writes to: every write goes straight to the OS."""

    def __init__(self, path: Path):
        self._file = open(path, 'xb', buffering=0)
        self._position = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            written = self._file.write(view)
            view = view[written:]
        self._position += len(data)
        return len(data)

    def tell(self) -> int:
        return self._position

    def flush(self) -> None:
        """Nothing is buffered here."""

    def close(self) -> None:
        self._file.close()


class McapFileWriter:
    """
    One .mcap file with rosbag2's conventions.

    Profile ros2, one ros2msg/ros2idl schema per type holding its full definition, one cdr channel
    per topic with offered_qos_profiles and topic_type_hash metadata, chunks completed only when
    asked (flush_chunk).

    :param path: the file to create (must not exist).
    :param compression: 'zstd', 'lz4' or 'none'.
    """

    def __init__(self, path: Path, compression: str = 'zstd'):
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {', '.join(COMPRESSIONS)}, not {compression!r}")
        self.path = Path(path)
        self._stream = _DirectStream(self.path)
        # chunks are completed by flush_chunk only, so the caller knows which messages are durable
        self._writer = McapWriter(
            self._stream,  # type: ignore[arg-type]  # mcap's Writer only calls write(), tell(), flush(): no IO needed
            chunk_size=1 << 62, compression=COMPRESSIONS[compression])
        self._writer.start(profile='ros2', library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.pending_bytes = 0
        """Uncompressed bytes of the chunk in progress."""

    def add_channel(self, topic: str, definition: MessageDefinition, offered_qos_profiles: str,
                    type_hash: str) -> int:
        """Register a topic (once) and its type's schema (once per type); returns the channel id."""
        if topic in self._channels:
            return self._channels[topic]
        schema_id = self._schemas.get(definition.type_name)
        if schema_id is None:
            schema_id = self._writer.register_schema(definition.type_name, definition.encoding,
                                                     definition.text.encode('utf-8'))
            self._schemas[definition.type_name] = schema_id
        metadata = {'offered_qos_profiles': offered_qos_profiles, 'topic_type_hash': type_hash}
        self._channels[topic] = self._writer.register_channel(topic, 'cdr', schema_id, metadata)
        return self._channels[topic]

    def add_message(self, channel_id: int, log_time_ns: int, publish_time_ns: int, data: bytes) -> None:
        """Add one message to the chunk in progress."""
        self._writer.add_message(channel_id=channel_id, log_time=log_time_ns, data=data,
                                 publish_time=publish_time_ns, sequence=0)
        self.pending_bytes += len(data) + MESSAGE_RECORD_OVERHEAD

    def flush_chunk(self) -> None:
        """Complete the chunk in progress and hand it to the OS (no fsync)."""
        self._writer.flush()
        self.pending_bytes = 0

    def add_metadata(self, name: str, values: Mapping[str, str]) -> None:
        """Write an MCAP metadata record (e.g. rosbag2's 'rosbag2' record)."""
        self._writer.add_metadata(name, dict(values))

    def finish(self) -> None:
        """Complete the file: last chunk, indexes, summary, footer; then close it."""
        self._writer.finish()
        self._stream.close()


@dataclass
class _Topic:
    metadata: TopicMetadata
    channel_id: int
    durable_count: int = 0
    pending_count: int = 0


@dataclass
class _Times:
    first: int | None = None
    last: int | None = None

    def add(self, other: '_Times') -> None:
        if other.first is not None and other.last is not None:  # set together
            self.first = other.first if self.first is None else min(self.first, other.first)
            self.last = other.last if self.last is None else max(self.last, other.last)

    def add_time(self, time_ns: int) -> None:
        self.first = time_ns if self.first is None else min(self.first, time_ns)
        self.last = time_ns if self.last is None else max(self.last, time_ns)


class BagWriter:
    """
    Write a rosbag2 bag folder from serialized messages.

    Use as a context manager::

        with BagWriter('recordings/run1') as bag:
            bag.add_topic('/traffic/scene', 'nidm_msgs/msg/TrafficScene', qos=QosProfile())
            bag.write('/traffic/scene', serialize_message(msg), log_time_ns=clock_ns)

    The folder gets ``metadata.yaml`` and ``<folder name>_0.mcap``. Safe to call from several
    threads (one lock).

    :param path: the bag folder to create.
    :param chunk_size: complete a chunk once it holds this many uncompressed bytes.
    :param flush_interval: complete a chunk at the first write this many seconds after the chunk's
        first message (monotonic clock), and at flush(); None: on size only.
    :param compression: chunk compression, 'zstd' (rosbag2's preset zstd_fast/small), 'lz4', 'none'.
    :param overwrite: remove an existing folder first instead of raising BagExistsError.
    :param custom_data: string pairs for metadata.yaml's custom_data.
    :param definitions: where message definitions and type hashes are looked up (default: the
        ament index of AMENT_PREFIX_PATH and this interpreter's prefix).
    :param metadata_on_flush: rewrite metadata.yaml after every chunk (True), or only at close.
    :param background_flush: also complete chunks from a daemon thread once they are
        flush_interval old, so that a message is durable within about flush_interval even when no
        further write follows (recorders: True).
    :raises BagExistsError: when the folder exists and overwrite is False.
    """

    def __init__(self, path: str | os.PathLike, *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_interval: float | None = DEFAULT_FLUSH_INTERVAL, compression: str = 'zstd',
                 overwrite: bool = False, custom_data: Mapping[str, str] | None = None,
                 definitions: DefinitionSource | None = None, metadata_on_flush: bool = True,
                 background_flush: bool = False, clock: Callable[[], float] = time.monotonic):
        self.path = Path(path)
        if self.path.exists() or self.path.is_symlink():
            if not overwrite:
                raise BagExistsError(f'bag folder {self.path} exists already (pass overwrite=True to replace it)')
            if self.path.is_dir() and not self.path.is_symlink():
                shutil.rmtree(self.path)
            else:
                self.path.unlink()
        if chunk_size <= 0:
            raise ValueError(f'chunk_size must be positive, not {chunk_size}')
        self.path.mkdir(parents=True)
        self.file_name = f'{self.path.resolve().name}_0.mcap'
        self.chunk_size = int(chunk_size)
        self.flush_interval = flush_interval
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self.metadata_on_flush = metadata_on_flush
        self._definitions = definitions or DefinitionSource()
        self._clock = clock
        self._lock = threading.RLock()
        self._file = McapFileWriter(self.path / self.file_name, compression)
        self._topics: dict[str, _Topic] = {}
        self._durable = _Times()
        self._pending = _Times()
        self._chunk_started: float | None = None
        self._closed = False
        self._write_metadata()
        self._stop = threading.Event()
        self._flush_thread: threading.Thread | None = None
        if background_flush:
            if flush_interval is None or flush_interval <= 0:
                raise ValueError('background_flush needs a positive flush_interval')
            self._flush_thread = threading.Thread(target=self._flush_periodically, args=(flush_interval,), daemon=True,
                                                  name=f'BagWriter flush {self.path.name}')
            self._flush_thread.start()

    # ----------------------------------------------------------------------------------------
    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        """Whether close() has run."""
        return self._closed

    @property
    def topics(self) -> dict[str, TopicMetadata]:
        """Every added topic, with the number of messages written to it so far."""
        with self._lock:
            return {name: self._topic_metadata(t, t.durable_count + t.pending_count)
                    for name, t in self._topics.items()}

    @property
    def message_count(self) -> int:
        """Messages written so far (durable or in the chunk in progress)."""
        with self._lock:
            return sum(t.durable_count + t.pending_count for t in self._topics.values())

    @property
    def durable_message_count(self) -> int:
        """Messages in completed chunks: what a reader finds if the process dies now."""
        with self._lock:
            return sum(t.durable_count for t in self._topics.values())

    # ----------------------------------------------------------------------------------------
    def add_topic(self, name: str, type_name: str, *,
                  qos: QosProfile | Sequence[QosProfile] | str | None = None,
                  type_hash: str | None = None, definition: MessageDefinition | None = None,
                  serialization_format: str = 'cdr') -> TopicMetadata:
        """
        Add a topic (adding it again with the same type is a no-op).

        :param name: the topic, e.g. "/traffic/scene".
        :param type_name: the full type, e.g. "nidm_msgs/msg/TrafficScene" ("pkg/Type" is accepted).
        :param qos: the publishers' offered QoS: one profile, several, or a rosbag2 YAML string;
            default one QosProfile() (reliable, volatile).
        :param type_hash: the RIHS01 hash; default from the ament index ('' where not found).
        :param definition: the full definition; default from the ament index.
        :param serialization_format: only 'cdr' is valid in the ros2 MCAP profile.
        :raises UnknownMessageTypeError: when the definition is neither given nor in the ament index.
        :raises TopicTypeMismatchError: when the topic exists with another type.
        """
        package, namespace, short = split_type_name(type_name)
        type_name = f'{package}/{namespace}/{short}'
        if serialization_format != 'cdr':
            raise BagError(f"topic {name}: serialization format '{serialization_format}' is not cdr")
        with self._lock:
            self._check_open()
            existing = self._topics.get(name)
            if existing is not None:
                if existing.metadata.type_name != type_name:
                    raise TopicTypeMismatchError(
                        f'topic {name} has type {existing.metadata.type_name} in this bag, not {type_name}')
                return existing.metadata
            if qos is None:
                profiles: tuple[QosProfile, ...] = (QosProfile(),)
            elif isinstance(qos, QosProfile):
                profiles = (qos,)
            elif isinstance(qos, str):
                profiles = parse_profiles(qos)
            else:
                profiles = tuple(qos)
            if definition is None:
                definition = self._definitions.full_text(type_name)
            if type_hash is None:
                type_hash = self._definitions.type_hash(type_name)
            channel_id = self._file.add_channel(name, MessageDefinition(type_name, definition.encoding,
                                                                        definition.text),
                                                dump_profiles(profiles), type_hash)
            metadata = TopicMetadata(name=name, type_name=type_name, offered_qos_profiles=profiles,
                                     type_description_hash=type_hash)
            self._topics[name] = _Topic(metadata, channel_id)
            return metadata

    def write(self, topic: str, data: bytes | bytearray | memoryview, log_time_ns: int, *,
              publish_time_ns: int | None = None, type_name: str | None = None) -> None:
        """
        Write one serialized message (e.g. rclpy.serialization.serialize_message(msg)).

        :param topic: an added topic, or any topic when type_name is given (added on first use).
        :param data: the CDR bytes.
        :param log_time_ns: when the message was received [ns], rosbag2's recv timestamp; integer.
        :param publish_time_ns: when it was sent [ns]; default log_time_ns.
        :param type_name: the topic's type, to add the topic on first use.
        :raises TopicNotRegisteredError: for an unknown topic without type_name.
        :raises BagClosedError: after close().
        """
        log_time_ns = operator.index(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else operator.index(publish_time_ns)
        if log_time_ns < 0 or publish_time_ns < 0:
            raise ValueError(f'timestamps must be non-negative nanoseconds, not {log_time_ns}, {publish_time_ns}')
        with self._lock:
            self._check_open()
            entry = self._topics.get(topic)
            if entry is None:
                if type_name is None:
                    raise TopicNotRegisteredError(
                        f'topic {topic} was not added to the bag (add_topic) and no type was given')
                self.add_topic(topic, type_name)
                entry = self._topics[topic]
            elif type_name is not None:
                self.add_topic(topic, type_name)  # raises on a mismatch
            now = self._clock()
            self._file.add_message(entry.channel_id, log_time_ns, publish_time_ns, bytes(data))
            entry.pending_count += 1
            self._pending.add_time(log_time_ns)
            if self._chunk_started is None:
                self._chunk_started = now
            if self._file.pending_bytes >= self.chunk_size or (
                    self.flush_interval is not None and now - self._chunk_started >= self.flush_interval):
                self._flush_chunk()

    def flush(self) -> None:
        """Complete the chunk in progress now (a no-op without pending messages)."""
        with self._lock:
            self._check_open()
            self._flush_chunk()

    def close(self) -> BagMetadata | None:
        """
        Complete the bag: last chunk, MCAP summary and rosbag2 metadata record, metadata.yaml.

        Idempotent.

        :return: the final metadata (None when already closed).
        """
        self._stop_flush_thread()  # outside the lock: the thread may be waiting for it
        with self._lock:
            if self._closed:
                return None
            self._closed = True
            self._file.flush_chunk()
            self._commit_pending()
            metadata = self.metadata()
            record = dict(metadata.to_dict())
            # rosbag2 stores the bag metadata in the MCAP file as well
            self._file.add_metadata('rosbag2', {
                'serialized_metadata': yaml.safe_dump(record, sort_keys=False, width=1000),
                'ROS_DISTRO': ROS_DISTRO})
            self._file.finish()
            self._write_metadata(metadata)
            return metadata

    def metadata(self) -> BagMetadata:
        """Return the metadata of the durable messages (all of them once closed)."""
        with self._lock:
            first = self._durable.first or 0
            durable = self._durable
            duration = 0 if durable.first is None or durable.last is None else durable.last - durable.first
            count = sum(t.durable_count for t in self._topics.values())
            return BagMetadata(
                starting_time_ns=first, duration_ns=duration, message_count=count,
                topics=tuple(self._topic_metadata(t, t.durable_count) for t in self._topics.values()),
                relative_file_paths=(self.file_name,),
                files=(FileMetadata(self.file_name, first, duration, count),),
                custom_data=dict(self.custom_data))

    # ----------------------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise BagClosedError(f'bag {self.path} is closed')

    @staticmethod
    def _topic_metadata(topic: _Topic, count: int) -> TopicMetadata:
        m = topic.metadata
        return TopicMetadata(m.name, m.type_name, count, m.serialization_format, m.offered_qos_profiles,
                             m.type_description_hash)

    def _commit_pending(self) -> None:
        for entry in self._topics.values():
            entry.durable_count += entry.pending_count
            entry.pending_count = 0
        self._durable.add(self._pending)
        self._pending = _Times()
        self._chunk_started = None

    def _flush_chunk(self) -> None:
        if self._chunk_started is None:
            return
        self._file.flush_chunk()
        self._commit_pending()
        if self.metadata_on_flush:
            self._write_metadata()

    def _flush_periodically(self, interval: float) -> None:
        while not self._stop.wait(interval / 4):
            with self._lock:
                if (not self._closed and self._chunk_started is not None
                        and self._clock() - self._chunk_started >= interval):
                    self._flush_chunk()

    def _stop_flush_thread(self) -> None:
        if self._flush_thread is not None:
            self._stop.set()
            if self._flush_thread is not threading.current_thread():
                self._flush_thread.join()

    def _write_metadata(self, metadata: BagMetadata | None = None) -> None:
        text = (metadata or self.metadata()).to_yaml()
        temporary = self.path / f'.{METADATA_FILE}.tmp'
        temporary.write_text(text, encoding='utf-8')
        os.replace(temporary, self.path / METADATA_FILE)
