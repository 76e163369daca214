"""
Rebuild metadata.yaml of a bag (as `ros2 bag reindex`) and complete .mcap files that were cut.

Completing works as `mcap recover` does: every readable message is kept, in its original order.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path

import yaml

from nidm_ros.mcap_io.definitions import MessageDefinition
from nidm_ros.mcap_io.errors import NotABagError
from nidm_ros.mcap_io.metadata import BagMetadata, METADATA_FILE, ROS_DISTRO
from nidm_ros.mcap_io.qos import dump_profiles
from nidm_ros.mcap_io.reader import BagReader
from nidm_ros.mcap_io.writer import DEFAULT_CHUNK_SIZE, McapFileWriter

CUT_SUFFIX = '.cut'
"""Appended to the name of a cut file that repair_bag replaced (when it keeps the original)."""


@dataclass(frozen=True)
class RepairReport:
    """What repair_bag did."""

    path: Path
    """The bag folder."""
    message_count: int
    """Messages in the repaired bag: every one that was readable."""
    expected_message_count: int | None
    """What the old metadata.yaml counted (None without one)."""
    rewritten_files: tuple[Path, ...]
    """Storage files that were completed."""
    kept_originals: tuple[Path, ...]
    """The cut originals, kept next to them with the suffix .cut."""
    problems: tuple[str, ...]
    """What the reader found wrong before the repair."""


def write_metadata(path: str | os.PathLike, metadata: BagMetadata) -> Path:
    """Write metadata.yaml into a bag folder atomically; returns its path."""
    folder = Path(path)
    temporary = folder / f'.{METADATA_FILE}.tmp'
    temporary.write_text(metadata.to_yaml(), encoding='utf-8')
    os.replace(temporary, folder / METADATA_FILE)
    return folder / METADATA_FILE


def reindex_bag(path: str | os.PathLike) -> BagMetadata:
    """
    Rewrite a bag folder's metadata.yaml from its readable messages (`ros2 bag reindex`).

    The storage files are not touched.

    :raises BagError: (a subclass) when the folder is no readable bag.
    """
    folder = Path(path)
    if not folder.is_dir():
        raise NotABagError(f'{folder} is not a bag folder')
    metadata = BagReader(folder).metadata()
    write_metadata(folder, metadata)
    return metadata


def _rewrite(reader: BagReader, source: Path, target: Path, chunk_size: int) -> None:
    single = BagReader(source, validate_crcs=reader.validate_crcs)
    writer = McapFileWriter(target)
    try:
        channels = {}
        for name, topic in single.topics.items():
            info = reader.topics.get(name, topic)
            definition = info.definition or topic.definition or MessageDefinition(info.type_name, 'ros2msg', '')
            channels[name] = writer.add_channel(name, MessageDefinition(info.type_name, definition.encoding,
                                                                        definition.text),
                                                dump_profiles(info.offered_qos_profiles), info.type_description_hash)
        for topic_name, log_time_ns, _, data in single.messages():
            writer.add_message(channels[topic_name], log_time_ns, log_time_ns, data)
            if writer.pending_bytes >= chunk_size:
                writer.flush_chunk()
        writer.flush_chunk()
        metadata = single.metadata()
        writer.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(metadata.to_dict(), sort_keys=False),
                                        'ROS_DISTRO': ROS_DISTRO})
    finally:
        writer.finish()


def repair_bag(path: str | os.PathLike, *, keep_original: bool = True,
               chunk_size: int = DEFAULT_CHUNK_SIZE) -> RepairReport:
    """
    Make a bag whose recorder was killed whole again.

    Complete every .mcap file that lacks its summary (keeping all readable messages) and rewrite
    metadata.yaml. A sound bag is left as it is except for metadata.yaml, which is rewritten.

    :param path: the bag folder (a bare .mcap file is completed in place).
    :param keep_original: keep each cut file as <name>.cut (else it is deleted).
    :param chunk_size: chunk size of the rewritten files [bytes].
    :raises BagError: (a subclass) when the path is no readable bag.
    """
    path = Path(path)
    reader = BagReader(path)
    rewritten, kept = [], []
    for index in reader._files:  # noqa: SLF001 - the reader's own per-file state
        if index.complete:
            continue
        target = index.path.with_name(index.path.name + '.repairing')
        if target.exists():
            target.unlink()
        _rewrite(reader, index.path, target, chunk_size)
        if keep_original:
            original = index.path.with_name(index.path.name + CUT_SUFFIX)
            os.replace(index.path, original)
            kept.append(original)
        os.replace(target, index.path)
        rewritten.append(index.path)
    folder = reader.path if reader.path.is_dir() else None
    count = reader.message_count
    if folder is not None:
        count = reindex_bag(folder).message_count
    return RepairReport(path, count, reader.expected_message_count, tuple(rewritten), tuple(kept),
                        reader.problems)
