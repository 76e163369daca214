"""
Run the pipeline as processes: the evaluator, the predictor and the simulator, in that order.

Each node has its output in a log file, and all are stopped with SIGINT once the simulator has
run its episodes (the evaluator then closes its bag with everything it received).

One description serves `nidm demo`, the node tests and the launch file (which takes START_ORDER
and simulator_waits from here). This module starts processes and never imports rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any, Callable

START_ORDER = ('evaluator', 'predictor', 'simulator')
"""The order the nodes start in: the simulator last, once the others listen."""
READY = {'evaluator': 'recording into', 'predictor': '-> '}
"""What each node prints once it is up (the predictor: `<scene topic> -> <prediction topic>`)."""
RECORDING_PREDICTIONS = '(nidm_msgs/msg/PredictionArray)'
"""What the evaluator prints once it subscribed to a prediction topic."""
START_TIMEOUT = 180.0
"""Seconds a node may take to come up (loading torch and a model on a busy 2-core machine)."""
STOP_TIMEOUT = 30.0
"""Seconds a node may take to stop after SIGINT before it is killed."""
DRAIN_SECONDS = 0.5
"""Wait between the simulator's end and stopping the others: the last predictions on their way."""


class PipelineError(RuntimeError):
    """A node that did not come up, failed or did not finish in time; the text ends with its log's tail."""


def simulator_waits(recording: bool) -> dict[str, int]:
    """
    Return the simulator's wait parameters for a pipeline.

    Its first scene waits for the predictor (and, when recording, the evaluator) on the scenes and
    for the evaluator on the ground truth, so a bag holds every step from the first.
    """
    return {'wait_for_subscribers': 2 if recording else 1,
            'wait_for_ground_truth_subscribers': 1 if recording else 0}


def _simulator_parameters(simulator: dict[str, Any], recording: bool, predicting: bool) -> dict[str, Any]:
    waits = simulator_waits(recording)
    waits['wait_for_subscribers'] -= 0 if predicting else 1
    return {**simulator, **waits, 'on_finish': 'exit'}


def ros_arguments(parameters: dict[str, Any]) -> list[str]:
    """`--ros-args -p name:=value ...` (booleans as true/false, lists as [a,b] with strings quoted)."""
    args = ['--ros-args']
    for name, value in parameters.items():
        if isinstance(value, bool):
            text = 'true' if value else 'false'
        elif isinstance(value, (list, tuple)):
            text = '[' + ','.join(f"'{v}'" if isinstance(v, str) else str(v) for v in value) + ']'
        else:
            text = str(value)
        args += ['-p', f'{name}:={text}']
    return args


def node_command(name: str, parameters: dict[str, Any], ros2: str | None = None) -> list[str]:
    """
    Return the command line of a node.

    It is `ros2 run nidm_ros <name> --ros-args ...` when a ros2 command is given (as the README
    starts nodes), else this interpreter's `python -P -m nidm_ros.nodes.<name>`: -P keeps the working
    directory off the path, so that the nodes run the copy of nidm_ros on PYTHONPATH (the caller's),
    with the kernels setup.sh compiled into its cache, not a checkout they were started in, whose
    cache the nodes would all compile at once.
    """
    start = [ros2, 'run', 'nidm_ros', name] if ros2 else [sys.executable, '-P', '-m', f'nidm_ros.nodes.{name}']
    return start + ros_arguments(parameters)


class NodeProcess:
    """One node process, its stdout and stderr in `<log_folder>/<name>.log`."""

    def __init__(self, name: str, command: list[str], log: Path, env: dict[str, str], cwd: Path | None = None):
        self.name = name
        self.log = log
        self._handle = open(log, 'w')
        self.process = subprocess.Popen(command, cwd=cwd, env=env, stdout=self._handle, stderr=subprocess.STDOUT)

    @property
    def output(self) -> str:
        """Everything the node printed so far."""
        if not self._handle.closed:
            self._handle.flush()
        return self.log.read_text(errors='replace')

    def tail(self, lines: int = 15) -> str:
        return '\n'.join(self.output.splitlines()[-lines:])

    def running(self) -> bool:
        return self.process.poll() is None

    def wait(self, timeout: float) -> int:
        """Wait for the node to end on its own; its exit code (PipelineError on timeout)."""
        try:
            return self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise PipelineError(f'{self.name} did not end within {timeout:g} s:\n{self.tail()}') from None

    def wait_for_output(self, text: str, timeout: float = START_TIMEOUT) -> None:
        """Wait until the node printed `text` (PipelineError if it ends or the timeout passes first)."""
        deadline = time.monotonic() + timeout
        while text not in self.output:
            if not self.running():
                raise PipelineError(f'{self.name} ended with code {self.process.returncode} before printing '
                                    f'{text!r}:\n{self.tail()}')
            if time.monotonic() > deadline:
                raise PipelineError(f'{self.name} did not print {text!r} within {timeout:g} s:\n{self.tail()}')
            time.sleep(0.05)

    def send(self, sig: int) -> None:
        """Send a signal (if the node still runs)."""
        if self.process.poll() is None:
            self.process.send_signal(sig)

    def stop(self, sig: int = signal.SIGINT, timeout: float = STOP_TIMEOUT) -> int:
        """Send a signal and wait; SIGKILL after the timeout. Returns the exit code."""
        if self.process.poll() is None:
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=10)
        if not self._handle.closed:
            self._handle.close()
        return self.process.returncode


@dataclass
class PipelineRun:
    """A finished run: the node processes and their exit codes."""

    nodes: dict[str, NodeProcess] = field(default_factory=dict)
    codes: dict[str, int] = field(default_factory=dict)

    def closed_bag(self) -> str | None:
        """Return what the evaluator said it closed ('<path> (<n> messages ...)'), None without one."""
        evaluator = self.nodes.get('evaluator')
        lines = evaluator.output.splitlines() if evaluator else []
        return next((line.split('closed ', 1)[1] for line in lines if 'closed ' in line), None)


def run_pipeline(logs: Path, env: dict[str, str], *, simulator: dict[str, Any], predictor: dict[str, Any] | None,
                 evaluator: dict[str, Any] | None, ros2: str | None = None, cwd: Path | None = None,
                 start_timeout: float = START_TIMEOUT, say: Callable[[str], None] = lambda text: None) -> PipelineRun:
    """
    Start the nodes in START_ORDER, run the simulator's episodes, stop the others with SIGINT.

    :param logs: folder for the nodes' log files.
    :param env: the nodes' environment (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, its ROS_DOMAIN_ID).
    :param simulator: the simulator's parameters (its waits and on_finish are added; episodes must be > 0).
    :param predictor: the predictor's parameters (None: no predictor, the simulator waits for one
        subscriber less).
    :param evaluator: the evaluator's parameters, None for a run without recording.
    :param ros2: the `ros2` command to start the nodes with (None: `python -m nidm_ros.nodes.<name>`).
    :param say: called with a line for each node started.
    :return: the nodes and their exit codes (PipelineError when a node fails to start or finish).
    """
    simulator_parameters = _simulator_parameters(simulator, evaluator is not None, predictor is not None)
    parameters = {'evaluator': evaluator, 'predictor': predictor, 'simulator': simulator_parameters}
    simulated = sim_seconds(simulator_parameters)
    run = PipelineRun()
    try:
        for name in START_ORDER:
            node_parameters = parameters[name]
            if node_parameters is None:
                continue
            if name == 'simulator':
                for started in run.nodes.values():
                    started.wait_for_output(READY[started.name], timeout=start_timeout)
                if evaluator is not None and predictor is not None and evaluator.get('record_predictions', True):
                    # the bag holds the predictions from the first scene on
                    run.nodes['evaluator'].wait_for_output(RECORDING_PREDICTIONS, timeout=start_timeout)
            node = NodeProcess(name, node_command(name, node_parameters, ros2),
                               logs / f'{name}_{time.monotonic_ns()}.log', env, cwd)
            run.nodes[name] = node
            say(f'started {name} (pid {node.process.pid})')
        sim = run.nodes['simulator']
        code = sim.wait(timeout=simulated + start_timeout)
        run.codes['simulator'] = code
        if code != 0:
            raise PipelineError(f'the simulator failed (code {code}):\n{sim.tail()}')
        time.sleep(DRAIN_SECONDS)
    finally:
        for name in reversed(list(run.nodes)):
            run.codes[name] = run.nodes[name].stop(signal.SIGINT)
    return run


def sim_seconds(parameters: dict[str, Any]) -> float:
    """
    Return the wall-clock seconds the simulator's episodes take at its real-time factor.

    A real-time factor of 0 runs as fast as possible; `episodes` (>= 1) and `real_time_factor`
    must be among the parameters.
    """
    from nidm_ros.sim.config import RoadConfig, ScenarioConfig

    if int(parameters.get('episodes', 0)) < 1 or 'real_time_factor' not in parameters:
        raise PipelineError('a pipeline run needs episodes >= 1 and a real_time_factor for the simulator')
    steps = int(parameters.get('steps', ScenarioConfig().steps))
    dt = float(parameters.get('dt', RoadConfig().dt))
    rate = float(parameters['real_time_factor'])
    return int(parameters['episodes']) * steps * dt / rate if rate > 0 else 0.0
