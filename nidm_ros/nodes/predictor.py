"""
The predictor node: K sampled 5 s futures of every vehicle of each scene, jointly, with a
shipped model (NIDM by default), with attention and IDM parameter estimates.

Subscribes to /nidm/scene (nidm_msgs/TrafficScene) and /nidm/merge_plan (nidm_msgs/MergePlan,
optional: the planner's candidate trajectory of the merging vehicle). Publishes
/nidm/predictions (nidm_msgs/PredictionArray, reliable keep-last 1, stamp of the scene),
/nidm/prediction_markers (visualization_msgs/MarkerArray of sampled paths, only while someone
subscribes) and /diagnostics (diagnostic_msgs/DiagnosticArray: latency, dropped scenes,
rejected vehicles and plans with reasons, history resets).

The subscription callback only queues each scene (at most INBOX scenes; older ones are dropped
and counted); a worker thread takes all queued scenes, updates the histories with every one of
them (a fraction of a millisecond each) and predicts the newest. Scenes that arrive while it
predicts are never predicted (counted as dropped, stale), so latency and memory stay bounded
under any load, and the executor thread stays free for the next messages (the prediction kernel
releases the GIL).
Bad input (NaN, negative speeds, duplicate ids, time going backwards, ...) is left out with a
reason by the core; the node keeps publishing for the rest.

Parameters: the fields of nidm_ros.prediction.service.PredictorConfig (model, checkpoint,
samples, horizon_steps, max_vehicles, seed, fused) and of PredictorOptions below.

Examples:
  ros2 run nidm_ros predictor
  ros2 run nidm_ros predictor --ros-args -p model:=cvae -p samples:=10
  ros2 run nidm_ros predictor --ros-args -p checkpoint:=/path/to/model.pt
"""

from __future__ import annotations

import collections
import sys
import threading
import time
from dataclasses import dataclass

import rclpy
from rclpy.node import Node

from nidm_ros.nodes import topics
from nidm_ros.nodes.conversions import (diagnostic_status, markers_message, plan_from_message, prediction_message,
                                        scene_from_message)
from nidm_ros.nodes.diagnostics import PredictorStatistics
from nidm_ros.nodes.model_files import resolve_checkpoint
from nidm_ros.nodes.lifecycle import run_node
from nidm_ros.nodes.params import declare_config
from nidm_ros.prediction.service import PredictorConfig, ScenePredictor, check_plan
from nidm_ros.sim.config import ConfigError

INBOX = 200
"""Scenes queued for the worker at most (20 s at 10 Hz); beyond, the oldest are dropped."""


@dataclass(frozen=True)
class PredictorOptions:
    """The predictor node's own parameters (the model's are PredictorConfig's)."""

    marker_samples: int = 5
    """Sampled paths per vehicle drawn in /nidm/prediction_markers (0: all K)."""
    marker_stride: int = 5
    """Draw every marker_stride-th predicted step of a path."""
    diagnostics_period: float = 1.0
    """Seconds between /diagnostics messages (wall clock)."""
    threads: int = 1
    """torch intra-op threads of the model (1 is fastest for a scene's small batches)."""
    frame_id: str = ''
    """frame_id of the outputs; '' keeps the scene's."""


class PredictorNode(Node):
    """Scenes in, predictions out; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__('predictor', **kwargs)
        self.config = declare_config(self, PredictorConfig).validate()
        self.options = declare_config(self, PredictorOptions)
        import torch
        torch.set_num_threads(max(1, self.options.threads))
        self.checkpoint = resolve_checkpoint(self.config.model, self.config.checkpoint)
        self.core = ScenePredictor.from_checkpoint(str(self.checkpoint), self.config)
        warm = self.core.warm_up()  # compiles (or loads) the fused kernel before the first scene
        if warm > 1.0:
            self.get_logger().info(f'prediction kernel ready in {warm:.1f} s')
        self.statistics = PredictorStatistics()
        self._lock = threading.RLock()
        """Guards the core's histories, the newest scene and the statistics."""
        self._wake = threading.Condition(self._lock)
        self._inbox = collections.deque()  # (message, receipt perf_counter, plan) of scenes not yet read
        self._overflow = 0  # scenes dropped from a full inbox, not yet counted
        self._plan = None
        self._stop = threading.Event()

        from nidm_msgs.msg import MergePlan, PredictionArray, TrafficScene
        from diagnostic_msgs.msg import DiagnosticArray
        from visualization_msgs.msg import MarkerArray
        self._DiagnosticArray = DiagnosticArray
        self._predictions = self.create_publisher(PredictionArray, topics.PREDICTIONS, topics.prediction_qos())
        self._markers = self.create_publisher(MarkerArray, topics.MARKERS, topics.prediction_qos())
        self._diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, topics.diagnostics_qos())
        self.create_subscription(TrafficScene, topics.SCENE, self._on_scene, topics.scene_qos())
        self.create_subscription(MergePlan, topics.MERGE_PLAN, self._on_plan, topics.prediction_qos())
        self.create_timer(self.options.diagnostics_period, self._publish_diagnostics)
        self._worker = threading.Thread(target=self._work, name='predictor worker', daemon=True)
        self._worker.start()
        self.get_logger().info(f'{self.core.model_name} ({self.checkpoint}), {self.config.samples} samples x '
                               f'{self.config.horizon_steps} steps; {topics.SCENE} -> {topics.PREDICTIONS}')

    # -- input ---------------------------------------------------------------------------------
    def _on_scene(self, message) -> None:
        received = time.perf_counter()
        with self._lock:
            if len(self._inbox) >= INBOX:
                self._inbox.popleft()
                self._overflow += 1
            self._inbox.append((message, received, self._plan))
            self._wake.notify()

    def _update(self, message, stale: bool) -> bool:
        """Record one scene in the core's histories (worker thread, lock held); False if unusable."""
        try:
            scene = scene_from_message(message)
        except (ValueError, TypeError, OverflowError) as error:
            self._error(f'scene not convertible: {error}')
            return False
        try:
            report = self.core.update(scene)
        except Exception as error:  # noqa: BLE001 - the node must survive any input
            self._error(f'scene e{scene.episode} s{scene.step} not usable: {type(error).__name__}: {error}')
            return False
        self.statistics.scene(scene.episode, scene.step, report, stale=stale)
        return True

    def _on_plan(self, message) -> None:
        plan = plan_from_message(message)
        problem = check_plan(plan) if len(plan.time_from_start) else ''
        with self._lock:
            self.statistics.plan(f'plan of vehicle {plan.vehicle_id}: {problem}' if problem else '')
            # a plan without points withdraws the previous one; a bad plan is not used
            self._plan = plan if len(plan.time_from_start) and not problem else None

    def _error(self, text: str) -> None:
        with self._lock:
            self.statistics.error(text)
        self.get_logger().warn(text, throttle_duration_sec=5.0)

    # -- prediction (worker thread) -------------------------------------------------------------
    def _work(self) -> None:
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
                core = self.core  # only this thread changes it; the diagnostics timer only reads
            if newest is None:
                continue
            header, received, plan = newest
            try:
                forecast = core.predict(plan)
                if self.options.frame_id:
                    header.frame_id = self.options.frame_id
                message = prediction_message(forecast, header, core.model_name, core.model_version, 0.0)
                message.compute_time = time.perf_counter() - received
                self._predictions.publish(message)
                with self._lock:
                    self.statistics.prediction(message.compute_time)
                if self._markers.get_subscription_count() > 0:
                    self._markers.publish(markers_message(forecast, header, self.options.marker_samples,
                                                          self.options.marker_stride))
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
        status = diagnostic_status(f'{self.get_name()}: prediction', level, text, values,
                                   hardware_id=self.core.model_name)
        array = self._DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(array)

    def destroy_node(self) -> None:
        """Stop the worker, then the node."""
        self._stop.set()
        with self._wake:
            self._wake.notify_all()
        self._worker.join(timeout=5.0)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the predictor node until SIGINT/SIGTERM; returns the exit code (2 for a bad model or parameter)."""
    from nidm_ros.learning.checkpoint import CheckpointError

    return run_node('predictor', PredictorNode, args, (ConfigError, ValueError, FileNotFoundError, CheckpointError))


if __name__ == '__main__':
    sys.exit(main())
