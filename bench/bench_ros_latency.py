"""
End-to-end latency of the predictor node over DDS, its highest scene rate, its memory under overload.

The latency is measured at 10 Hz next to a CPU-heavy neighbour; the rate is the highest it sustains.

Run (after bash scripts/setup.sh, which installs the code it measures; in a shell where
`. scripts/env.sh` was sourced, or with .venv/bin/python):
  python bench/bench_ros_latency.py [--model nidm] [--vehicles 6] [--count 100] [--no-fused] [--fastdds-defaults]
                                   [--json [PATH]]

Starts the predictor as the README does, `ros2 run nidm_ros predictor` (the shipped model, K = 20
samples, 5 s horizon by default), with no OMP_NUM_THREADS or any other variable a user would not
set (any such variable of this shell is removed), in a private ROS domain with discovery on
localhost, and publishes scenes of one simulated episode (6 vehicles by default) from this process:

0. the ROS path alone, the latency's baseline: bench/ros_echo.py answers each scene with a prebuilt
   PredictionArray of the same size (the predictor's reply to one of these scenes), over the same
   transport, topics and QoS, from its subscription callback and through a worker thread as the
   predictor does; one scene at a time, p50 / p99 (what the predictor has above it is its own work);
1. latency: one scene at a time; time from publishing a scene to receiving its prediction
   (matched by stamp), p50 / p99 / max, next to the predictor's own compute_time and the core's
   predict() timed in this process on the same scenes before the node starts, one after the other and
   at one scene per 100 ms (what DDS and the node add to the paced core);
2. 10 Hz: the simulator's rate for 20 s, first alone (the baseline), then next to a CPU-heavy
   neighbour (a torch matmul loop on two threads, as a training job): scenes predicted, latency
   p50 / p99 / max, and their ratio to the baseline measured in the same run;
3. rate: scenes at increasing rates for a few seconds each; the highest rate at which every
   scene was predicted (none dropped as stale);
4. overload: scenes at 10x that rate; the predictor's RSS before and after, and the latency of
   the predictions it still publishes (the newest scene wins, so it stays bounded).

Target on the 2-core CI machine: p99 <= 25 ms for 6 vehicles x 20 samples x 5 s, and every scene of
the 10 Hz stream predicted next to the neighbour.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import random
import shutil
import signal
import subprocess
import sys
import time

import common
import numpy as np
from numpy.typing import NDArray

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the source tree

TARGETS_P99_MS = {6: 10.0, 50: 25.0}
"""Issue 11's end-to-end p99 targets by the vehicles in the scene (x 20 samples); larger scenes are held to 50's."""
RATES = (1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0)
STREAM_SECONDS = 20.0
"""Length of each 10 Hz stream (200 scenes)."""
THREAD_VARIABLES = ('OMP_NUM_THREADS', 'MKL_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'NUMBA_NUM_THREADS')
"""Variables a user would not set: removed from the predictor's environment."""
NEIGHBOUR = """
import sys, time, torch
torch.set_num_threads(2)  # a training-like job on both cores
a, b = torch.randn(512, 512), torch.randn(512, 512)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    (a @ b).sum()
"""


def rss_mib(pid: int) -> float:
    """Resident memory of a process [MiB] (Linux)."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    return float('nan')


def make_scenes(vehicles: int, count: int, seed: int):
    """Return the TrafficScene messages of one simulated episode with this many vehicles (at most 200 steps)."""
    from nidm_ros.nodes.conversions import scene_message
    from nidm_ros.sim import SimConfig, spawn, step
    from nidm_ros.sim.config import with_overrides

    steps = min(200, count)
    overrides = {'scenario.vehicle_counts': [vehicles], 'scenario.steps': steps}
    if vehicles > 7:  # a longer column of main-road cars, the lead one near the road's end
        overrides['scenario.lead_position'] = 480.0
    config = with_overrides(SimConfig(), overrides)
    state, drivers = spawn(config, seed, [0])
    previous, scenes = state.position * 0.0, []
    for t in range(steps):
        after, record = step(state, drivers, config)
        scenes.append(scene_message(state, drivers, previous, (after.lateral - state.lateral) / 0.1, 0, 0,
                                    t * 100_000_000, 'map', 0.1))
        state, previous = after, record.accel
    return scenes


def core_timing(checkpoint: Path, scenes, samples: int, horizon: int, repeats: int,
                fused: bool = True, period: float = 0.0) -> list[float]:
    """
    predict() of the core on the same scenes, in this process [s]; fused=False: the generic rollout.

    :param period: 0: one prediction after the other; else one scene every `period` seconds, as a node
        sees them (a core that idles between predictions runs them slower on this kind of machine).
    """
    import torch

    from nidm_ros.nodes.conversions import scene_from_message
    from nidm_ros.prediction.service import PredictorConfig, ScenePredictor

    torch.set_num_threads(1)
    config = PredictorConfig(samples=samples, horizon_steps=horizon, fused=fused)
    core = ScenePredictor.from_checkpoint(str(checkpoint), config)
    core.warm_up()  # as the node does before its first scene
    times = []
    due = time.perf_counter()
    for i, message in enumerate(scenes[:30 + repeats]):
        core.update(scene_from_message(message))
        if i >= 30:
            due += period
            time.sleep(max(0.0, due - time.perf_counter()))
            started = time.perf_counter()
            core.predict()
            times.append(time.perf_counter() - started)
    return times


class Bench:
    """The probe node: publishes scenes, receives predictions and diagnostics."""

    def __init__(self):
        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy

        from nidm_msgs.msg import PredictionArray, TrafficScene
        from nidm_ros.nodes import topics

        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node('latency_bench')
        self.scenes = self.node.create_publisher(TrafficScene, topics.SCENE, topics.scene_qos())
        self.sent: dict[int, float] = {}
        self.received: list[tuple[int, float, float]] = []  # (stamp ns, latency s, compute_time s)
        self.diagnostics: dict[str, str] = {}
        self.node.create_subscription(PredictionArray, topics.PREDICTIONS, self._on_prediction, topics.prediction_qos())
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics,
                                      topics.diagnostics_qos())

    def _on_prediction(self, message) -> None:
        now = time.perf_counter()
        stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
        if stamp in self.sent:
            self.received.append((stamp, now - self.sent[stamp],
                                  message.compute_time.sec + 1e-9 * message.compute_time.nanosec))

    def _on_diagnostics(self, message) -> None:
        self.diagnostics = {kv.key: kv.value for kv in message.status[0].values}

    def spin(self, seconds: float) -> None:
        deadline = time.perf_counter() + seconds
        while time.perf_counter() < deadline:
            # the wait wakes on arrival, so a long timeout adds no latency (and no busy polling next to the node)
            self.rclpy.spin_once(self.node, timeout_sec=max(0.0, min(0.05, deadline - time.perf_counter())))

    def publish(self, message) -> None:
        stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
        self.sent[stamp] = time.perf_counter()
        self.scenes.publish(message)

    def wait_for(self, condition, timeout: float) -> bool:
        deadline = time.perf_counter() + timeout
        while not condition():
            if time.perf_counter() > deadline:
                return False
            self.rclpy.spin_once(self.node, timeout_sec=0.05)
        return True


def restamped(scenes, offset_steps: int):
    """Return the scenes again with stamps (and steps) moved on, so histories continue across phases."""
    from rclpy.serialization import deserialize_message, serialize_message

    from nidm_msgs.msg import TrafficScene
    from nidm_ros.nodes.conversions import set_stamp

    out = []
    for i, scene in enumerate(scenes):
        message = deserialize_message(serialize_message(scene), TrafficScene)
        set_stamp(message.header.stamp, (offset_steps + i) * 100_000_000)
        out.append(message)
    return out


def stream_at(bench: Bench, scenes, offset: int, rate: float) -> dict:
    """Publish scenes at `rate` Hz; what was predicted and with which latency."""
    batch = restamped(scenes, offset)
    bench.received.clear()
    started = time.perf_counter()
    for i, message in enumerate(batch):
        bench.spin(max(0.0, started + i / rate - time.perf_counter()))
        bench.publish(message)
    bench.spin(2.0)
    stamps = {m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in batch}
    latency = np.array([r[1] for r in bench.received if r[0] in stamps]) * 1e3
    return {'scenes': len(batch), 'predicted': len(stamps & {r[0] for r in bench.received}),
            'latency_ms': {'p50': float(np.median(latency)), 'p99': float(np.quantile(latency, 0.99)),
                           'max': float(latency.max())} if len(latency) else {}}


def reply_template(checkpoint: Path, scenes, samples: int, horizon: int, path: Path) -> int:
    """Serialise to `path` the PredictionArray the predictor publishes for scene 30 (after 30 of history); its bytes."""
    from rclpy.serialization import serialize_message

    from nidm_ros.nodes.conversions import prediction_message, scene_from_message
    from nidm_ros.prediction.service import PredictorConfig, ScenePredictor

    core = ScenePredictor.from_checkpoint(str(checkpoint), PredictorConfig(samples=samples, horizon_steps=horizon))
    for message in scenes[:31]:
        core.update(scene_from_message(message))
    forecast, _ = core.publishable(core.predict())
    data = serialize_message(prediction_message(forecast, scenes[30].header, core.model_name, core.model_version,
                                                0.0))
    path.write_bytes(data)
    return len(data)


def one_at_a_time(bench: Bench, stream, count: int) -> tuple[NDArray, NDArray]:
    """Publish `count` scenes one after the other, each when the last one's answer arrived: latency, compute [ms]."""
    bench.received.clear()
    for message in stream[:count]:
        before = len(bench.received)
        bench.publish(message)
        if not bench.wait_for(lambda before=before: len(bench.received) > before, timeout=30):
            raise SystemExit('no prediction within 30 s')
        bench.spin(0.005)
    return (np.array([r[1] for r in bench.received]) * 1e3, np.array([r[2] for r in bench.received]) * 1e3)


def ros_path_alone(bench: Bench, env: dict, template: Path, scenes, offset: int, count: int) -> dict:
    """
    Time the latency's baseline: ros_echo.py answering each scene with the template, in each of its modes.

    :return: per mode, the latency p50 / p99 [ms] of `count` scenes (after 30 unmeasured ones).
    """
    results = {}
    for mode in ('callback', 'worker'):
        echo = subprocess.Popen([sys.executable, str(ROOT / 'bench' / 'ros_echo.py'), str(template), mode], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            if not bench.wait_for(lambda: bench.scenes.get_subscription_count() > 0, timeout=60):
                raise SystemExit('ros_echo.py did not subscribe within 60 s')
            stream = restamped(scenes, offset)
            offset += len(scenes) + 100
            one_at_a_time(bench, stream, 30)  # unmeasured: the first messages of a connection are slower
            latency, _ = one_at_a_time(bench, stream[30:], count)
            results[mode] = {'p50': float(np.median(latency)), 'p99': float(np.quantile(latency, 0.99))}
        finally:
            echo.send_signal(signal.SIGINT)
            try:
                echo.wait(timeout=20)
            except subprocess.TimeoutExpired:
                echo.kill()
        if not bench.wait_for(lambda: bench.scenes.get_subscription_count() == 0, timeout=30):
            raise SystemExit('ros_echo.py still subscribed 30 s after it was stopped')
    return results


def installed_copy_is_current() -> bool:
    """Whether the nidm_ros that `ros2 run` starts (the venv's) is this source tree's (scripts/setup.sh)."""
    import hashlib
    import importlib.util

    spec = importlib.util.find_spec('nidm_ros')
    installed = list((Path(sys.prefix) / 'lib').glob('python*/site-packages/nidm_ros'))
    if not installed:
        return False

    def digest(folder: Path) -> str:
        return hashlib.sha256(b''.join(p.read_bytes() for p in sorted(folder.rglob('*.py')))).hexdigest()

    return spec is not None and digest(installed[0]) == digest(ROOT / 'nidm_ros')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--model', default='nidm')
    parser.add_argument('--checkpoint', default='')
    parser.add_argument('--samples', type=int, default=20)
    parser.add_argument('--horizon-steps', type=int, default=50)
    parser.add_argument('--vehicles', type=int, default=6)
    parser.add_argument('--count', type=int, default=100, help='scenes in the latency phase (default 100)')
    parser.add_argument('--rate-seconds', type=float, default=4.0, help='seconds per rate in the rate phase')
    parser.add_argument('--no-fused', action='store_true',
                        help='run the node with fused:=false (the generic joint_rollout), the baseline')
    parser.add_argument('--json', nargs='?', const='-', default=None, metavar='PATH',
                        help='write the figures as JSON to PATH (alone: print them instead of the text)')
    parser.add_argument('--fastdds-defaults', action='store_true',
                        help="the baseline: the predictor on Fast DDS's default 512 KiB shared-memory segment, "
                             'without the profile it ships (nidm_ros/nodes/transport.py), as a user profile would')
    args = parser.parse_args()

    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 100))
    os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    from nidm_ros.nodes.model_files import resolve_checkpoint

    checkpoint = resolve_checkpoint(args.model, args.checkpoint)
    ros2 = shutil.which('ros2') or shutil.which('ros2', path=str(Path(sys.prefix) / 'share' / 'nidm_ros' / 'fallback'))
    if not ros2:
        raise SystemExit('no ros2 command: run bash scripts/setup.sh and . scripts/env.sh')
    if not installed_copy_is_current():
        print('WARNING: the installed nidm_ros differs from this source tree; run bash scripts/setup.sh first',
              file=sys.stderr)
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES and k != 'PYTHONPATH'}
    if args.fastdds_defaults:  # a profile file of the user's own, empty: the node then leaves Fast DDS as it is
        from nidm_ros.nodes.transport import PROFILE_VARIABLES

        empty = Path(os.environ.get('TMPDIR', '/tmp')) / f'bench_fastdds_empty_{os.getpid()}.xml'
        empty.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n'
                         '<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"/>\n')
        env.update({name: str(empty) for name in PROFILE_VARIABLES})
    # the core alone first, before the node starts: its start-up would share the two cores with it
    scenes = make_scenes(args.vehicles, args.count + 40, seed=11)
    core = core_timing(checkpoint, scenes, args.samples, args.horizon_steps, min(args.count, 50),
                       fused=not args.no_fused)  # the core as the node runs it
    paced = core_timing(checkpoint, scenes, args.samples, args.horizon_steps, min(args.count, 50),
                        fused=not args.no_fused, period=0.1)  # one scene per 100 ms, as the simulator sends them
    generic = core_timing(checkpoint, scenes, args.samples, args.horizon_steps, 20, fused=False)
    template = Path(os.environ.get('TMPDIR', '/tmp')) / f'bench_reply_{os.getpid()}.cdr'
    reply_bytes = reply_template(checkpoint, scenes, args.samples, args.horizon_steps, template)
    bench = Bench()
    try:  # the baseline: the ROS path alone, before the predictor starts (it would answer the same scenes)
        ros_alone = ros_path_alone(bench, env, template, scenes, 100_000, args.count)
    except BaseException:
        bench.node.destroy_node()
        bench.rclpy.try_shutdown()
        raise
    finally:
        template.unlink(missing_ok=True)
    log = open(Path(os.environ.get('TMPDIR', '/tmp')) / f'bench_predictor_{os.getpid()}.log', 'w')
    predictor = subprocess.Popen(
        [ros2, 'run', 'nidm_ros', 'predictor', '--ros-args', '-p', f'checkpoint:={checkpoint}',
         '-p', f'samples:={args.samples}', '-p', f'horizon_steps:={args.horizon_steps}',
         '-p', 'diagnostics_period:=0.5', '-p', f'fused:={"false" if args.no_fused else "true"}'],
        env=env, stdout=log, stderr=subprocess.STDOUT)
    results: dict = {'model': str(checkpoint), 'samples': args.samples, 'horizon_steps': args.horizon_steps,
                     'vehicles': args.vehicles, 'fastdds': 'defaults' if args.fastdds_defaults else 'shipped profile',
                     'cpu_count': os.cpu_count(), 'load_average': os.getloadavg(),
                     'core_predict_ms': {'p50': 1e3 * float(np.median(core)),
                                         'p99': 1e3 * float(np.quantile(core, 0.99))},
                     'core_predict_paced_ms': {'p50': 1e3 * float(np.median(paced)),
                                               'p99': 1e3 * float(np.quantile(paced, 0.99))},
                     'core_predict_generic_ms': {'p50': 1e3 * float(np.median(generic))}}
    results['ros_path_alone_ms'] = {**ros_alone, 'reply_bytes': reply_bytes}
    try:
        if not bench.wait_for(lambda: bench.scenes.get_subscription_count() > 0, timeout=120):
            raise SystemExit('the predictor did not subscribe within 120 s:\n' + Path(log.name).read_text()[-2000:])
        # 1. latency, one scene at a time (after 30 scenes of history)
        stream = restamped(scenes, 0)
        for message in stream[:30]:
            bench.publish(message)
            bench.spin(0.01)
        bench.wait_for(lambda: bench.received, timeout=60)
        bench.spin(0.5)
        latency, compute = one_at_a_time(bench, stream[30:], args.count)
        results['latency_ms'] = {'p50': float(np.median(latency)), 'p99': float(np.quantile(latency, 0.99)),
                                 'max': float(latency.max()), 'count': int(len(latency))}
        results['node_compute_time_ms'] = {'p50': float(np.median(compute)), 'p99': float(np.quantile(compute, 0.99))}

        # 2. the simulator's 10 Hz, alone and next to a CPU-heavy neighbour
        offset = 30 + args.count + 100
        count = int(10.0 * STREAM_SECONDS)
        stream_scenes = (scenes * (count // len(scenes) + 1))[:count]
        results['stream_10hz_alone'] = stream_at(bench, stream_scenes, offset, 10.0)
        offset += count + 100
        neighbour = subprocess.Popen([sys.executable, '-c', NEIGHBOUR, str(STREAM_SECONDS + 10.0)],
                                     env={k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES})
        try:
            bench.spin(1.0)
            results['stream_10hz_neighbour'] = stream_at(bench, stream_scenes, offset, 10.0)
        finally:
            neighbour.kill()
            neighbour.wait()
        offset += count + 100

        # 3. the highest rate with every scene predicted
        sustained = 0.0
        rates = {}
        for rate in RATES:
            count = max(3, int(rate * args.rate_seconds))
            batch = restamped((scenes * (count // len(scenes) + 1))[:count], offset)
            offset += count + 100  # a gap: the predictor starts a fresh history, as after a jump
            bench.received.clear()
            started = time.perf_counter()
            for i, message in enumerate(batch):
                bench.spin(max(0.0, started + i / rate - time.perf_counter()))
                bench.publish(message)
            bench.spin(1.0 + results['latency_ms']['max'] / 1e3)
            stamps = {m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in batch}
            predicted = len(stamps & {r[0] for r in bench.received})
            rates[rate] = {'scenes': count, 'predicted': predicted,
                           'latency_ms_p99': float(np.quantile([r[1] for r in bench.received], 0.99) * 1e3)
                           if bench.received else float('nan')}
            if predicted == count:
                sustained = rate
            else:
                break
        results['rates'] = rates
        results['max_rate_without_drops_hz'] = sustained

        # 4. overload: ten times the sustained rate (at least 100 Hz) for 10 s
        overload = max(100.0, 10.0 * max(sustained, 1.0))
        rss_before = rss_mib(predictor.pid)
        count = int(overload * 10)
        batch = restamped((scenes * (count // len(scenes) + 1))[:count], offset)
        bench.received.clear()
        started = time.perf_counter()
        for i, message in enumerate(batch):
            bench.spin(max(0.0, started + i / overload - time.perf_counter()))
            bench.publish(message)
        publishing = time.perf_counter() - started
        bench.spin(2.0)
        rss_after = rss_mib(predictor.pid)
        over = np.array([r[1] for r in bench.received]) * 1e3
        quarter = max(1, len(over) // 4)  # latency early and late in the overload: bounded if it does not grow
        early, late = (float(np.median(part)) if len(part) else float('nan')
                       for part in (over[:quarter], over[-quarter:]))
        results['overload'] = {'rate_hz': overload, 'scenes': count, 'predicted': len(bench.received),
                               'latency_ms_p50': float(np.median(over)) if len(over) else float('nan'),
                               'latency_ms_p99': float(np.quantile(over, 0.99)) if len(over) else float('nan'),
                               'published_hz': count / publishing,
                               'latency_ms_p50_first_quarter': early, 'latency_ms_p50_last_quarter': late,
                               'node_compute_time_ms_p50': float(np.median([r[2] for r in bench.received]) * 1e3)
                               if bench.received else float('nan'),
                               'rss_mib_before': rss_before, 'rss_mib_after': rss_after,
                               'dropped_reported': bench.diagnostics.get('scenes_dropped', '')}
    finally:
        bench.node.destroy_node()
        bench.rclpy.try_shutdown()
        predictor.send_signal(signal.SIGINT)
        try:
            predictor.wait(timeout=20)
        except subprocess.TimeoutExpired:
            predictor.kill()
        log.close()

    if args.json == '-':
        print(json.dumps(results, indent=1))
        return 0
    if args.json:
        common.write_json(args.json, {**results, 'vehicles': args.vehicles, 'samples': args.samples,
                                      'model': args.model, 'machine': common.machine(peak=False)})
    lat, core_ms, node_ms = results['latency_ms'], results['core_predict_ms'], results['node_compute_time_ms']
    print(f'predictor {checkpoint.name}: {args.vehicles} vehicles x {args.samples} samples x '
          f'{args.horizon_steps * 0.1:g} s, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; '
          f'Fast DDS: {results["fastdds"]}')
    print(f'end-to-end latency (scene published -> prediction received), {lat["count"]} scenes: '
          f'p50 {lat["p50"]:.1f} ms, p99 {lat["p99"]:.1f} ms, max {lat["max"]:.1f} ms')
    target = next((ms for vehicles, ms in sorted(TARGETS_P99_MS.items()) if args.vehicles <= vehicles),
                  TARGETS_P99_MS[max(TARGETS_P99_MS)])
    print(f'  target p99 <= {target:g} ms: p99 / target = {lat["p99"] / target:.2f}'
          f' ({"met" if lat["p99"] <= target else "NOT met"})')
    paced_ms = results['core_predict_paced_ms']
    print(f'  the node\'s compute_time p50 {node_ms["p50"]:.1f} ms; the core\'s predict() alone, before the node '
          f'started: p50 {core_ms["p50"]:.1f} ms, p99 {core_ms["p99"]:.1f} ms one after the other, p50 '
          f'{paced_ms["p50"]:.1f} ms, p99 {paced_ms["p99"]:.1f} ms at one scene per 100 ms (DDS and the node add '
          f'{lat["p50"] - paced_ms["p50"]:.1f} ms at p50 to the paced core, end-to-end / paced core = '
          f'{lat["p50"] / paced_ms["p50"]:.2f})')
    alone = results['ros_path_alone_ms']
    print(f'  baseline, the ROS path alone (an echo node answering with a {alone["reply_bytes"] / 1e6:.2f} MB '
          f'PredictionArray): p50 {alone["callback"]["p50"]:.1f} ms, p99 {alone["callback"]["p99"]:.1f} ms from its '
          f'callback; p50 {alone["worker"]["p50"]:.1f} ms, p99 {alone["worker"]["p99"]:.1f} ms through a worker '
          f'thread, as the predictor (end-to-end / ROS path alone = {lat["p50"] / alone["worker"]["p50"]:.2f} at '
          f"p50; the rest is the node's own work)")
    generic_ms = results['core_predict_generic_ms']['p50']
    print(f"  baseline: the core's predict() with the generic joint_rollout (fused=False) p50 {generic_ms:.1f} ms; "
          f'fused / generic = {core_ms["p50"] / generic_ms:.3f}')
    alone, busy = results['stream_10hz_alone'], results['stream_10hz_neighbour']
    for name, row in (('alone (baseline)', alone), ('next to a 2-thread torch matmul loop', busy)):
        lat10 = row['latency_ms']
        print(f'10 Hz for {STREAM_SECONDS:g} s, {name}: {row["predicted"]}/{row["scenes"]} scenes predicted, '
              f'latency p50 {lat10.get("p50", float("nan")):.1f} ms, p99 {lat10.get("p99", float("nan")):.1f} ms, '
              f'max {lat10.get("max", float("nan")):.1f} ms')
    if alone['latency_ms'] and busy['latency_ms']:
        print(f'  next to the neighbour / alone: p50 {busy["latency_ms"]["p50"] / alone["latency_ms"]["p50"]:.2f}, '
              f'p99 {busy["latency_ms"]["p99"] / alone["latency_ms"]["p99"]:.2f}; every scene predicted: '
              f'{"yes" if busy["predicted"] == busy["scenes"] else "NO"}')
    for rate, row in results['rates'].items():
        print(f'  {rate:6.1f} Hz: {row["predicted"]}/{row["scenes"]} scenes predicted, '
              f'latency p99 {row["latency_ms_p99"]:.1f} ms')
    print(f'highest scene rate without dropping: {results["max_rate_without_drops_hz"]:g} Hz '
          f'({results["max_rate_without_drops_hz"] / 10.0:.2f} x the simulator\'s 10 Hz)')
    o = results['overload']
    print(f'overload {o["rate_hz"]:g} Hz for 10 s (published at {o["published_hz"]:.0f} Hz): {o["predicted"]}/'
          f'{o["scenes"]} scenes predicted (the newest each time), latency p50 {o["latency_ms_p50"]:.1f} ms, p99 '
          f'{o["latency_ms_p99"]:.1f} ms, p50 of the first / last quarter {o["latency_ms_p50_first_quarter"]:.1f} / '
          f'{o["latency_ms_p50_last_quarter"]:.1f} ms, the node\'s compute_time p50 '
          f'{o["node_compute_time_ms_p50"]:.1f} ms; predictor RSS {o["rss_mib_before"]:.0f} -> '
          f'{o["rss_mib_after"]:.0f} MiB ({o["rss_mib_after"] / o["rss_mib_before"]:.2f}x); '
          f'dropped as stale (diagnostics): {o["dropped_reported"]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
