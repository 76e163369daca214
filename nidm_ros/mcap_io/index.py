"""
One .mcap storage file indexed for reading.

The index says where each chunk (or message outside chunks) lies, its time range and channels,
with the file's schemas, channels and message counts.

A complete file is indexed from its summary. One without a readable summary (cut by SIGKILL, a full
disk, a copy in progress) is scanned record by record up to the first record that is cut or corrupt,
and its index says so (`complete`, `truncated`, `problems`). A file that is no MCAP raises
NotABagError, one with a damaged header CorruptBagError.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import io
from pathlib import Path
import struct

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk

from nidm_ros.mcap_io.errors import CorruptBagError, NotABagError

MAGIC = b'\x89MCAP0\r\n'
"""The first and last 8 bytes of an MCAP file."""
RECORD_HEADER = struct.Struct('<BQ')
"""Opcode (1 byte) and content length (8 bytes) in front of every MCAP record."""


@dataclass
class Source:
    """A chunk, or a message outside chunks, in one file."""

    start: int
    end: int
    file_index: int
    offset: int
    channels: frozenset[int] | None
    """Channels with messages in it (None: unknown)."""


@dataclass
class FileIndex:
    path: Path
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    sources: list[Source] = field(default_factory=list)
    start: int | None = None
    end: int | None = None
    complete: bool = True
    """Whether the file ends with a readable summary and footer."""
    truncated: bool = False
    """Whether messages are missing (the data section was cut or is corrupt)."""
    problems: list[str] = field(default_factory=list)

    def add_times(self, start: int, end: int) -> None:
        self.start = start if self.start is None else min(self.start, start)
        self.end = end if self.end is None else max(self.end, end)

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


def read_record(handle, offset: int) -> tuple[int, bytes]:
    handle.seek(offset)
    head = handle.read(RECORD_HEADER.size)
    if len(head) < RECORD_HEADER.size:
        raise EOFError(f'record header at byte {offset} is cut')
    opcode, length = RECORD_HEADER.unpack(head)
    content = handle.read(length)
    if len(content) < length:
        raise EOFError(f'record at byte {offset} is cut')
    return opcode, content


def chunk_records(content: bytes, validate_crcs: bool) -> list:
    return breakup_chunk(Chunk.read(ReadDataStream(io.BytesIO(content))), validate_crc=validate_crcs)


def opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower().replace('_', ' ')
    except ValueError:
        return f'opcode 0x{opcode:02x}'


def _index_from_summary(handle, index: FileIndex, file_index: int, size: int) -> bool:
    """Fill index from the file's summary; False where it has none usable (then scan)."""
    try:
        handle.seek(size - len(MAGIC))
        if handle.read(len(MAGIC)) != MAGIC:
            return False
        handle.seek(0)
        summary = SeekingReader(handle).get_summary()
    except Exception:  # noqa: BLE001 - any failure here only means: scan the file instead
        return False
    if summary is None or summary.statistics is None:
        return False
    statistics = summary.statistics
    counts = {k: v for k, v in statistics.channel_message_counts.items() if v}
    if any(channel not in summary.channels for channel in counts):
        return False
    if statistics.message_count and (not summary.chunk_indexes
                                     or len(summary.chunk_indexes) != statistics.chunk_count):
        return False  # messages outside chunks, or chunks without index: scan
    index.schemas = dict(summary.schemas)
    index.channels = dict(summary.channels)
    index.counts = counts
    for chunk in summary.chunk_indexes:
        channels = frozenset(chunk.message_index_offsets) or None
        index.sources.append(Source(chunk.message_start_time, chunk.message_end_time, file_index,
                                    chunk.chunk_start_offset, channels))
    if statistics.message_count:
        index.add_times(statistics.message_start_time, statistics.message_end_time)
    return True


def _scan(handle, index: FileIndex, file_index: int, size: int, validate_crcs: bool) -> None:
    """Index a file record by record, stopping at the first record that is cut or corrupt."""
    position = len(MAGIC)
    name = index.path.name

    def stop(problem: str, truncated: bool = True) -> None:
        index.complete = False
        index.truncated = index.truncated or truncated
        index.problems.append(f'{name}: {problem}')

    def take_messages(records, offset: int) -> None:
        channels, first, last = set(), None, None
        for record in records:
            if isinstance(record, Schema):
                index.schemas[record.id] = record
            elif isinstance(record, Channel):
                index.channels[record.id] = record
            elif isinstance(record, Message):
                if record.channel_id not in index.channels:
                    index.problems.append(f'{name}: message at byte {offset} on unknown channel {record.channel_id}')
                    continue
                channels.add(record.channel_id)
                index.counts[record.channel_id] = index.counts.get(record.channel_id, 0) + 1
                first = record.log_time if first is None else min(first, record.log_time)
                last = record.log_time if last is None else max(last, record.log_time)
        if first is not None and last is not None:  # set together
            index.sources.append(Source(first, last, file_index, offset, frozenset(channels)))
            index.add_times(first, last)

    while True:
        if position == size:
            stop(f'ends at byte {size} without its summary: the recorder did not finish the file '
                 '(killed?); everything up to the last complete chunk was recovered')
            return
        if position + RECORD_HEADER.size > size:
            stop(f'cut inside a record header at byte {position} of {size}')
            return
        handle.seek(position)
        opcode, length = RECORD_HEADER.unpack(handle.read(RECORD_HEADER.size))
        end = position + RECORD_HEADER.size + length
        if end > size:
            stop(f'cut inside a {opcode_name(opcode)} record at byte {position} '
                 f'({end - size} of its {length + RECORD_HEADER.size} bytes missing)')
            return
        if opcode == Opcode.DATA_END:
            # all data is here; only the summary (which could not be read) is missing or damaged
            stop('has all its data but no readable summary', truncated=False)
            return
        if opcode == Opcode.FOOTER:
            return
        if opcode in (Opcode.CHUNK, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
            content = handle.read(length)
            try:
                stream = ReadDataStream(io.BytesIO(content))
                if opcode == Opcode.CHUNK:
                    records = chunk_records(content, validate_crcs)
                elif opcode == Opcode.SCHEMA:
                    records = [Schema.read(stream)]
                elif opcode == Opcode.CHANNEL:
                    records = [Channel.read(stream)]
                else:
                    records = [Message.read(stream, length)]
            except Exception as error:  # noqa: BLE001 - corrupt content of any kind
                stop(f'{opcode_name(opcode)} record at byte {position} is corrupt ({error}); '
                     'reading stopped there')
                return
            take_messages(records, position)
        position = end


def _check_header(handle, path: Path, size: int) -> bool:
    """
    Check the Header record that follows the magic (opcode 0x01, profile and library strings).

    :return: False where the file is cut inside it (a recorder killed at once).
    :raises CorruptBagError: for a header that is damaged (other readers, rosbags among them,
        refuse such a file; reading it on would trust the rest of the damaged file).
    """
    handle.seek(len(MAGIC))
    head = handle.read(RECORD_HEADER.size)
    if len(head) < RECORD_HEADER.size:
        return False
    opcode, length = RECORD_HEADER.unpack(head)
    if opcode != Opcode.HEADER:
        raise CorruptBagError(f'{path}: damaged MCAP header (a {opcode_name(opcode)} record where the header '
                              'should be); the file cannot be trusted')
    if length > size - len(MAGIC) - RECORD_HEADER.size:
        if size < len(MAGIC) + RECORD_HEADER.size + length and length < 1 << 20:
            return False  # cut inside the header
        raise CorruptBagError(f'{path}: damaged MCAP header (it claims {length} bytes of a {size}-byte file)')
    content = handle.read(length)
    try:
        stream = ReadDataStream(io.BytesIO(content))
        for _ in range(2):  # profile, library
            text_length = stream.read4()
            if text_length > length:
                raise ValueError(f'a string of {text_length} bytes in a {length}-byte record')
            stream.read(text_length).decode('utf-8')
    except Exception as error:  # noqa: BLE001 - any damage to the strings
        raise CorruptBagError(f'{path}: damaged MCAP header ({error})') from None
    return True


def index_file(path: Path, file_index: int, validate_crcs: bool) -> FileIndex:
    """
    Index one .mcap storage file, from its summary or, without a readable one, record by record.

    :raises NotABagError: for an empty or non-MCAP file.
    :raises CorruptBagError: for a damaged header.
    """
    try:
        size = path.stat().st_size
        handle = open(path, 'rb')
    except OSError as error:
        raise NotABagError(f'{path}: cannot be read ({error.strerror})') from None
    with handle:
        if size == 0:
            raise NotABagError(f'{path} is empty (no MCAP data)')
        magic = handle.read(len(MAGIC))
        if magic != MAGIC:
            if size < len(MAGIC) and MAGIC.startswith(magic):
                index = FileIndex(path, complete=False, truncated=True)
                index.problems.append(f'{path.name}: cut inside the MCAP magic ({size} bytes)')
                return index
            raise NotABagError(f'{path} is not an MCAP file (it does not start with the MCAP magic)')
        if not _check_header(handle, path, size):
            index = FileIndex(path, complete=False, truncated=True)
            index.problems.append(f'{path.name}: cut inside the MCAP header ({size} bytes)')
            return index
        index = FileIndex(path)
        if not _index_from_summary(handle, index, file_index, size):
            index = FileIndex(path)
            _scan(handle, index, file_index, size, validate_crcs)
        index.sources.sort(key=lambda s: (s.start, s.offset))
        return index


__all__ = ['FileIndex', 'MAGIC', 'RECORD_HEADER', 'Source', 'chunk_records', 'index_file', 'opcode_name', 'read_record']
