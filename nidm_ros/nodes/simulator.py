"""
The simulator node: the ramp-merge world at 10 Hz (or faster), standing in for perception.

The world is the built-in simulator (``world:=builtin``, nidm_ros.sim) or Eclipse SUMO
(``world:=sumo``, nidm_ros.sumo), on the project's ramp network or on a user's
(``sumo_config:=<file.sumocfg>`` with the ``sumo_*`` mapping of its edges); the node only steps
the episode the world opens (nidm_ros.worlds) and converts what it returns.

Publishes every step the scene on nidm/scene (nidm_msgs/TrafficScene, header stamp = simulation
time, frame 'map'), the true drivers on nidm/ground_truth (nidm_msgs/GroundTruth, same header,
with the episode index and the step within the episode) and the simulation time on /clock.
Topic names are relative (in the node's namespace: /nidm/scene by default, /car1/nidm/scene
under ``-r __ns:=/car1``); /clock is global, as ROS time requires. Episodes follow each other;
simulation time runs on across episodes (episode k's first scene is at k · steps · dt), and
vehicle ids never repeat (episode · 1000 + slot), so a new episode is new vehicles.

Parameters: those of SimulatorOptions below, every field of nidm_ros.sim.ScenarioConfig
(vehicle_counts, ramp_vehicles, steps, ...), of RoadConfig prefixed ``road.`` (road.dt, ...) and of
nidm_ros.sumo.SumoScenario prefixed ``sumo_`` (sumo_config, sumo_main_edges, ...). On start it
publishes the world it runs (JSON: world, SUMO version and models, network, road) once on
nidm/world, latched, which the evaluator records into the bag's metadata.
real_time_factor, frame_id, on_finish and linger can be changed while it runs (``ros2 param
set``); every other parameter is read only.

Examples
--------
  ros2 run nidm_ros simulator
  ros2 run nidm_ros simulator --ros-args -p episodes:=3 -p real_time_factor:=10.0 -p vehicle_counts:=[6]
  ros2 run nidm_ros simulator --ros-args -p world:=sumo
  ros2 run nidm_ros simulator --ros-args --params-file nidm_ros/sumo/network/long_ramp/long_ramp.yaml \
      -p sumo_config:=nidm_ros/sumo/network/long_ramp/long_ramp.sumocfg

"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import json
import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMessage
from std_msgs.msg import String

from nidm_msgs.msg import GroundTruth, TrafficScene
from nidm_ros.configuration import Validated
from nidm_ros.nodes import topics
from nidm_ros.nodes.conversions import ground_truth_message, scene_message, set_stamp, VEHICLE_ID_STRIDE
from nidm_ros.nodes.params import ConfigParameters, declare_config, require
from nidm_ros.nodes.runtime import run_node
from nidm_ros.sim.config import ConfigError, RoadConfig, ScenarioConfig, SimConfig
from nidm_ros.sumo.config import SumoScenario
from nidm_ros.worlds import check_world, open_world

FAST_PERIOD = 0.001
"""Timer period when real_time_factor is 0 (as fast as possible) [s]."""
MIN_PERIOD = 1.0e-4
"""Shortest timer period, road.dt / real_time_factor [s]: beyond 10 kHz the timer only burns a core."""
MAX_PERIOD = 3600.0
"""Longest timer period [s]."""
MIN_REAL_TIME_FACTOR, MAX_REAL_TIME_FACTOR = 1.0e-3, 1.0e4
"""Range of a non-zero real_time_factor [-] (0 means as fast as possible)."""
MAX_WAIT = 3600.0
"""Longest wait_timeout and linger [s]."""


@dataclass(frozen=True)
class SimulatorOptions(Validated):
    """The simulator node's own parameters (besides the world's ScenarioConfig, RoadConfig and SumoScenario)."""

    world: str = 'builtin'
    """The world the episodes come from: 'builtin' (the project's simulator) or 'sumo' (Eclipse SUMO, on the
    project's ramp network or on sumo_config's)."""
    seed: int = 0
    """Seed of the episodes, >= 0; episode k spawns from SeedSequence([seed, k]) as in `nidm simulate`."""
    episodes: int = 10
    """Number of episodes to run, >= 0; 0: run episodes until stopped."""
    first_episode: int = 0
    """Index of the first episode, >= 0."""
    real_time_factor: float = 1.0
    """Simulated seconds per wall-clock second (10: ten times faster than real time; 0: as fast as
    possible), 0 or 0.001 to 10000, and road.dt / real_time_factor >= 0.1 ms."""
    frame_id: str = 'map'
    """frame_id of the scenes (the road frame: x along the main road, y across it), not empty."""
    on_finish: str = 'exit'
    """After the last episode: 'exit' (the node ends, exit code 0) or 'idle' (it stays up, publishing nothing)."""
    wait_for_subscribers: int = 0
    """Hold the first scene until this many subscriptions match nidm/scene (at most wait_timeout), >= 0."""
    wait_for_ground_truth_subscribers: int = 0
    """Also hold the first scene until this many subscriptions match nidm/ground_truth (e.g. a recorder), >= 0."""
    wait_timeout: float = 30.0
    """Longest wait for the subscribers [s, wall clock], 0 to 3600."""
    linger: float = 1.0
    """Wall-clock seconds to stay up after the last scene, so reliable subscribers get every message [s], 0 to 3600."""
    publish_ground_truth: bool = True
    """Publish nidm/ground_truth (evaluation only; a real perception stack has none)."""
    publish_clock: bool = True
    """Publish /clock (false for a second simulator on the same ROS domain)."""

    def validate(self) -> 'SimulatorOptions':
        """Raise ConfigError for values that cannot run."""
        check_world(self.world)
        for name in ('seed', 'episodes', 'first_episode', 'wait_for_subscribers',
                     'wait_for_ground_truth_subscribers'):
            require('simulator', name, getattr(self, name), 0, 2 ** 63 - 1)
        if self.real_time_factor != 0.0:
            require('simulator', 'real_time_factor', self.real_time_factor, MIN_REAL_TIME_FACTOR,
                    MAX_REAL_TIME_FACTOR)
        for name in ('wait_timeout', 'linger'):
            require('simulator', name, getattr(self, name), 0.0, MAX_WAIT, 's')
        if not self.frame_id:
            raise ConfigError('simulator: frame_id must not be empty')
        if self.on_finish not in ('exit', 'idle'):
            raise ConfigError(f"simulator: on_finish must be 'exit' or 'idle', got {self.on_finish!r}")
        return self

    def period(self, dt: float) -> float:
        """
        Return the timer period for a step of dt seconds [s].

        :raises ConfigError: when it is outside MIN_PERIOD..MAX_PERIOD.
        """
        if self.real_time_factor == 0.0:
            return FAST_PERIOD
        period = dt / self.real_time_factor
        if not MIN_PERIOD <= period <= MAX_PERIOD:
            raise ConfigError(f'simulator: road.dt / real_time_factor = {dt:g} / {self.real_time_factor:g} = '
                              f'{period:.3g} s, must be {MIN_PERIOD:g} to {MAX_PERIOD:g} s')
        return period


class SimulatorNode(Node):
    """Steps the world on a wall-clock timer and publishes scene, ground truth and /clock."""

    def __init__(self, **kwargs):
        super().__init__('simulator', **kwargs)
        self.config = SimConfig(road=declare_config(self, RoadConfig, prefix='road.'),
                                scenario=declare_config(self, ScenarioConfig)).validate()
        self._option_parameters = ConfigParameters(self, SimulatorOptions, dynamic=(
            'real_time_factor', 'frame_id', 'on_finish', 'linger'), apply=self._apply,
            check=lambda options: options.period(self.config.road.dt))
        self.world = open_world(self.options.world, self.config, declare_config(self, SumoScenario, prefix='sumo_'))
        self.config = self.world.config  # in SUMO, the network's road
        self._runner = None
        if self.config.scenario.max_vehicles > VEHICLE_ID_STRIDE:
            raise ConfigError(f'simulator: at most {VEHICLE_ID_STRIDE} vehicles per episode (vehicle ids are '
                              f'episode * {VEHICLE_ID_STRIDE} + slot), got {self.config.scenario.max_vehicles}')
        period = self.options.period(self.config.road.dt)
        self.finished = Future()
        """Done once the last episode is published and linger has passed (never with on_finish 'idle')."""
        self._scene = self.create_publisher(TrafficScene, topics.SCENE, topics.scene_qos())
        self._truth = self.create_publisher(GroundTruth, topics.GROUND_TRUTH, topics.scene_qos()) \
            if self.options.publish_ground_truth else None
        self._clock_publisher = self.create_publisher(ClockMessage, topics.CLOCK, topics.clock_qos()) \
            if self.options.publish_clock else None
        self._world_publisher = self.create_publisher(String, topics.WORLD, topics.world_qos())
        self._world_publisher.publish(String(data=json.dumps(
            {**self.world.describe(), 'road': dataclasses.asdict(self.config.road)})))
        self._dt_ns = round(self.config.road.dt * 1e9)
        self._episode = self.options.first_episode
        self._previous_accel = None
        self._global_step = 0
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._waiting_since = time.monotonic()
        self._timer = self.create_timer(period, self._tick, clock=self._steady)
        self._done = False
        self.get_logger().info(
            f'{self._episodes_text()} of {self.config.scenario.steps} steps in the {self.world.name} world, seed '
            f'{self.options.seed}, {self._rate_text()}; {self._scene.topic_name}')

    @property
    def options(self) -> SimulatorOptions:
        """Return the options in force (real_time_factor and the others that may change at run time)."""
        return self._option_parameters.config

    def _rate_text(self) -> str:
        rate = self.options.real_time_factor
        return 'as fast as possible' if rate == 0 else f'{rate:g}x real time'

    def _apply(self, options: SimulatorOptions) -> None:
        """Apply a run-time change (already validated): a new real_time_factor restarts the timer."""
        if self._done:
            return
        period = options.period(self.config.road.dt)
        if abs(period - self._timer.timer_period_ns / 1e9) > 1e-12:
            self._timer.cancel()
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(period, self._tick, clock=self._steady)
            self.get_logger().info(f'now {self._rate_text()}')

    def _episodes_text(self) -> str:
        n = self.options.episodes
        first = self.options.first_episode
        return f'episodes {first}..{first + n - 1}' if n else f'episodes from {first} until stopped'

    def _tick(self) -> None:
        if self._runner is None:
            if not self._ready():
                return
            self._start_episode()
        state, drivers = self._runner.state, self._runner.drivers
        after, record = self._runner.step()
        stamp_ns = self._global_step * self._dt_ns
        lateral_speed = (after.lateral - state.lateral) / self.config.road.dt  # over the step that follows
        scene = scene_message(state, drivers, self._previous_accel, lateral_speed, 0, self._episode, stamp_ns,
                              self.options.frame_id, self.config.road.dt)
        if self._clock_publisher is not None:
            clock = ClockMessage()
            set_stamp(clock.clock, stamp_ns)
            self._clock_publisher.publish(clock)
        self._scene.publish(scene)
        if self._truth is not None:
            self._truth.publish(ground_truth_message(drivers, record, 0, scene.header, self._episode, self._step))
        self._previous_accel = record.accel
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
                missing.append(f'{publisher.get_subscription_count()} of {wanted} subscribers '
                               f'on {publisher.topic_name}')
        if not missing:
            return True
        if time.monotonic() - self._waiting_since > self.options.wait_timeout:
            self.get_logger().warn(f'only {", ".join(missing)} after {self.options.wait_timeout:g} s; starting anyway')
            return True
        return False

    def _start_episode(self) -> None:
        self._runner = self.world.episode(self.options.seed, self._episode)
        drivers = self._runner.drivers
        self._previous_accel = self._runner.state.position * 0.0
        self._step = 0
        count = int(drivers.exists[0].sum())
        self.get_logger().info(f'episode {self._episode}: {count} vehicles '
                               f'({int((drivers.starts_on_ramp & drivers.exists)[0].sum())} on the ramp)')

    def _end_episode(self) -> None:
        self._runner.close()
        self._runner = None
        self._episode += 1
        last = self.options.first_episode + self.options.episodes
        if self.options.episodes and self._episode >= last:
            self._done = True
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

    def destroy_node(self) -> None:
        """End the episode in progress (SUMO's, too), then the node."""
        if self._runner is not None:
            self._runner.close()
            self._runner = None
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the simulator node until its last episode is out (or SIGINT/SIGTERM); returns the exit code."""
    return run_node('simulator', SimulatorNode, args, (ConfigError,))


if __name__ == '__main__':
    sys.exit(main())
