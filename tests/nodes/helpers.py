"""
Share what the node tests need: node processes, a probe node, simulator scenes, `ros2 param set`.

The node processes are started as the README starts them, the probe node runs in the test
process, and the scenes are made by the simulator core.

Nodes start as `ros2 run nidm_ros <name> --ros-args ...` (the installed executable in
lib/nidm_ros, here through the ros2 fallback), with the source tree first on PYTHONPATH so that
they run the code under test. No other variable is set for them: no OMP_NUM_THREADS or the like.
The session's ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST come from the
`ros_domain` fixture (conftest.py), in os.environ and so in every child's environment.
"""

from __future__ import annotations

import os
from pathlib import Path
import shutil
import sys
import time
from typing import Any, Callable

import pytest

from nidm_ros.nodes import pipeline
from nidm_ros.nodes.pipeline import PipelineError, ros_arguments

REPOSITORY = Path(__file__).resolve().parents[2]
START_TIMEOUT = 60.0
"""Seconds a node may take to come up on a loaded 2-core machine."""

__all__ = ['REPOSITORY', 'START_TIMEOUT', 'NodeProcess', 'Probe', 'node_command', 'node_environment', 'ros2',
           'ros_arguments', 'set_parameter', 'simulator_scenes']


def node_environment(**extra: str) -> dict[str, str]:
    """Return the environment of a node process: this session's domain, localhost discovery, the source tree."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=os.environ['ROS_DOMAIN_ID'], ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=str(REPOSITORY) + os.pathsep + env.get('PYTHONPATH', ''), PYTHONUNBUFFERED='1')
    env.update(extra)
    return env


def ros2() -> str:
    """Return the `ros2` command: on PATH (scripts/env.sh puts the fallback last), else the venv's fallback."""
    found = shutil.which('ros2') or shutil.which('ros2',
                                                 path=str(Path(sys.prefix) / 'share' / 'nidm_ros' / 'fallback'))
    if not found:
        pytest.fail('no ros2 command: run bash scripts/setup.sh (it installs the ros2 run fallback)')
    return found


def node_command(name: str, parameters: dict[str, Any]) -> list[str]:
    """`ros2 run nidm_ros <name> --ros-args -p ...`, as the README starts a node."""
    return pipeline.node_command(name, parameters, ros2())


class NodeProcess(pipeline.NodeProcess):
    """
    Run a node process of a test (as `ros2 run`), its log in the test's folder.

    A failure to end or print fails the test.
    """

    def __init__(self, name: str, parameters: dict[str, Any], log_folder: Path, command: list[str] | None = None):
        super().__init__(name, command or node_command(name, parameters),
                         log_folder / f'{name}_{time.monotonic_ns()}.log', node_environment(), REPOSITORY)

    def wait(self, timeout: float) -> int:
        try:
            return super().wait(timeout)
        except PipelineError as error:
            pytest.fail(str(error)[-3000:])

    def wait_for_output(self, text: str, timeout: float = START_TIMEOUT) -> None:
        try:
            super().wait_for_output(text, timeout)
        except PipelineError as error:
            pytest.fail(str(error)[-3000:])


class Probe:
    """A node in the test process with its own context: publishers, subscriptions that collect messages."""

    def __init__(self, name: str = 'probe'):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f'{name}_{os.getpid()}', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list] = {}

    def subscribe(self, topic: str, message_type: type, qos: Any) -> list:
        """Collect every message of a topic into the returned list."""
        messages = self.received.setdefault(topic, [])
        self.node.create_subscription(message_type, topic, messages.append, qos)
        return messages

    def publisher(self, topic: str, message_type: type, qos: Any):
        return self.node.create_publisher(message_type, topic, qos)

    def spin_until(self, condition: Callable[[], bool], timeout: float, what: str = 'the condition') -> None:
        """Spin until condition() holds; fail the test after timeout seconds."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                pytest.fail(f'{what} not reached within {timeout} s')
            self.executor.spin_once(timeout_sec=0.05)

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        import rclpy
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def simulator_scenes(episodes: int = 1, steps: int = 40, vehicle_counts=(5,), seed: int = 4,
                     truth: bool = False) -> list:
    """
    Return the TrafficScene messages of whole episodes (scene k stamped k * 0.1 s).

    They are made with the simulator core and the node's conversion, as the simulator node
    publishes them.

    :param truth: return (scene, GroundTruth) pairs instead.
    """
    from nidm_ros.nodes.conversions import ground_truth_message, scene_message
    from nidm_ros.sim import SimConfig, spawn, step
    from nidm_ros.sim.config import with_overrides

    config = with_overrides(SimConfig(), {'scenario.vehicle_counts': list(vehicle_counts), 'scenario.steps': steps})
    scenes, clock = [], 0
    for episode in range(episodes):
        state, drivers = spawn(config, seed, [episode])
        previous = state.position * 0.0
        for t in range(steps):
            after, record = step(state, drivers, config)
            message = scene_message(state, drivers, previous, (after.lateral - state.lateral) / 0.1, 0, episode,
                                    clock * 100_000_000, 'map', 0.1)
            scenes.append((message, ground_truth_message(drivers, record, 0, message.header, episode, t))
                          if truth else message)
            state, previous = after, record.accel
            clock += 1
    return scenes


def set_parameter(probe: 'Probe', node: str, name: str, value: Any, timeout: float = 30.0):
    """`ros2 param set <node> <name> <value>`: the SetParametersResult the node answers."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = probe.node.create_client(SetParameters, f'{node}/set_parameters')
    try:
        probe.spin_until(lambda: client.service_is_ready(), timeout, what=f'the parameter service of {node}')
        future = client.call_async(SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()]))
        probe.spin_until(future.done, timeout, what=f'the answer of {node} to setting {name}')
        return future.result().results[0]
    finally:
        probe.node.destroy_client(client)
