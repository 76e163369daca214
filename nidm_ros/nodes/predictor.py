"""
The predictor node: K sampled 5 s futures of every vehicle of each scene, jointly, with a
shipped model (NIDM by default), with attention and IDM parameter estimates.

Subscribes to /nidm/scene (nidm_msgs/TrafficScene) and /nidm/merge_plan (nidm_msgs/MergePlan,
optional: the planner's candidate trajectory of the merging vehicle). Publishes
/nidm/predictions (nidm_msgs/PredictionArray, reliable keep-last 1, stamp of the scene),
/nidm/prediction_markers (visualization_msgs/MarkerArray of sampled paths, only while someone
subscribes) and /diagnostics (diagnostic_msgs/DiagnosticArray: latency, dropped scenes,
rejected vehicles and plans with reasons, history resets).

Every scene updates the histories (in the subscription callback, about a millisecond); a
worker thread predicts the newest scene from a snapshot. Scenes that arrive while it works are
never predicted (counted as dropped, stale), so latency and memory stay bounded under any load.
Bad input (NaN, negative speeds, duplicate ids, time going backwards, ...) is left out with a
reason by the core; the node keeps publishing for the rest.

Parameters: the fields of nidm_ros.prediction.service.PredictorConfig (model, checkpoint,
samples, horizon_steps, max_vehicles, seed) and of PredictorOptions below.

Examples:
  ros2 run nidm_ros predictor
  ros2 run nidm_ros predictor --ros-args -p model:=cvae -p samples:=10
  ros2 run nidm_ros predictor --ros-args -p checkpoint:=/path/to/model.pt
"""

from __future__ import annotations

import re
import sys
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from nidm_ros.nodes import topics
from nidm_ros.nodes.conversions import (diagnostic_status, markers_message, plan_from_message, prediction_message,
                                        scene_from_message)
from nidm_ros.nodes.model_files import resolve_checkpoint
from nidm_ros.nodes.params import declare_config
from nidm_ros.prediction.service import PredictorConfig, ScenePredictor, check_plan
from nidm_ros.sim.config import ConfigError

NUMBER = re.compile(r'-?\d+(?:\.\d+)?(?:e[-+]?\d+)?')
"""Numbers in a reason, replaced by N to count reasons by kind."""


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


@dataclass
class PredictorStatistics:
    """What the node counts for /diagnostics (totals, and the latencies of the last period)."""

    received: int = 0
    predicted: int = 0
    dropped: int = 0
    """Scenes never predicted because a newer one arrived first (stale)."""
    rejected: int = 0
    """Vehicles left out of their scene."""
    rejections: Counter = field(default_factory=Counter)
    """Reason (numbers as N) -> vehicles."""
    last_rejection: str = ''
    resets: Counter = field(default_factory=Counter)
    """History resets by reason (numbers as N)."""
    last_reset: str = ''
    plans: int = 0
    plans_rejected: int = 0
    last_plan_problem: str = ''
    errors: int = 0
    last_error: str = ''
    latencies: deque = field(default_factory=lambda: deque(maxlen=1000))
    """Receipt-to-publication seconds of recent predictions."""
    period_dropped: int = 0
    period_rejected: int = 0
    period_errors: int = 0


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
        self.statistics = PredictorStatistics()
        self._lock = threading.RLock()
        """Guards the core's histories, the newest scene and the statistics."""
        self._wake = threading.Condition(self._lock)
        self._newest = None  # (header, receipt perf_counter, plan) of the newest scene not yet predicted
        self._unpredicted = 0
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
        try:
            scene = scene_from_message(message)
        except (ValueError, TypeError, OverflowError) as error:
            self._error(f'scene not convertible: {error}')
            return
        with self._lock:
            s = self.statistics
            s.received += 1
            try:
                report = self.core.update(scene)
            except Exception as error:  # noqa: BLE001 - the node must survive any input
                self._error(f'scene e{scene.episode} s{scene.step} not usable: {type(error).__name__}: {error}')
                return
            for vehicle_id, reason in report.rejected.items():
                s.rejections[NUMBER.sub('N', reason)] += 1
                s.last_rejection = f'episode {scene.episode} step {scene.step}: vehicle {vehicle_id}: {reason}'
            s.rejected += len(report.rejected)
            s.period_rejected += len(report.rejected)
            if report.reset:
                s.resets[NUMBER.sub('N', report.reset)] += 1
                s.last_reset = f'episode {scene.episode} step {scene.step}: {report.reset}'
            if self._unpredicted:
                s.dropped += 1
                s.period_dropped += 1
            self._unpredicted += 1
            self._newest = (message.header, received, self._plan)
            self._wake.notify()

    def _on_plan(self, message) -> None:
        plan = plan_from_message(message)
        with self._lock:
            self.statistics.plans += 1
            if len(plan.time_from_start) == 0:
                self._plan = None  # a plan without points withdraws the previous one
                return
            problem = check_plan(plan)
            if problem:
                self.statistics.plans_rejected += 1
                self.statistics.last_plan_problem = f'plan of vehicle {plan.vehicle_id}: {problem}'
                self._plan = None
            else:
                self._plan = plan

    def _error(self, text: str) -> None:
        with self._lock:
            self.statistics.errors += 1
            self.statistics.period_errors += 1
            self.statistics.last_error = text
        self.get_logger().warn(text, throttle_duration_sec=5.0)

    # -- prediction (worker thread) -------------------------------------------------------------
    def _work(self) -> None:
        while not self._stop.is_set():
            with self._wake:
                while self._newest is None and not self._stop.is_set():
                    self._wake.wait(timeout=0.5)
                if self._stop.is_set():
                    return
                header, received, plan = self._newest
                core = self.core.snapshot()  # the newest scene and its histories, as of now
                self._newest, self._unpredicted = None, 0
            try:
                forecast = core.predict(plan)
                if self.options.frame_id:
                    header.frame_id = self.options.frame_id
                message = prediction_message(forecast, header, core.model_name, core.model_version, 0.0)
                message.compute_time = time.perf_counter() - received
                self._predictions.publish(message)
                with self._lock:
                    self.statistics.predicted += 1
                    self.statistics.latencies.append(message.compute_time)
                if self._markers.get_subscription_count() > 0:
                    self._markers.publish(markers_message(forecast, header, self.options.marker_samples,
                                                          self.options.marker_stride))
            except Exception as error:  # noqa: BLE001 - keep predicting the next scenes
                if self._stop.is_set() or not rclpy.ok(context=self.context):
                    return
                self._error(f'prediction failed: {type(error).__name__}: {error}')

    # -- diagnostics ---------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus

        with self._lock:
            s = self.statistics
            latencies = np.asarray(s.latencies, np.float64) * 1000.0
            problems = []
            if s.period_errors:
                problems.append(f'{s.period_errors} errors: {s.last_error}')
            if s.period_rejected:
                problems.append(f'{s.period_rejected} vehicles rejected: {s.last_rejection}')
            if s.period_dropped:
                problems.append(f'{s.period_dropped} stale scenes dropped')
            level = DiagnosticStatus.ERROR if s.period_errors else DiagnosticStatus.WARN if problems \
                else DiagnosticStatus.OK
            values = [
                ('model', self.core.model_name), ('model_version', self.core.model_version),
                ('checkpoint', self.checkpoint), ('samples', self.config.samples),
                ('horizon_steps', self.config.horizon_steps),
                ('scenes_received', s.received), ('scenes_predicted', s.predicted), ('scenes_dropped', s.dropped),
                ('latency_ms_p50', _quantile(latencies, 0.5)), ('latency_ms_p99', _quantile(latencies, 0.99)),
                ('latency_ms_max', _quantile(latencies, 1.0)),
                ('vehicles_rejected', s.rejected),
                ('rejections', '; '.join(f'{reason}: {n}' for reason, n in s.rejections.most_common())),
                ('last_rejection', s.last_rejection),
                ('history_resets', sum(s.resets.values())),
                ('resets', '; '.join(f'{reason}: {n}' for reason, n in s.resets.most_common())),
                ('last_reset', s.last_reset),
                ('short_histories', ' '.join(str(i) for i in self.core.short_histories())),
                ('plans_received', s.plans), ('plans_rejected', s.plans_rejected),
                ('last_plan_problem', s.last_plan_problem),
                ('errors', s.errors), ('last_error', s.last_error),
            ]
            s.period_dropped = s.period_rejected = s.period_errors = 0
        status = diagnostic_status(f'{self.get_name()}: prediction', level, '; '.join(problems) or 'ok', values,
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


def _quantile(values: np.ndarray, q: float) -> str:
    return f'{np.quantile(values, q):.1f}' if len(values) else ''


def main(args: list[str] | None = None) -> int:
    """Run the predictor node until SIGINT/SIGTERM; returns the exit code (2 for a bad model or parameter)."""
    from nidm_ros.learning.checkpoint import CheckpointError

    rclpy.init(args=args)
    node = None
    try:
        node = PredictorNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, ValueError, FileNotFoundError, CheckpointError) as error:
        print(f'predictor: {error}', file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
