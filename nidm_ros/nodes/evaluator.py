"""
The evaluator node: records the scene, the ground truth and every prediction topic into a bag.

The bag is a rosbag2 bag folder (metadata.yaml version 9 + one zstd-chunked .mcap with ros2msg
schemas and the publishers' QoS), for `nidm analyze`, `ros2 bag play` and the replay node.

It subscribes to the listed `topics` at once (relative names resolve in the node's namespace:
nidm/scene is /nidm/scene by default), to nidm/predictions and to every other topic of type
nidm_msgs/msg/PredictionArray in its namespace as it appears (so several predictors are recorded
side by side), optionally the markers, /diagnostics and /clock. Messages are taken serialized
(no decoding) and written with their receive time as log time and their source time as publish
time, as rosbag2 does. The simulator's latched nidm/world (which world, SUMO's version and
network) is recorded too and, decoded, into metadata.yaml's custom_data (`world`, and the whole
description as JSON in `world_description`).

Nothing received is lost: on SIGINT or SIGTERM the bag is closed with every message the node
took; a completed chunk reaches the disk at least every `flush_interval` seconds, so after
SIGKILL the bag reads up to its last chunk (and `nidm analyze` says what was cut).

Parameters: the fields of EvaluatorOptions below (all read only).

Examples
--------
  ros2 run nidm_ros evaluator --ros-args -p output:=recordings/run1
  ros2 run nidm_ros evaluator --ros-args -p output:=recordings/run2 -p record_markers:=true

"""

from __future__ import annotations

from dataclasses import dataclass
import json
from pathlib import Path
import sys
import time
from typing import Any

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.subscription import Subscription

from nidm_ros.configuration import Validated
from nidm_ros.mcap_io import BagError, BagWriter, QosProfile
from nidm_ros.mcap_io.writer import COMPRESSIONS
from nidm_ros.nodes import topics
from nidm_ros.nodes.params import declare_config, require
from nidm_ros.nodes.runtime import run_node
from nidm_ros.sim.config import ConfigError


@dataclass(frozen=True)
class EvaluatorOptions(Validated):
    """The evaluator node's parameters."""

    output: str = ''
    """Bag folder to create; '' gives recordings/run_<date>_<time> (relative to the working directory)."""
    overwrite: bool = False
    """Replace an existing bag folder (else an existing folder is an error)."""
    topics: tuple[str, ...] = (topics.SCENE, topics.GROUND_TRUTH, topics.WORLD)
    """Topics recorded whatever their type, as soon as they appear."""
    record_predictions: bool = True
    """Also record every topic of type nidm_msgs/msg/PredictionArray."""
    record_markers: bool = False
    """Also record nidm/prediction_markers."""
    record_diagnostics: bool = False
    """Also record /diagnostics."""
    record_clock: bool = False
    """Also record /clock."""
    discovery_period: float = 0.2
    """Seconds between looks for new topics (wall clock) [s], 0.01 to 60."""
    queue_depth: int = 1000
    """Subscription queue depth (reliable topics), so bursts are not lost, 1 to 100000."""
    chunk_size: int = 1048576
    """Complete an MCAP chunk at this many uncompressed bytes, 1024 to 1073741824."""
    flush_interval: float = 1.0
    """Complete a chunk at the latest this many seconds after its first message (bounds the loss at
    SIGKILL) [s], 0.01 to 3600."""
    compression: str = 'zstd'
    """Chunk compression: zstd, lz4 or none."""

    def validate(self) -> 'EvaluatorOptions':
        """Raise ConfigError for values that cannot record."""
        require('evaluator', 'discovery_period', self.discovery_period, 0.01, 60.0, 's')
        require('evaluator', 'queue_depth', self.queue_depth, 1, 100_000)
        require('evaluator', 'chunk_size', self.chunk_size, 1024, 1 << 30, 'bytes')
        require('evaluator', 'flush_interval', self.flush_interval, 0.01, 3600.0, 's')
        if self.compression not in COMPRESSIONS:
            raise ConfigError(f'evaluator: compression must be one of {", ".join(COMPRESSIONS)}, '
                              f'got {self.compression!r}')
        if not all(self.topics):
            raise ConfigError(f'evaluator: topics must be topic names, got {list(self.topics)}')
        return self


class EvaluatorNode(Node):
    """Subscribes raw to the recorded topics and writes every message to the bag."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('evaluator', **kwargs)
        self.options = declare_config(self, EvaluatorOptions)
        output = self.options.output or time.strftime('recordings/run_%Y%m%d_%H%M%S')
        self.path = Path(output)
        wanted = list(self.options.topics)
        for flag, topic in ((self.options.record_predictions, topics.PREDICTIONS),
                            (self.options.record_markers, topics.MARKERS),
                            (self.options.record_diagnostics, topics.DIAGNOSTICS),
                            (self.options.record_clock, topics.CLOCK)):
            if flag and topic not in wanted:
                wanted.append(topic)
        try:
            self._known = {self.resolve_topic_name(name): value for name, value in topics.known_topics().items()}
            self.wanted = [self.resolve_topic_name(name) for name in wanted]
        except Exception as error:  # noqa: BLE001 - rclpy's InvalidTopicNameException and rcl errors
            raise ConfigError(f'evaluator: topics: {error}') from None
        self._world_topic = self.resolve_topic_name(topics.WORLD)
        namespace = self.get_namespace().rstrip('/')
        self._namespace_prefix = namespace + '/'
        """PredictionArray topics are recorded by type only below this prefix (the node's namespace)."""
        self.bag = BagWriter(self.path, chunk_size=self.options.chunk_size, flush_interval=self.options.flush_interval,
                             compression=self.options.compression, overwrite=self.options.overwrite,
                             background_flush=True, custom_data={'recorded_by': 'nidm_ros evaluator'})
        self.counts: dict[str, int] = {}
        self._recording: dict[str, Subscription] = {}
        self._problems: set[str] = set()
        self._discover()
        self.create_timer(self.options.discovery_period, self._discover)
        self.get_logger().info(f'recording into {self.path}: {", ".join(wanted)}'
                               + (' and every PredictionArray topic' if self.options.record_predictions else ''))

    def _discover(self) -> None:
        """Subscribe to wanted topics that have appeared since the last look (ours at once)."""
        if not rclpy.ok(context=self.context):  # shutting down: the graph can no longer be queried
            return
        known = self._known
        for name in self.wanted:
            if name in known and name not in self._recording and name not in self._problems:
                self._subscribe(name, known[name][0], known[name][1])
        for name, types in self.get_topic_names_and_types():
            if name in self._recording or not types:
                continue
            predictions = (self.options.record_predictions and topics.PREDICTIONS_TYPE in types
                           and name.startswith(self._namespace_prefix))
            if name in self.wanted or predictions:
                self._subscribe(name, topics.PREDICTIONS_TYPE if topics.PREDICTIONS_TYPE in types else types[0])

    def _subscribe(self, name: str, type_name: str, offered_qos=None) -> None:
        """
        Subscribe raw to a topic and add it to the bag.

        :param offered_qos: the publishers' QoS where known in advance (the project's own topics);
            default: asked from the graph, as rosbag2 does.
        """
        try:
            message_type = topics.message_class(type_name)
        except LookupError as error:
            if name not in self._problems:
                self._problems.add(name)
                self.get_logger().error(f'cannot record {name}: {error}')
            return
        profiles = [offered_qos] if offered_qos is not None else [
            p.qos_profile for p in self.get_publishers_info_by_topic(name)]
        offered = [QosProfile.from_rclpy(p) for p in profiles]
        qos = topics.recorder_qos(self.options.queue_depth)
        if any(p.reliability == ReliabilityPolicy.BEST_EFFORT for p in profiles):
            qos.reliability = ReliabilityPolicy.BEST_EFFORT  # what every publisher can serve, as rosbag2
        if profiles and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles):
            qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
        try:
            self.bag.add_topic(name, type_name, qos=offered or None)
        except BagError as error:
            self._problems.add(name)
            self.get_logger().error(f'cannot record {name}: {error}')
            return
        self.counts[name] = 0
        world = name == self._world_topic and type_name == topics.WORLD_TYPE

        def record(data: bytes, info: dict, topic: str = name) -> None:
            self.bag.write(topic, data, log_time_ns=info['received_timestamp'] or time.time_ns(),
                           publish_time_ns=info['source_timestamp'] or None)
            self.counts[topic] += 1
            if world:
                self._note_world(data, message_type)

        # rclpy's annotation names a one-argument callback; it passes the message info to one of two
        self._recording[name] = self.create_subscription(
            message_type, name, record, qos, raw=True)  # type: ignore[arg-type]
        self.get_logger().info(f'recording {name} ({type_name})')

    def _note_world(self, data: bytes, message_type: type) -> None:
        """Record the simulator's world description in the bag's custom_data (text that is no JSON object: as is)."""
        from rclpy.serialization import deserialize_message

        text = deserialize_message(data, message_type).data
        try:
            world = json.loads(text).get('world', '')
        except (ValueError, AttributeError):
            world = ''
        self.bag.custom_data.update(world=str(world), world_description=text)
        self.get_logger().info(f'the simulator runs the {world or "unknown"} world')

    def destroy_node(self) -> None:
        """Close the bag with every message taken so far, then the node."""
        for subscription in self._recording.values():
            self.destroy_subscription(subscription)
        self._recording.clear()
        metadata = self.bag.close()
        if metadata is not None:
            counts = ', '.join(f'{t}: {n}' for t, n in self.counts.items())
            text = f'closed {self.path}: {metadata.message_count} messages ({counts})'
            if rclpy.ok(context=self.context):
                self.get_logger().info(text)
            else:  # after SIGINT/SIGTERM the context is down, and with it /rosout
                print(f'[evaluator] {text}', file=sys.stderr, flush=True)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the evaluator until SIGINT/SIGTERM, then close the bag; returns the exit code."""
    return run_node('evaluator', EvaluatorNode, args, (ConfigError, BagError, ValueError, OSError))


if __name__ == '__main__':
    sys.exit(main())
