"""
BagReader: read rosbag2 bags in log-time order, tolerating bags whose recorder was killed.

A bag is a folder with metadata.yaml and .mcap files, or one .mcap file; its messages come as raw
CDR bytes or decoded. A complete .mcap is indexed from its summary. One without a readable summary
(cut by SIGKILL, a full disk, a copy in progress) is scanned record by record up to the last
complete chunk (`nidm_ros.mcap_io.index`); the reader then reports ``truncated`` and counts what
it recovered. A missing or unreadable metadata.yaml is rebuilt from the storage files. Files that
are no bag raise a BagError subclass saying what is wrong, never a low-level exception.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import heapq
import io
import itertools
import os
from pathlib import Path
import re
from typing import Any, BinaryIO, Iterable, Iterator, NamedTuple

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Message, Schema

from nidm_ros.mcap_io.definitions import DefinitionSource, MessageDefinition
from nidm_ros.mcap_io.errors import (
    BagNotFoundError,
    CorruptBagError,
    MessageDecodeError,
    NotABagError,
    UnknownMessageTypeError,
    UnsupportedBagError,
)
from nidm_ros.mcap_io.index import chunk_records, FileIndex, index_file, opcode_name, read_record, Source
from nidm_ros.mcap_io.metadata import BagMetadata, FileMetadata, METADATA_FILE, TopicMetadata
from nidm_ros.mcap_io.qos import parse_profiles, QosProfile


class BagMessage(NamedTuple):
    """One message as stored: unpacks as (topic, log_time_ns, type_name, data)."""

    topic: str
    log_time_ns: int
    """Receive time [ns] (rosbag2's recv timestamp, MCAP log time)."""
    type_name: str
    """e.g. "nidm_msgs/msg/TrafficScene"."""
    data: bytes
    """The serialized (CDR) message."""


class DecodedBagMessage(NamedTuple):
    """One decoded message: unpacks as (topic, log_time_ns, type_name, message)."""

    topic: str
    log_time_ns: int
    type_name: str
    message: Any
    """The message decoded by mcap_ros2 (attributes named as the fields)."""


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag, as far as it is readable."""

    name: str
    type_name: str
    message_count: int
    """Readable messages."""
    serialization_format: str = 'cdr'
    offered_qos_profiles: tuple[QosProfile, ...] = ()
    type_description_hash: str = ''
    definition: MessageDefinition | None = None
    """The definition stored in the bag (None where the bag has none)."""


def _natural_key(path: Path) -> list:
    return [int(part) if part.isdigit() else part for part in re.split(r'(\d+)', path.name)]


class BagReader:
    """
    Read a rosbag2 bag folder or a single .mcap file.

    ::

        with BagReader('recordings/sample') as bag:
            print(bag.topics, bag.message_count, bag.truncated)
            for topic, log_time_ns, type_name, data in bag.messages(['/traffic/scene']):
                ...

    :param path: the bag folder, its metadata.yaml, or an .mcap file.
    :param validate_crcs: check each chunk's CRC.
    :raises BagNotFoundError: when the path does not exist.
    :raises NotABagError: for an empty file, a file that is no MCAP, a folder without bag files.
    :raises UnsupportedBagError: for a sqlite3 (.db3) bag or rosbag2 file compression.
    :raises CorruptBagError: when metadata.yaml names files of which none exists.
    """

    def __init__(self, path: str | os.PathLike, *, validate_crcs: bool = True):
        self.path = Path(path)
        self.validate_crcs = validate_crcs
        self.stored_metadata: BagMetadata | None = None
        """metadata.yaml as found (None where it is missing or unreadable)."""
        problems: list[str] = []
        missing_files = False
        if not self.path.exists():
            raise BagNotFoundError(f'no bag at {self.path}: no such file or folder')
        if self.path.is_file() and self.path.name == METADATA_FILE:
            self.path = self.path.parent
        if self.path.is_dir():
            files, missing_files = self._folder_files(problems)
            single = False
        else:
            if self.path.suffix == '.db3':
                raise UnsupportedBagError(f'{self.path} is a sqlite3 bag; only mcap storage is supported')
            files, single = [self.path], True
        self._files: list[FileIndex] = []
        failures = []
        for path in files:
            try:
                self._files.append(index_file(path, len(self._files), validate_crcs))
            except NotABagError as error:
                if single:
                    raise
                failures.append(str(error))
        if not self._files:
            raise NotABagError(f'{self.path} is not a readable bag: ' + '; '.join(failures))
        problems += [f'{failure}: skipped' for failure in failures]
        for index in self._files:
            problems += index.problems
        self.files: tuple[Path, ...] = tuple(index.path for index in self._files)
        """The storage files read."""
        problems += self._build_topics()
        self.message_count = sum(index.message_count for index in self._files)
        """Readable messages (when truncated: the recovered ones)."""
        self.expected_message_count = None if self.stored_metadata is None else self.stored_metadata.message_count
        """The count metadata.yaml states (None without one)."""
        truncated = missing_files or bool(failures) or any(index.truncated for index in self._files)
        if self.expected_message_count is not None and self.expected_message_count > self.message_count:
            problems.append(f'{METADATA_FILE} counts {self.expected_message_count} messages, '
                            f'{self.message_count} are readable')
            truncated = True
        self.truncated = truncated
        """
        Whether messages of the bag may be missing: a file ends before its summary (the recorder
        was killed, or is still recording), is cut or corrupt, or a listed file is gone.
        """
        self.complete = not truncated and all(index.complete for index in self._files) and (
            single or self.stored_metadata is not None)
        """Whether the bag needs no repair: complete files (and, for a folder, a metadata.yaml)."""
        self.problems: tuple[str, ...] = tuple(problems)
        """What is wrong with the bag, one line each (empty for a sound bag)."""
        times = [(i.start, i.end) for i in self._files if i.start is not None and i.end is not None]
        self.start_time_ns: int | None = min(t[0] for t in times) if times else None
        """Log time of the first readable message [ns] (None without messages)."""
        self.end_time_ns: int | None = max(t[1] for t in times) if times else None
        """Log time of the last readable message [ns] (None without messages)."""
        self._definitions: DefinitionSource | None = None

    # ----------------------------------------------------------------------------------------
    def _folder_files(self, problems: list[str]) -> tuple[list[Path], bool]:
        metadata_path = self.path / METADATA_FILE
        if metadata_path.is_file():
            try:
                self.stored_metadata = BagMetadata.from_yaml(metadata_path.read_text(encoding='utf-8'),
                                                             str(metadata_path))
            except CorruptBagError as error:
                problems.append(f'{error}; read the storage files instead')
            except UnicodeDecodeError:
                problems.append(f'{metadata_path} is not text; read the storage files instead')
        if self.stored_metadata is not None:
            if self.stored_metadata.compression_mode:
                raise UnsupportedBagError(
                    f'{self.path}: rosbag2 {self.stored_metadata.compression_mode} compression '
                    f'({self.stored_metadata.compression_format}) is not supported; use chunk compression')
            listed = [self.path / p for p in self.stored_metadata.relative_file_paths]
            present = [p for p in listed if p.is_file()]
            missing = [p.name for p in listed if not p.is_file()]
            if missing:
                problems.append(f'{METADATA_FILE} lists files that are missing: {", ".join(missing)}')
            if present:
                return present, bool(missing)
            if listed:
                raise CorruptBagError(f'{self.path}: {METADATA_FILE} lists {", ".join(missing)}, none of which exists')
        else:
            problems.append(f'{self.path} has no readable {METADATA_FILE}; the bag was rebuilt from its .mcap files')
        found = sorted(self.path.glob('*.mcap'), key=_natural_key)
        if not found:
            if any(self.path.glob('*.db3')):
                raise UnsupportedBagError(f'{self.path} is a sqlite3 bag; only mcap storage is supported')
            raise NotABagError(f'{self.path} is not a bag: it has no {METADATA_FILE} and no .mcap file')
        return found, False

    def _build_topics(self) -> list[str]:
        stored = {t.name: t for t in self.stored_metadata.topics} if self.stored_metadata else {}
        topics: dict[str, TopicInfo] = {}
        self._channel_types: dict[tuple[int, int], tuple[str, str]] = {}
        self._type_conflicts: set[tuple[str, str]] = set()
        problems = []
        for file_index, index in enumerate(self._files):
            for channel_id, channel in index.channels.items():
                schema = index.schemas.get(channel.schema_id)
                from_metadata = stored.get(channel.topic)
                type_name = schema.name if schema is not None else (
                    from_metadata.type_name if from_metadata else '')
                if (schema is not None and from_metadata is not None and from_metadata.type_name != schema.name
                        and (channel.topic, from_metadata.type_name) not in self._type_conflicts):
                    self._type_conflicts.add((channel.topic, from_metadata.type_name))
                    problems.append(f'{METADATA_FILE} says {channel.topic} is {from_metadata.type_name}, but '
                                    f'{index.path.name} stores {schema.name}; {schema.name} is used')
                self._channel_types[(file_index, channel_id)] = (channel.topic, type_name)
                count = index.counts.get(channel_id, 0)
                previous = topics.get(channel.topic)
                if previous is not None:
                    topics[channel.topic] = dataclasses.replace(previous, message_count=previous.message_count + count)
                    continue
                try:
                    qos = parse_profiles(channel.metadata.get('offered_qos_profiles'))
                except ValueError as error:
                    problems.append(f'{channel.topic}: {error}')
                    qos = ()
                if not qos and from_metadata is not None:
                    qos = from_metadata.offered_qos_profiles
                type_hash = channel.metadata.get('topic_type_hash') or (
                    from_metadata.type_description_hash if from_metadata else '')
                definition = None
                if schema is not None and schema.data:
                    definition = MessageDefinition(schema.name, schema.encoding,
                                                   schema.data.decode('utf-8', errors='replace'))
                topics[channel.topic] = TopicInfo(channel.topic, type_name, count, channel.message_encoding,
                                                  tuple(qos), type_hash, definition)
        for name, meta in stored.items():
            if name not in topics:
                topics[name] = TopicInfo(name, meta.type_name, 0, meta.serialization_format,
                                         meta.offered_qos_profiles, meta.type_description_hash)
        self.topics: dict[str, TopicInfo] = topics
        """Every topic by name."""
        return problems

    # ----------------------------------------------------------------------------------------
    def __enter__(self) -> 'BagReader':
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def close(self) -> None:
        """Nothing stays open between iterations; kept for symmetry with BagWriter."""

    def __iter__(self) -> Iterator[BagMessage]:
        return self.messages()

    @property
    def duration_ns(self) -> int:
        """Last minus first readable log time [ns] (0 without messages)."""
        if self.start_time_ns is None or self.end_time_ns is None:  # set together
            return 0
        return self.end_time_ns - self.start_time_ns

    def messages(self, topics: Iterable[str] | str | None = None, *, start_ns: int | None = None,
                 end_ns: int | None = None) -> Iterator[BagMessage]:
        """
        Every readable message in log-time order (ties in storage order).

        :param topics: only these topics (default: all).
        :param start_ns: only messages logged at or after this time [ns].
        :param end_ns: only messages logged before this time [ns].
        :raises CorruptBagError: when a chunk the summary points at cannot be read.
        """
        wanted = None if topics is None else ({topics} if isinstance(topics, str) else set(topics))
        channel_filter: dict[int, set[int]] = {}  # file index -> channel ids
        for (file_index, channel_id), (topic, _) in self._channel_types.items():
            if wanted is None or topic in wanted:
                channel_filter.setdefault(file_index, set()).add(channel_id)
        sources = sorted((s for index in self._files for s in index.sources
                          if s.file_index in channel_filter
                          and (s.channels is None or s.channels & channel_filter[s.file_index])
                          and (start_ns is None or s.end >= start_ns)
                          and (end_ns is None or s.start < end_ns)),
                         key=lambda s: (s.start, s.file_index, s.offset))
        if not sources:
            return
        handles: dict[int, BinaryIO] = {}  # file index -> open file
        counter = itertools.count()
        heap: list = []
        try:
            for source in sources:
                while heap and heap[0][0] < source.start:
                    yield heapq.heappop(heap)[2]
                handle = handles.get(source.file_index)
                if handle is None:
                    handle = handles[source.file_index] = open(self._files[source.file_index].path, 'rb')
                for message in self._load(handle, source):
                    if message.channel_id not in channel_filter[source.file_index]:
                        continue
                    if (start_ns is not None and message.log_time < start_ns) or (
                            end_ns is not None and message.log_time >= end_ns):
                        continue
                    topic, type_name = self._channel_types[(source.file_index, message.channel_id)]
                    heapq.heappush(heap, (message.log_time, next(counter),
                                          BagMessage(topic, message.log_time, type_name, message.data)))
            while heap:
                yield heapq.heappop(heap)[2]
        finally:
            for handle in handles.values():
                handle.close()

    def _load(self, handle, source: Source) -> list[Message]:
        path = self._files[source.file_index].path
        try:
            opcode, content = read_record(handle, source.offset)
            if opcode == Opcode.CHUNK:
                records = chunk_records(content, self.validate_crcs)
            elif opcode == Opcode.MESSAGE:
                records = [Message.read(ReadDataStream(io.BytesIO(content)), len(content))]
            else:
                raise ValueError(f'found a {opcode_name(opcode)} record where a chunk or message was expected')
        except Exception as error:  # noqa: BLE001 - report any failure as a corrupt bag
            raise CorruptBagError(f'{path}: the chunk at byte {source.offset} is corrupt: {error}') from None
        return [r for r in records if isinstance(r, Message)]

    def validate(self, topics: Iterable[str] | str | None = None) -> int:
        """
        Read every message once (chunks decompressed, their CRCs checked).

        So a consumer can refuse a damaged bag before it acts on any of it (the replay node
        publishes nothing then).

        :param topics: only the chunks holding these topics (default: all).
        :return: the messages read.
        :raises CorruptBagError: at the first chunk that cannot be read.
        """
        return sum(1 for _ in self.messages(topics))

    def decoded_messages(self, topics: Iterable[str] | str | None = None, *, start_ns: int | None = None,
                         end_ns: int | None = None) -> Iterator[DecodedBagMessage]:
        """
        Yield the messages as messages() does, decoded with mcap_ros2.

        The definitions come from the bag (or, where the bag has none usable, from the ament index).

        :raises MessageDecodeError: for a message that does not decode with its definition.
        :raises UnknownMessageTypeError: for a type without any usable definition.
        """
        from mcap_ros2.decoder import DecoderFactory

        factory = DecoderFactory()
        decoders: dict[str, Any] = {}
        for topic, log_time_ns, type_name, data in self.messages(topics, start_ns=start_ns, end_ns=end_ns):
            decoder = decoders.get(topic)
            if decoder is None:
                decoder = decoders[topic] = self._decoder(factory, topic, len(decoders) + 1)
            try:
                message = decoder(data)
            except Exception as error:  # noqa: BLE001 - any decoding failure
                raise MessageDecodeError(
                    f'{topic} ({type_name}) at {log_time_ns} ns does not decode: {error}') from None
            yield DecodedBagMessage(topic, log_time_ns, type_name, message)

    def _decoder(self, factory, topic: str, schema_id: int):
        info = self.topics[topic]
        definition = info.definition
        if definition is None or definition.encoding != 'ros2msg':
            if self._definitions is None:
                self._definitions = DefinitionSource()
            try:
                definition = self._definitions.full_text(info.type_name)
            except UnknownMessageTypeError as error:
                raise UnknownMessageTypeError(f'{topic}: the bag holds no ros2msg definition of '
                                              f'{info.type_name or "its type"}, and {error}') from None
            if definition.encoding != 'ros2msg':
                raise UnknownMessageTypeError(f'{topic}: {info.type_name} has only an IDL definition, '
                                              'which mcap_ros2 cannot decode')
        schema = Schema(id=schema_id, name=info.type_name, encoding='ros2msg',
                        data=definition.text.encode('utf-8'))
        decoder = factory.decoder_for('cdr', schema)
        if decoder is None:
            raise MessageDecodeError(f'{topic}: no CDR decoder for {info.type_name}')
        return decoder

    # ----------------------------------------------------------------------------------------
    def metadata(self) -> BagMetadata:
        """Return the metadata of what is readable, as rosbag2 would write it (used to rebuild metadata.yaml)."""
        base = self.path if self.path.is_dir() else self.path.parent
        files = []
        for index in self._files:
            start = index.start or 0
            duration = 0 if index.start is None or index.end is None else index.end - index.start
            files.append(FileMetadata(os.path.relpath(index.path, base), start, duration, index.message_count))
        stored = self.stored_metadata
        return BagMetadata(
            starting_time_ns=self.start_time_ns or 0, duration_ns=self.duration_ns,
            message_count=self.message_count,
            topics=tuple(TopicMetadata(t.name, t.type_name, t.message_count, t.serialization_format,
                                       t.offered_qos_profiles, t.type_description_hash)
                         for t in self.topics.values()),
            relative_file_paths=tuple(f.path for f in files), files=tuple(files),
            custom_data=dict(stored.custom_data) if stored else {},
            ros_distro=(stored.ros_distro if stored and stored.ros_distro else 'jazzy'))


def read_bag(path: str | os.PathLike, topics: Iterable[str] | str | None = None) -> Iterator[BagMessage]:
    """
    Every message of a bag in log-time order as (topic, log_time_ns, type_name, data).

    :param path: a bag folder or .mcap file.
    :param topics: only these topics (default: all).
    :raises BagError: (a subclass) when the path is no readable bag.
    """
    return BagReader(path).messages(topics)


def read_bag_decoded(path: str | os.PathLike,
                     topics: Iterable[str] | str | None = None) -> Iterator[DecodedBagMessage]:
    """As read_bag, with each message decoded: (topic, log_time_ns, type_name, message)."""
    return BagReader(path).decoded_messages(topics)
