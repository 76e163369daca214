r"""
The replay node: republishes a bag's topics with their original timing.

So the predictor (or anything else) runs on recorded traffic.

Reads rosbag2 bag folders and bare .mcap files, ours or recorded by a real `ros2 bag record`
(topic types come from metadata.yaml and the MCAP schemas; messages are republished serialized,
as recorded). Message i goes out at (log_time_i - log_time_0) / rate after the start. Topics
whose type is not installed here are skipped with a warning. The whole bag is read once before
anything is published: a corrupt chunk, a missing, corrupt or unknown file fails with a
one-line message and exit code 2 before the first message goes out; a cut bag plays up to its
last readable chunk, with a warning. Topics keep their recorded (absolute) names, as `ros2 bag
play` does; remap them for another namespace (``-r /nidm/scene:=/car1/nidm/scene``).

Parameters: the fields of ReplayOptions below (all read only).

Examples
--------
  ros2 run nidm_ros replay --ros-args -p bag:=recordings/sample
  ros2 run nidm_ros replay --ros-args -p bag:=recordings/sample -p rate:=5.0 -p loop:=true \
      -p topics:="['/nidm/scene']"

"""

from __future__ import annotations

from dataclasses import dataclass
import sys
import threading
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.task import Future

from nidm_ros.configuration import Validated
from nidm_ros.mcap_io import BagError, BagReader
from nidm_ros.nodes import topics
from nidm_ros.nodes.params import declare_config, require
from nidm_ros.nodes.runtime import run_node
from nidm_ros.sim.config import ConfigError

MIN_RATE, MAX_RATE = 1.0e-3, 1.0e4
"""Range of the playback rate [-]."""
MAX_WAIT = 3600.0
"""Longest wait_timeout, start_delay and linger [s]."""


@dataclass(frozen=True)
class ReplayOptions(Validated):
    """The replay node's parameters."""

    bag: str = ''
    """The bag folder (or .mcap file) to play (required)."""
    rate: float = 1.0
    """Playback speed: 2 plays twice as fast as recorded; 0.001 to 10000."""
    loop: bool = False
    """Start again from the beginning after the last message."""
    topics: tuple[str, ...] = ()
    """Only these topics (default: every topic of the bag)."""
    exclude_topics: tuple[str, ...] = ()
    """Never these topics."""
    wait_for_subscribers: int = 0
    """Hold the first message until the publishers have this many matched subscriptions in all, >= 0."""
    wait_timeout: float = 30.0
    """Longest wait for wait_for_subscribers [s], 0 to 3600."""
    start_delay: float = 0.0
    """Wall-clock seconds between the publishers' creation and the first message [s], 0 to 3600."""
    linger: float = 1.0
    """Wall-clock seconds to stay up after the last message (reliable delivery of the last ones) [s], 0 to 3600."""

    def validate(self) -> 'ReplayOptions':
        """Raise ConfigError for values that cannot play (the node also needs a bag)."""
        require('replay', 'rate', self.rate, MIN_RATE, MAX_RATE)
        require('replay', 'wait_for_subscribers', self.wait_for_subscribers, 0, 2 ** 31 - 1)
        for name in ('wait_timeout', 'start_delay', 'linger'):
            require('replay', name, getattr(self, name), 0.0, MAX_WAIT, 's')
        return self


class ReplayNode(Node):
    """Plays the bag from a thread, sleeping until each message's time."""

    def __init__(self, **kwargs):
        super().__init__('replay', **kwargs)
        self.options = declare_config(self, ReplayOptions)
        if not self.options.bag:
            raise ConfigError('replay: the bag parameter is required (-p bag:=path/to/bag)')
        self.reader = BagReader(self.options.bag)  # BagError for anything that is no readable bag
        for problem in self.reader.problems:
            self.get_logger().warn(f'{self.options.bag}: {problem}')
        chosen = [t for t in self.reader.topics.values()
                  if (not self.options.topics or t.name in self.options.topics)
                  and t.name not in self.options.exclude_topics and t.message_count > 0]
        self.reader.validate([t.name for t in chosen])  # a corrupt chunk fails here, before any publisher exists
        self._players = {}
        for topic in chosen:
            try:
                message_type = topics.message_class(topic.type_name)
            except LookupError as error:
                self.get_logger().warn(f'skipping {topic.name}: {error}')
                continue
            qos = topics.reliable(10)
            profiles = topic.offered_qos_profiles
            if profiles and all(p.reliability == 'best_effort' for p in profiles):
                qos.reliability = ReliabilityPolicy.BEST_EFFORT
            if profiles and all(p.durability == 'transient_local' for p in profiles):
                qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
            self._players[topic.name] = self.create_publisher(message_type, topic.name, qos)
        if not self._players:
            wanted = ', '.join(self.options.topics) if self.options.topics else 'any topic'
            raise BagError(f'{self.options.bag}: nothing to play (no messages of {wanted} with an installed type; '
                           f'the bag has {", ".join(self.reader.topics) or "no topics"})')

        self.finished = Future()
        self.exit_code = 0
        self.published = 0
        self._stop = threading.Event()
        count = sum(self.reader.topics[name].message_count for name in self._players)
        self.get_logger().info(f'playing {count} messages of {", ".join(self._players)} '
                               f'({self.reader.duration_ns / 1e9:.1f} s recorded) at rate {self.options.rate:g}'
                               + (', looping' if self.options.loop else ''))
        self._thread = threading.Thread(target=self._play, name='replay', daemon=True)
        self._thread.start()

    def _wait_for_subscribers(self) -> None:
        wanted, started = self.options.wait_for_subscribers, time.monotonic()
        while wanted > 0 and not self._stop.is_set():
            matched = sum(p.get_subscription_count() for p in self._players.values())
            if matched >= wanted:
                return
            if time.monotonic() - started > self.options.wait_timeout:
                self.get_logger().warn(f'{matched} of {wanted} subscribers after {self.options.wait_timeout:g} s; '
                                       'playing anyway')
                return
            time.sleep(0.05)

    def _play(self) -> None:
        try:
            self._wait_for_subscribers()
            self._stop.wait(self.options.start_delay)
            while not self._stop.is_set():
                self._play_once()
                if not self.options.loop:
                    break
        except BagError as error:
            self.get_logger().error(f'playback stopped: {error}')
            self.exit_code = 2
        except Exception as error:  # noqa: BLE001 - e.g. the context shut down by a signal meanwhile
            if not self._stop.is_set() and rclpy.ok(context=self.context):
                self.get_logger().error(f'playback stopped: {type(error).__name__}: {error}')
                self.exit_code = 1
        if not self._stop.is_set():
            self.get_logger().info(f'played {self.published} messages')
            self._stop.wait(self.options.linger)
        if not self.finished.done():
            self.finished.set_result(self.exit_code)
        if self.executor is not None:
            self.executor.wake()

    def _play_once(self) -> None:
        first_log, started = None, time.monotonic()
        for topic, log_time_ns, _, data in self.reader.messages(list(self._players)):
            if first_log is None:
                first_log = log_time_ns
            due = started + (log_time_ns - first_log) / 1e9 / self.options.rate
            delay = due - time.monotonic()
            if delay > 0 and self._stop.wait(delay):
                return
            if self._stop.is_set():
                return
            self._players[topic].publish(data)
            self.published += 1

    def destroy_node(self) -> None:
        """Stop playing, then the node."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Play the bag (until its end, or SIGINT/SIGTERM); returns the exit code (2 for a bad bag or parameter)."""
    return run_node('replay', ReplayNode, args, (ConfigError, BagError), large_messages=True)


if __name__ == '__main__':
    sys.exit(main())
