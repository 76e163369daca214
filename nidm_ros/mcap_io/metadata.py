"""
The rosbag2 bag metadata (metadata.yaml), version 9 as rosbag2 Jazzy writes it.

Reading accepts older versions too (offered_qos_profiles as one YAML string, keys that did not
exist yet), so bags recorded by other rosbag2 releases open.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import yaml

from nidm_ros.mcap_io.errors import CorruptBagError, UnsupportedBagError
from nidm_ros.mcap_io.qos import parse_profiles, QosProfile

METADATA_FILE = 'metadata.yaml'
"""The metadata file's name in a bag folder."""
METADATA_VERSION = 9
"""rosbag2 Jazzy's BagMetadata version."""
ROS_DISTRO = 'jazzy'
"""Written as ros_distro."""


@dataclass(frozen=True)
class TopicMetadata:
    """One topic of a bag with its message count."""

    name: str
    type_name: str
    """e.g. "nidm_msgs/msg/TrafficScene"."""
    message_count: int = 0
    serialization_format: str = 'cdr'
    offered_qos_profiles: tuple[QosProfile, ...] = ()
    type_description_hash: str = ''
    """RIHS01 hash of the type, '' where unknown."""

    def to_dict(self) -> dict[str, Any]:
        """One topics_with_message_count entry."""
        return {
            'topic_metadata': {
                'name': self.name, 'type': self.type_name,
                'serialization_format': self.serialization_format,
                'offered_qos_profiles': [p.to_dict() for p in self.offered_qos_profiles],
                'type_description_hash': self.type_description_hash,
            },
            'message_count': self.message_count,
        }


@dataclass(frozen=True)
class FileMetadata:
    """One storage file of a bag."""

    path: str
    """Relative to the bag folder."""
    starting_time_ns: int
    duration_ns: int
    message_count: int

    def to_dict(self) -> dict[str, Any]:
        """One files entry."""
        return {'path': self.path, 'starting_time': {'nanoseconds_since_epoch': self.starting_time_ns},
                'duration': {'nanoseconds': self.duration_ns}, 'message_count': self.message_count}


@dataclass(frozen=True)
class BagMetadata:
    """The content of metadata.yaml (rosbag2_bagfile_information)."""

    starting_time_ns: int
    """Log time of the first message [ns]; 0 for a bag without messages."""
    duration_ns: int
    """Log time of the last message minus that of the first [ns]."""
    message_count: int
    topics: tuple[TopicMetadata, ...]
    relative_file_paths: tuple[str, ...]
    files: tuple[FileMetadata, ...]
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str = ROS_DISTRO
    version: int = METADATA_VERSION
    storage_identifier: str = 'mcap'
    compression_format: str = ''
    compression_mode: str = ''

    def to_dict(self) -> dict[str, Any]:
        """Return the inner map, in rosbag2's key order (also the MCAP 'rosbag2' metadata record)."""
        return {
            'version': self.version,
            'storage_identifier': self.storage_identifier,
            'duration': {'nanoseconds': self.duration_ns},
            'starting_time': {'nanoseconds_since_epoch': self.starting_time_ns},
            'message_count': self.message_count,
            'topics_with_message_count': [t.to_dict() for t in self.topics],
            'compression_format': self.compression_format,
            'compression_mode': self.compression_mode,
            'relative_file_paths': list(self.relative_file_paths),
            'files': [f.to_dict() for f in self.files],
            'custom_data': dict(self.custom_data),
            'ros_distro': self.ros_distro,
        }

    def to_yaml(self) -> str:
        """Return the text of metadata.yaml."""
        return yaml.safe_dump({'rosbag2_bagfile_information': self.to_dict()}, sort_keys=False,
                              default_flow_style=False, width=1000)

    @classmethod
    def from_yaml(cls, text: str, source: str = METADATA_FILE) -> 'BagMetadata':
        """
        Parse metadata.yaml (any version rosbag2 has written).

        :param source: where the text came from, for error messages.
        :raises CorruptBagError: on text that is no rosbag2 metadata.
        :raises UnsupportedBagError: on a storage other than mcap.
        """
        try:
            document = yaml.safe_load(text)
            info = document['rosbag2_bagfile_information']
            storage = str(info.get('storage_identifier', ''))
            if storage != 'mcap':
                raise UnsupportedBagError(
                    f"{source}: storage '{storage}' is not supported, only mcap "
                    '(convert it with `ros2 bag convert` on a full ROS 2 install)')
            topics = []
            for entry in info.get('topics_with_message_count') or []:
                meta = entry['topic_metadata']
                topics.append(TopicMetadata(
                    name=str(meta['name']), type_name=str(meta['type']),
                    message_count=int(entry.get('message_count', 0)),
                    serialization_format=str(meta.get('serialization_format', 'cdr')),
                    offered_qos_profiles=parse_profiles(meta.get('offered_qos_profiles')),
                    type_description_hash=str(meta.get('type_description_hash', '') or '')))
            files = tuple(
                FileMetadata(str(f['path']), int(f['starting_time']['nanoseconds_since_epoch']),
                             int(f['duration']['nanoseconds']), int(f['message_count']))
                for f in info.get('files') or [])
            return cls(
                version=int(info['version']), storage_identifier=storage,
                duration_ns=int(info['duration']['nanoseconds']),
                starting_time_ns=int(info['starting_time']['nanoseconds_since_epoch']),
                message_count=int(info['message_count']), topics=tuple(topics),
                relative_file_paths=tuple(str(p) for p in info.get('relative_file_paths') or []),
                files=files,
                custom_data={str(k): str(v) for k, v in (info.get('custom_data') or {}).items()},
                ros_distro=str(info.get('ros_distro', '') or ''),
                compression_format=str(info.get('compression_format', '') or ''),
                compression_mode=str(info.get('compression_mode', '') or ''))
        except UnsupportedBagError:
            raise
        except (yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError) as error:
            raise CorruptBagError(f'{source} is not valid rosbag2 metadata: {type(error).__name__}: {error}') from None
