"""
Bags without ROS: write and read rosbag2 bag folders from serialized CDR messages.

The folders hold metadata.yaml version 9 + zstd-chunked MCAP with ros2msg schemas. Nothing here
imports rclpy.

- BagWriter: record serialized messages (e.g. rclpy.serialization.serialize_message output);
  crash-tolerant (chunks and metadata.yaml reach the disk as the recording goes).
- BagReader, read_bag, read_bag_decoded: messages in log-time order, raw or decoded; reports
  truncated bags and what was recovered.
- reindex_bag, repair_bag: rebuild metadata.yaml, complete files cut by a killed recorder.
- DefinitionSource: full message definitions and type hashes from the ament index, as rosbag2.
"""

from nidm_ros.mcap_io.definitions import DefinitionSource, MessageDefinition
from nidm_ros.mcap_io.errors import (
                                     BagClosedError,
                                     BagError,
                                     BagExistsError,
                                     BagNotFoundError,
                                     CorruptBagError,
                                     MessageDecodeError,
                                     NotABagError,
                                     TopicNotRegisteredError,
                                     TopicTypeMismatchError,
                                     UnknownMessageTypeError,
                                     UnsupportedBagError,
)
from nidm_ros.mcap_io.metadata import BagMetadata, FileMetadata, METADATA_FILE, TopicMetadata
from nidm_ros.mcap_io.qos import INFINITE, QosDuration, QosProfile
from nidm_ros.mcap_io.reader import BagMessage, BagReader, DecodedBagMessage, read_bag, read_bag_decoded, TopicInfo
from nidm_ros.mcap_io.repair import reindex_bag, repair_bag, RepairReport, write_metadata
from nidm_ros.mcap_io.writer import BagWriter

__all__ = [
    'BagClosedError', 'BagError', 'BagExistsError', 'BagMessage', 'BagMetadata', 'BagNotFoundError',
    'BagReader', 'BagWriter', 'CorruptBagError', 'DecodedBagMessage', 'DefinitionSource', 'FileMetadata',
    'INFINITE', 'METADATA_FILE', 'MessageDecodeError', 'MessageDefinition', 'NotABagError', 'QosDuration',
    'QosProfile', 'RepairReport', 'TopicInfo', 'TopicMetadata', 'TopicNotRegisteredError',
    'TopicTypeMismatchError', 'UnknownMessageTypeError', 'UnsupportedBagError', 'read_bag',
    'read_bag_decoded', 'reindex_bag', 'repair_bag', 'write_metadata',
]
