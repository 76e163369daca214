"""
The ROS path alone: a node that answers every TrafficScene with a prebuilt PredictionArray.

bench_ros_latency.py starts it, before the predictor, as the baseline of its end-to-end latency:
the same scenes, the same transport (the predictor's shipped Fast DDS profile), the same topics and
QoS, a reply of the same size (a real prediction of the same scene size, serialised by the bench),
and no model. What the predictor's latency has above this baseline is the node's own work: the
scene's conversion, the histories, the prediction and its conversion.

Modes:
- callback: the reply is published from the subscription callback;
- worker: the callback queues the scene's header and a worker thread publishes, as the predictor's
  callback hands each scene to its worker (the handoff between the threads is part of the path).

Run: python bench/ros_echo.py TEMPLATE {callback,worker}  (TEMPLATE: a serialised PredictionArray)
"""

from __future__ import annotations

from pathlib import Path
import sys
import threading

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the source tree

MODES = ('callback', 'worker')


def main() -> int:
    template_path, mode = sys.argv[1], sys.argv[2]
    if mode not in MODES:
        raise SystemExit(f'ros_echo: mode must be one of {", ".join(MODES)}, got {mode!r}')
    from nidm_ros.nodes.transport import use_large_message_profile
    use_large_message_profile()  # as the predictor's run_node does
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.serialization import deserialize_message

    from nidm_msgs.msg import PredictionArray, TrafficScene
    from nidm_ros.nodes import topics

    reply = deserialize_message(Path(template_path).read_bytes(), PredictionArray)
    rclpy.init()
    node = rclpy.create_node('ros_echo')
    publisher = node.create_publisher(PredictionArray, topics.PREDICTIONS, topics.prediction_qos())
    wake = threading.Condition()
    inbox: list = []

    def answer(header) -> None:
        reply.header = header
        reply.scene_stamp = header.stamp
        publisher.publish(reply)

    def on_scene(message) -> None:
        if mode == 'callback':
            answer(message.header)
            return
        with wake:
            inbox.append(message.header)
            wake.notify()

    def work() -> None:
        while True:
            with wake:
                while not inbox:
                    wake.wait(timeout=0.5)
                header = inbox.pop()
                inbox.clear()
            answer(header)

    if mode == 'worker':
        threading.Thread(target=work, name='echo worker', daemon=True).start()
    node.create_subscription(TrafficScene, topics.SCENE, on_scene, topics.scene_qos())
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
