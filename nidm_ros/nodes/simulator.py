"""
The simulator node: the ramp-merge world at 10 Hz (or faster), standing in for perception.

Publishes every step the scene on /nidm/scene (nidm_msgs/TrafficScene, header stamp = simulation
time, frame 'map'), the true drivers on /nidm/ground_truth (nidm_msgs/GroundTruth, same stamp)
and the simulation time on /clock. Episodes follow each other; within an episode `step` counts
from 0, and `episode` is the episode index, so every boundary is visible in the data.
Simulation time runs on across episodes (episode k's first scene is at k · steps · dt).

Parameters: those of SimulatorOptions below, every field of nidm_ros.sim.ScenarioConfig
(vehicle_counts, ramp_vehicles, steps, ...) and of RoadConfig prefixed ``road.`` (road.dt, ...).

Examples:
  ros2 run nidm_ros simulator
  ros2 run nidm_ros simulator --ros-args -p episodes:=3 -p real_time_factor:=10.0 -p vehicle_counts:=[6]
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.task import Future

from nidm_ros.nodes import topics
from nidm_ros.nodes.conversions import ground_truth_message, scene_message, set_stamp
from nidm_ros.nodes.lifecycle import run_node
from nidm_ros.nodes.params import declare_config
from nidm_ros.sim.config import ConfigError, RoadConfig, ScenarioConfig, SimConfig
from nidm_ros.sim.episodes import spawn
from nidm_ros.sim.world import step

FAST_PERIOD = 0.001
"""Timer period when real_time_factor is 0 (as fast as possible) [s]."""


@dataclass(frozen=True)
class SimulatorOptions:
    """The simulator node's own parameters (besides the world's ScenarioConfig and RoadConfig)."""

    seed: int = 0
    """Seed of the episodes; episode k spawns from SeedSequence([seed, k]) as in `nidm simulate`."""
    episodes: int = 10
    """Number of episodes to run; 0: run episodes until stopped."""
    first_episode: int = 0
    """Index of the first episode."""
    real_time_factor: float = 1.0
    """Simulated seconds per wall-clock second (10: ten times faster than real time; 0: as fast as possible)."""
    frame_id: str = 'map'
    """frame_id of the scenes (the road frame: x along the main road, y across it)."""
    on_finish: str = 'exit'
    """After the last episode: 'exit' (the node ends, exit code 0) or 'idle' (it stays up, publishing nothing)."""
    wait_for_subscribers: int = 0
    """Hold the first scene until this many subscriptions match /nidm/scene (at most wait_timeout)."""
    wait_for_ground_truth_subscribers: int = 0
    """Also hold the first scene until this many subscriptions match /nidm/ground_truth (e.g. a recorder)."""
    wait_timeout: float = 30.0
    """Longest wait for the subscribers [s, wall clock]."""
    linger: float = 1.0
    """Wall-clock seconds to stay up after the last scene, so reliable subscribers get every message [s]."""
    publish_ground_truth: bool = True
    """Publish /nidm/ground_truth (evaluation only; a real perception stack has none)."""

    def validate(self) -> 'SimulatorOptions':
        """Raise ConfigError for values that cannot run."""
        if self.episodes < 0 or self.first_episode < 0:
            raise ConfigError('simulator: episodes and first_episode must be non-negative')
        if not self.real_time_factor >= 0.0:
            raise ConfigError(f'simulator: real_time_factor must be >= 0, got {self.real_time_factor}')
        if self.on_finish not in ('exit', 'idle'):
            raise ConfigError(f"simulator: on_finish must be 'exit' or 'idle', got {self.on_finish!r}")
        return self


class SimulatorNode(Node):
    """Steps the world on a wall-clock timer and publishes scene, ground truth and /clock."""

    def __init__(self, **kwargs):
        super().__init__('simulator', **kwargs)
        self.options = declare_config(self, SimulatorOptions).validate()
        self.config = SimConfig(road=declare_config(self, RoadConfig, prefix='road.'),
                                scenario=declare_config(self, ScenarioConfig)).validate()
        self.finished = Future()
        """Done once the last episode is published and linger has passed (never with on_finish 'idle')."""
        self._scene = self.create_publisher(self._type('TrafficScene'), topics.SCENE, topics.scene_qos())
        self._truth = self.create_publisher(self._type('GroundTruth'), topics.GROUND_TRUTH, topics.scene_qos()) \
            if self.options.publish_ground_truth else None
        from rosgraph_msgs.msg import Clock as ClockMessage
        self._clock_message = ClockMessage
        self._clock_publisher = self.create_publisher(ClockMessage, topics.CLOCK, topics.clock_qos())
        self._dt_ns = round(self.config.road.dt * 1e9)
        self._episode = self.options.first_episode
        self._state = self._drivers = self._previous_accel = None
        self._global_step = 0
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._waiting_since = time.monotonic()
        rate = self.options.real_time_factor
        period = self.config.road.dt / rate if rate > 0 else FAST_PERIOD
        self._timer = self.create_timer(period, self._tick, clock=self._steady)
        self.get_logger().info(
            f'{self._episodes_text()} of {self.config.scenario.steps} steps, seed {self.options.seed}, '
            f'{"as fast as possible" if rate == 0 else f"{rate:g}x real time"}')

    @staticmethod
    def _type(name: str):
        import nidm_msgs.msg
        return getattr(nidm_msgs.msg, name)

    def _episodes_text(self) -> str:
        n = self.options.episodes
        first = self.options.first_episode
        return f'episodes {first}..{first + n - 1}' if n else f'episodes from {first} until stopped'

    def _tick(self) -> None:
        if self._state is None:
            if not self._ready():
                return
            self._start_episode()
        state, drivers = self._state, self._drivers
        after, record = step(state, drivers, self.config)
        stamp_ns = self._global_step * self._dt_ns
        scene = scene_message(state, drivers, self._previous_accel, 0, self._episode, stamp_ns,
                              self.options.frame_id, self.config.road.dt)
        scene.step = self._step
        clock = self._clock_message()
        set_stamp(clock.clock, stamp_ns)
        self._clock_publisher.publish(clock)
        self._scene.publish(scene)
        if self._truth is not None:
            self._truth.publish(ground_truth_message(drivers, record, 0, scene.header, self._episode, self._step))
        self._state, self._previous_accel = after, record.accel
        self._step += 1
        self._global_step += 1
        if self._step >= self.config.scenario.steps:
            self._end_episode()

    def _ready(self) -> bool:
        """Whether the first scene may go out (wait_for_subscribers)."""
        if self._global_step:
            return True
        missing = []
        for publisher, wanted in ((self._scene, self.options.wait_for_subscribers),
                                  (self._truth, self.options.wait_for_ground_truth_subscribers)):
            if publisher is not None and publisher.get_subscription_count() < wanted:
                missing.append(f'{publisher.get_subscription_count()} of {wanted} subscribers on {publisher.topic_name}')
        if not missing:
            return True
        if time.monotonic() - self._waiting_since > self.options.wait_timeout:
            self.get_logger().warn(f'only {", ".join(missing)} after {self.options.wait_timeout:g} s; starting anyway')
            return True
        return False

    def _start_episode(self) -> None:
        self._state, self._drivers = spawn(self.config, self.options.seed, [self._episode])
        self._previous_accel = self._state.position * 0.0
        self._step = 0
        count = int(self._drivers.exists[0].sum())
        self.get_logger().info(f'episode {self._episode}: {count} vehicles '
                               f'({int((self._drivers.starts_on_ramp & self._drivers.exists)[0].sum())} on the ramp)')

    def _end_episode(self) -> None:
        self._state = None
        self._episode += 1
        last = self.options.first_episode + self.options.episodes
        if self.options.episodes and self._episode >= last:
            self._timer.cancel()
            if self.options.on_finish == 'exit':
                self.get_logger().info(f'last episode done; exiting in {self.options.linger:g} s')
                self._linger = self.create_timer(max(self.options.linger, 0.01), self._finish, clock=self._steady)
            else:
                self.get_logger().info('last episode done; idling (on_finish idle)')

    def _finish(self) -> None:
        self._linger.cancel()
        if not self.finished.done():
            self.finished.set_result(True)


def main(args: list[str] | None = None) -> int:
    """Run the simulator node until its last episode is out (or SIGINT/SIGTERM); returns the exit code."""
    return run_node('simulator', SimulatorNode, args, (ConfigError,))


if __name__ == '__main__':
    sys.exit(main())
