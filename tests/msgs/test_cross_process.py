"""A custom message published by one process is received by another over DDS (localhost only)."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from nidm_msgs.msg import PredictionArray, TrafficScene, VehiclePrediction, VehicleState

REPOSITORY = Path(__file__).resolve().parents[2]
PUBLISHER = """
import rclpy
from rclpy.executors import ExternalShutdownException
from nidm_msgs.msg import PredictionArray, TrafficScene, VehiclePrediction, VehicleState

rclpy.init()
node = rclpy.create_node('nidm_msgs_test_publisher')
scenes = node.create_publisher(TrafficScene, '/test/scene', 10)
predictions = node.create_publisher(PredictionArray, '/test/predictions', 10)
count = 0
def tick():
    global count
    scene = TrafficScene()
    scene.header.frame_id = 'map'
    scene.header.stamp.sec = count
    scene.vehicles = [VehicleState(id=7, lane=VehicleState.RAMP_LANE, position=123.5, speed=25.0,
                                   merge_state=VehicleState.MERGING)]
    scenes.publish(scene)
    p = VehiclePrediction(vehicle_id=7, samples=2, steps=2, position=[1., 2, 3, 4, 5, 6])
    predictions.publish(PredictionArray(model_name='nidm', predictions=[p]))
    count += 1
node.create_timer(0.05, tick)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
finally:
    node.destroy_node()
    rclpy.try_shutdown()
"""


def test_custom_messages_cross_processes():
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    env = {**os.environ, 'PYTHONPATH': str(REPOSITORY)}
    publisher = subprocess.Popen([sys.executable, '-c', PUBLISHER], env=env, cwd=REPOSITORY,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    received = {'scene': [], 'prediction': []}
    try:
        node = rclpy.create_node('nidm_msgs_test_subscriber', context=context)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(TrafficScene, '/test/scene', received['scene'].append, qos)
        node.create_subscription(PredictionArray, '/test/predictions', received['prediction'].append, qos)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 20  # discovery sometimes takes ~3 s
        while (len(received['scene']) < 3 or len(received['prediction']) < 3) and time.monotonic() < deadline:
            assert publisher.poll() is None, publisher.communicate()[1]
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        publisher.send_signal(signal.SIGINT)
        _, stderr = publisher.communicate(timeout=20)
    assert len(received['scene']) >= 3 and len(received['prediction']) >= 3, stderr
    scene = received['scene'][-1]
    assert scene.header.stamp.sec >= 2 and scene.header.frame_id == 'map'
    assert scene.vehicles[0].id == 7 and scene.vehicles[0].merge_state == VehicleState.MERGING
    prediction = received['prediction'][-1].predictions[0]
    assert isinstance(prediction, VehiclePrediction) and list(prediction.position) == [1, 2, 3, 4, 5, 6]
    assert publisher.returncode == 0, stderr
