"""
Check that the predictor keeps up with a 10 Hz stream next to a CPU-heavy neighbour.

It is started as the README starts it (`ros2 run nidm_ros predictor`, the shipped NIDM, no
OMP_NUM_THREADS or the like).

Its worker thread once ran the model's LSTMs and matrix products on an OpenMP pool of one thread
per core (torch.set_num_threads in the main thread does not govern another thread's pool); beside
a training-like job that pool's barriers stalled predictions by half a second and more, and about
half the scenes of a 10 Hz episode were never predicted.
"""

import os
import subprocess
import sys
import time

import numpy as np

from nidm_ros.nodes import topics
from nidm_ros.nodes.conversions import stamp_nanoseconds
from tests.nodes.helpers import simulator_scenes

SCENES = 100
"""10 s at 10 Hz."""
NEIGHBOUR = """
import sys, time, torch
torch.set_num_threads(2)  # a training-like job on both cores
a, b = torch.randn(512, 512), torch.randn(512, 512)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    (a @ b).sum()
"""


def threads(pid: int) -> int:
    return len(os.listdir(f'/proc/{pid}/task'))


def test_a_10_hz_stream_is_predicted_in_full_next_to_a_cpu_heavy_neighbour(start_node, probe, monkeypatch):
    from nidm_msgs.msg import PredictionArray, TrafficScene

    for name in ('OMP_NUM_THREADS', 'MKL_NUM_THREADS', 'OPENBLAS_NUM_THREADS'):
        monkeypatch.delenv(name, raising=False)  # the documented way: nothing of the sort is set
    received: dict[int, float] = {}
    probe.node.create_subscription(
        PredictionArray, topics.PREDICTIONS,
        lambda m: received.setdefault(stamp_nanoseconds(m.header.stamp), time.perf_counter()), topics.prediction_qos())
    publisher = probe.publisher(topics.SCENE, TrafficScene, topics.scene_qos())
    predictor = start_node('predictor')  # shipped NIDM, 20 samples x 5 s
    predictor.wait_for_output('-> /nidm/predictions')
    probe.spin_until(lambda: publisher.get_subscription_count() > 0, timeout=30, what='the predictor subscribing')
    scenes = simulator_scenes(episodes=1, steps=SCENES, vehicle_counts=(6,))
    neighbour = subprocess.Popen([sys.executable, '-c', NEIGHBOUR, '60'])
    try:
        probe.spin_for(1.0)
        before = threads(predictor.process.pid)
        sent, started = {}, time.perf_counter()
        for i, scene in enumerate(scenes):
            due = started + 0.1 * i
            probe.spin_for(max(0.0, due - time.perf_counter()))
            sent[stamp_nanoseconds(scene.header.stamp)] = time.perf_counter()
            publisher.publish(scene)
        probe.spin_until(lambda: len(received) >= len(scenes), timeout=10, what='every prediction')
        after = threads(predictor.process.pid)
    finally:
        neighbour.kill()
        neighbour.wait()
    latency = np.array([received[stamp] - sent[stamp] for stamp in sent]) * 1000.0
    assert set(received) >= set(sent)  # every scene predicted: none dropped as stale
    assert after == before, 'the worker started a thread pool of its own'
    assert np.quantile(latency, 0.99) < 100.0, f'p99 {np.quantile(latency, 0.99):.0f} ms exceeds the scene period'
