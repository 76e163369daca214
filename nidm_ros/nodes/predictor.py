"""
Run the predictor node: K sampled 5 s futures of every vehicle of each scene, jointly.

It predicts with a shipped model (NIDM by default), with attention and IDM parameter estimates.

Subscribes to nidm/scene (nidm_msgs/TrafficScene) and nidm/merge_plan (nidm_msgs/MergePlan,
optional: the planner's candidate trajectory of the merging vehicle). Publishes
nidm/predictions (nidm_msgs/PredictionArray, reliable keep-last 1, stamp of the scene),
nidm/prediction_markers (visualization_msgs/MarkerArray of the vehicles and their sampled paths,
only while someone subscribes) and /diagnostics (diagnostic_msgs/DiagnosticArray: latency,
dropped and lost scenes, rejected vehicles and plans with reasons, history resets). Topic names
are relative to the node's namespace (/nidm/scene by default).

The subscription callback only queues each scene (at most INBOX scenes; older ones are dropped
and counted); a worker thread takes all queued scenes, updates the histories with every one of
them (a fraction of a millisecond each) and predicts the newest. Scenes that arrive while it
predicts are never predicted (counted as dropped, stale), so latency and memory stay bounded
under any load, and the executor thread stays free for the next messages (the prediction kernel
releases the GIL). Scenes that never reached the node are counted from the publisher's sequence
numbers. The worker sets its own torch/OpenMP thread count: a pool started with OpenMP's default
stalls predictions next to other CPU-heavy processes.
Bad input (NaN, values beyond physical limits, negative or duplicate ids, time going backwards,
...) is left out with a reason by the core; the node keeps publishing for the rest.

Parameters: the fields of nidm_ros.prediction.service.PredictorConfig (model, checkpoint,
samples, horizon_steps, max_vehicles, seed, fused) and of PredictorOptions below. samples,
horizon_steps, max_vehicles, seed and the marker, diagnostics and frame settings can be changed
while it runs (``ros2 param set``); model, checkpoint, fused and threads are read only.

Examples
--------
  ros2 run nidm_ros predictor
  ros2 run nidm_ros predictor --ros-args -p model:=cvae -p samples:=10
  ros2 run nidm_ros predictor --ros-args -p checkpoint:=/path/to/model.pt

"""

from __future__ import annotations

import collections
from dataclasses import dataclass
import os
import sys
import threading
import time

import rclpy
from rclpy.node import Node

from nidm_ros.configuration import Validated
from nidm_ros.nodes import topics
from nidm_ros.nodes.conversions import (
    diagnostic_status,
    markers_message,
    plan_from_message,
    prediction_message,
    scene_from_message,
)
from nidm_ros.nodes.diagnostics import PredictorStatistics
from nidm_ros.nodes.model_files import resolve_checkpoint
from nidm_ros.nodes.params import ConfigParameters, require
from nidm_ros.nodes.runtime import run_node
from nidm_ros.prediction.scene import check_plan
from nidm_ros.prediction.service import MAX_HORIZON_STEPS, MAX_SAMPLES, PredictorConfig, ScenePredictor
from nidm_ros.sim.config import ConfigError

INBOX = 200
"""Scenes queued for the worker at most (20 s at 10 Hz); beyond, the oldest are dropped."""
SHUTDOWN_WAIT = 10.0
"""Seconds the node waits at shutdown for a prediction in progress to end [s]."""
MAX_THREADS = 64
"""Highest `threads`."""


@dataclass(frozen=True)
class PredictorOptions(Validated):
    """The predictor node's own parameters (the model's are PredictorConfig's)."""

    marker_samples: int = 5
    """Sampled paths per vehicle drawn in nidm/prediction_markers (0: all K), 0 to 1000."""
    marker_stride: int = 5
    """Draw every marker_stride-th point of a path, 1 to 1000."""
    diagnostics_period: float = 1.0
    """Seconds between /diagnostics messages (wall clock) [s], 0.01 to 3600."""
    threads: int = 1
    """torch intra-op threads of the model (1 is fastest for a scene's small batches), 1 to 64."""
    frame_id: str = ''
    """frame_id of the outputs; '' keeps the scene's."""

    def validate(self) -> 'PredictorOptions':
        """Raise ConfigError for values that cannot run."""
        require('predictor', 'marker_samples', self.marker_samples, 0, MAX_SAMPLES)
        require('predictor', 'marker_stride', self.marker_stride, 1, MAX_HORIZON_STEPS)
        require('predictor', 'diagnostics_period', self.diagnostics_period, 0.01, 3600.0, 's')
        require('predictor', 'threads', self.threads, 1, MAX_THREADS)
        return self


class PredictorNode(Node):
    """Scenes in, predictions out; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__('predictor', **kwargs)
        self._lock = threading.RLock()
        """Guards the core's histories and configuration, the inbox, the plan and the statistics."""
        self._model = ConfigParameters(self, PredictorConfig, dynamic=('samples', 'horizon_steps', 'max_vehicles',
                                                                       'seed'), apply=self._apply_model)
        self._settings = ConfigParameters(self, PredictorOptions, dynamic=(
            'marker_samples', 'marker_stride', 'diagnostics_period', 'frame_id'), apply=self._apply_options)
        from nidm_ros.threads import limit_threads
        if not limit_threads(self.options.threads):  # BLAS for the process, torch for this thread (warm-up)
            self.get_logger().warn('threadpoolctl is missing: BLAS may use a thread per core and stall predictions '
                                   'on a busy machine (set OPENBLAS_NUM_THREADS=1, or pip install threadpoolctl)')
        self.checkpoint = resolve_checkpoint(self.config.model, self.config.checkpoint)
        self.core = ScenePredictor.from_checkpoint(str(self.checkpoint), self.config)
        warm = self.core.warm_up()  # compiles (or loads) the fused kernel before the first scene
        if warm > 1.0:
            self.get_logger().info(f'prediction kernel ready in {warm:.1f} s')
        self.statistics = PredictorStatistics()
        self._wake = threading.Condition(self._lock)
        self._inbox = collections.deque()  # (message, receipt perf_counter, plan) of scenes not yet read
        self._overflow = 0  # scenes dropped from a full inbox, not yet counted
        self._plan = None
        self._last_sequence = None  # publication sequence number of the last scene received
        self._markers_shown = (0, 0)  # (paths, vehicles) markers of the last MarkerArray
        self._stop = threading.Event()

        from diagnostic_msgs.msg import DiagnosticArray
        from visualization_msgs.msg import MarkerArray

        from nidm_msgs.msg import MergePlan, PredictionArray, TrafficScene
        self._DiagnosticArray = DiagnosticArray
        self._predictions = self.create_publisher(PredictionArray, topics.PREDICTIONS, topics.prediction_qos())
        self._markers = self.create_publisher(MarkerArray, topics.MARKERS, topics.prediction_qos())
        self._diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, topics.diagnostics_qos())
        self._scenes = self.create_subscription(TrafficScene, topics.SCENE, self._on_scene, topics.scene_qos())
        self.create_subscription(MergePlan, topics.MERGE_PLAN, self._on_plan, topics.prediction_qos())
        self._diagnostics_timer = self.create_timer(self.options.diagnostics_period, self._publish_diagnostics)
        self._worker = threading.Thread(target=self._work, name='predictor worker', daemon=True)
        self._worker.start()
        self.get_logger().info(f'{self.core.model_name} ({self.checkpoint}), {self.config.samples} samples x '
                               f'{self.config.horizon_steps} steps; {self._scenes.topic_name} -> '
                               f'{self._predictions.topic_name}')

    @property
    def config(self) -> PredictorConfig:
        """Return the model settings in force."""
        return self._model.config

    @property
    def options(self) -> PredictorOptions:
        """Return the node settings in force."""
        return self._settings.config

    def _apply_model(self, config: PredictorConfig) -> None:
        """Apply a run-time change of samples, horizon_steps, max_vehicles or seed: the next prediction uses it."""
        with self._lock:
            self.core.config = config
        self.get_logger().info(f'now {config.samples} samples x {config.horizon_steps} steps, '
                               f'at most {config.max_vehicles} vehicles, seed {config.seed}')

    def _apply_options(self, options: PredictorOptions) -> None:
        period = self._diagnostics_timer.timer_period_ns / 1e9
        if abs(options.diagnostics_period - period) > 1e-9:
            self._diagnostics_timer.cancel()
            self.destroy_timer(self._diagnostics_timer)
            self._diagnostics_timer = self.create_timer(options.diagnostics_period, self._publish_diagnostics)

    # -- input ---------------------------------------------------------------------------------
    def _on_scene(self, message, info) -> None:
        received = time.perf_counter()
        with self._lock:
            self._count_missed(info.get('publication_sequence_number'))
            if len(self._inbox) >= INBOX:
                self._inbox.popleft()
                self._overflow += 1
            self._inbox.append((message, received, self._plan))
            self._wake.notify()

    def _count_missed(self, sequence: int | None) -> None:
        """
        Count the scenes that never reached this node, from the publisher's sequence numbers.

        The numbers run 1, 2, ... (lock held): a gap was lost on the way (a queue overflowed); a
        first number above 1 is a publisher whose first scenes went out before it matched this
        subscription (it started earlier, or restarted). With several publishers on the topic the
        numbers interleave, so nothing is counted.
        """
        if not sequence or self._scenes.get_publisher_count() > 1:
            return
        last = self._last_sequence
        if last is None or sequence <= last:
            self.statistics.missed(sequence - 1, at_start=True)
        elif sequence > last + 1:
            self.statistics.missed(sequence - last - 1, at_start=False)
        self._last_sequence = sequence

    def _update(self, message, stale: bool) -> bool:
        """Record one scene in the core's histories (worker thread, lock held); False if unusable."""
        try:
            scene = scene_from_message(message)
        except (ValueError, TypeError, OverflowError, ZeroDivisionError) as error:
            self._error(f'scene not convertible: {error}')
            return False
        try:
            report = self.core.update(scene)
        except Exception as error:  # noqa: BLE001 - the node must survive any input
            self._error(f'scene at {scene.stamp:.3f} s not usable: {type(error).__name__}: {error}')
            return False
        self.statistics.scene(scene.stamp, report, stale=stale)
        return True

    def _on_plan(self, message) -> None:
        plan = plan_from_message(message)
        withdrawn = not len(plan.time_from_start)
        problem = '' if withdrawn else check_plan(plan)
        with self._lock:
            self.statistics.plan(f'plan of vehicle {plan.vehicle_id}: {problem}' if problem else '')
            if withdrawn:
                self._plan = None
            elif not problem:
                self._plan = plan
            # a bad plan is not used, and the previous plan stays in place
        if problem:
            self.get_logger().warn(f'plan of vehicle {plan.vehicle_id} ignored: {problem}', throttle_duration_sec=5.0)

    def _error(self, text: str) -> None:
        with self._lock:
            self.statistics.error(text)
        self.get_logger().warn(text, throttle_duration_sec=5.0)

    # -- prediction (worker thread) -------------------------------------------------------------
    def _work(self) -> None:
        # OpenMP's thread count is per thread: torch.set_num_threads in __init__ governs the main
        # thread only, and this thread would start with OpenMP's default (one thread per core) for
        # the model's LSTMs and matrix products. On a busy machine that pool's barrier waits stall a
        # prediction by up to a second, so set it here, where the model runs (see docs/ros.md).
        import torch
        torch.set_num_threads(self.options.threads)
        while not self._stop.is_set():
            with self._wake:
                while not self._inbox and not self._stop.is_set():
                    self._wake.wait(timeout=0.5)
                if self._stop.is_set():
                    return
                if self._overflow:
                    self.statistics.overflow(self._overflow)
                    self._overflow = 0
                newest = None  # (header, receipt, plan) of the newest usable scene
                while self._inbox:  # every scene feeds the histories; only the newest is predicted
                    message, received, plan = self._inbox.popleft()
                    if self._update(message, stale=bool(self._inbox)):
                        newest = (message.header, received, plan)
                if newest is not None and newest[2] is not None:
                    problem = self.core.plan_problem(newest[2])
                    if problem:
                        self.statistics.plan_unused(problem)
                        newest = (newest[0], newest[1], None)
                core = self.core  # only this thread predicts; the others change its config under the lock
            if newest is None:
                continue
            header, received, plan = newest
            try:
                forecast, left_out = core.publishable(core.predict(plan))
                if left_out:
                    with self._lock:
                        self.statistics.unpublished(left_out)
                options = self.options
                if options.frame_id:
                    header.frame_id = options.frame_id
                message = prediction_message(forecast, header, core.model_name, core.model_version,
                                             time.perf_counter() - received)
                self._predictions.publish(message)
                with self._lock:
                    self.statistics.prediction(message.compute_time.sec + 1e-9 * message.compute_time.nanosec)
                if self._markers.get_subscription_count() > 0:
                    markers, self._markers_shown = markers_message(
                        forecast, header, options.marker_samples, options.marker_stride, self._markers_shown)
                    self._markers.publish(markers)
            except Exception as error:  # noqa: BLE001 - keep predicting the next scenes
                if self._stop.is_set() or not rclpy.ok(context=self.context):
                    return
                self._error(f'prediction failed: {type(error).__name__}: {error}')

    # -- diagnostics ---------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        with self._lock:
            level, text, values = self.statistics.status([
                ('model', self.core.model_name), ('model_version', self.core.model_version),
                ('checkpoint', self.checkpoint), ('samples', self.config.samples),
                ('horizon_steps', self.config.horizon_steps),
                ('short_histories', ' '.join(str(i) for i in self.core.short_histories()))])
        status = diagnostic_status(f'{self.get_fully_qualified_name()}: prediction', level, text, values,
                                   hardware_id=self.core.model_name)
        array = self._DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(array)

    def destroy_node(self) -> None:
        """Stop the worker (waiting for a prediction in progress), then the node."""
        self._stop.set()
        with self._wake:
            self._wake.notify_all()
        self._worker.join(timeout=SHUTDOWN_WAIT)
        if self._worker.is_alive():
            # a prediction that cannot end in time: leaving the thread to interpreter shutdown
            # would abort the process from inside torch, so end it here (it holds no data)
            print(f'[predictor] a prediction still running after {SHUTDOWN_WAIT:g} s; exiting without it',
                  file=sys.stderr, flush=True)
            sys.stdout.flush()
            os._exit(0)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the predictor node until SIGINT/SIGTERM; returns the exit code (2 for a bad model or parameter)."""
    from nidm_ros.learning.checkpoint import CheckpointError

    return run_node('predictor', PredictorNode, args, (ConfigError, ValueError, FileNotFoundError, CheckpointError),
                    large_messages=True)


if __name__ == '__main__':
    sys.exit(main())
