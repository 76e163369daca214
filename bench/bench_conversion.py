"""
Cost of turning one prediction into its PredictionArray, at 6, 20 and 50 vehicles x 20 samples x 5 s.

Measured: the node's conversion (nidm_ros.nodes.conversions.prediction_message), its CDR serialisation
and a subscriber's deserialisation, next to the core's predict() of the same scene (what the
conversion adds to a prediction) and to a baseline conversion measured in the same run.

The baseline builds the same message one vehicle at a time (each array cast on its own, each IDM
parameter's mean and spread on their own): the way the node converted before it stacked all
vehicles; both must give the same serialised message.

Run: .venv/bin/python bench/bench_conversion.py [--samples 20] [--repeats 30] [--json]
"""

from __future__ import annotations

import argparse
import array
import json
from pathlib import Path
import sys
import time

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the source tree
sys.path.insert(0, str(ROOT / 'bench'))

VEHICLES = (6, 20, 50)


def per_vehicle_conversion(forecast, header, model_name, model_version, compute_time):
    """Build the baseline: the same PredictionArray, every vehicle converted alone."""
    from nidm_msgs.msg import ParameterSummary, PredictionArray, VehiclePrediction
    from nidm_ros.nodes.conversions import duration, IDM_SUMMARY_FIELDS

    def block(values, code, dtype):
        return array.array(code, np.ascontiguousarray(values, dtype=dtype).ravel().tobytes())

    message = PredictionArray(header=header, scene_stamp=header.stamp, model_name=model_name,
                              model_version=model_version, compute_time=duration(compute_time))
    time_step = duration(forecast.step_duration)
    for v in forecast.vehicles:
        k, h = v.position.shape
        p = VehiclePrediction(vehicle_id=int(v.vehicle_id), method=int(v.method), leader_id=int(v.leader_id),
                              merger_id=int(v.merger_id), length=float(v.current.length), width=float(v.current.width),
                              samples=k, steps=h, time_step=time_step)
        p.weights = block(np.full(k, 1.0 / k), 'f', np.float32)
        for name, code, dtype in (('position', 'd', np.float64), ('lateral', 'd', np.float64),
                                  ('speed', 'f', np.float32)):
            p_values = np.concatenate([np.full((k, 1), getattr(v.current, name)), getattr(v, name)], axis=1)
            setattr(p, name, block(p_values, code, dtype))
        p.accel = block(v.accel, 'f', np.float32)
        if v.attention is not None:
            p.attention_leader = block(v.attention[..., 0], 'f', np.float32)
            p.attention_merger = block(v.attention[..., 1], 'f', np.float32)
        if v.idm_parameters is not None:
            for column, name in enumerate(IDM_SUMMARY_FIELDS):
                values = np.asarray(v.idm_parameters[:, column], np.float64)
                setattr(p, name, block(values, 'f', np.float32))
                setattr(p, name + '_summary', ParameterSummary(mean=float(values.mean()), std=float(values.std())))
        message.predictions.append(p)
    return message


def timed(function, repeats: int) -> float:
    """Median seconds of `repeats` calls."""
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return float(np.median(times))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--samples', type=int, default=20)
    parser.add_argument('--horizon-steps', type=int, default=50)
    parser.add_argument('--repeats', type=int, default=30)
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args()

    from bench_ros_latency import make_scenes
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Header
    import torch

    from nidm_msgs.msg import PredictionArray
    from nidm_ros.nodes.conversions import prediction_message, scene_from_message
    from nidm_ros.nodes.model_files import shipped_model_path
    from nidm_ros.prediction.service import PredictorConfig, ScenePredictor

    torch.set_num_threads(1)
    results = {}
    for vehicles in VEHICLES:
        core = ScenePredictor.from_checkpoint(str(shipped_model_path('nidm')), PredictorConfig(
            samples=args.samples, horizon_steps=args.horizon_steps))
        core.warm_up()
        scenes = make_scenes(vehicles, 40, seed=11)
        for message in scenes:
            core.update(scene_from_message(message))
        predict = timed(core.predict, max(5, args.repeats // 3))
        forecast, _ = core.publishable(core.predict())
        header = Header(frame_id='map')
        ours = prediction_message(forecast, header, 'nidm', 'bench', 0.0)
        baseline_message = per_vehicle_conversion(forecast, header, 'nidm', 'bench', 0.0)
        data = serialize_message(ours)
        assert deserialize_message(data, PredictionArray) == deserialize_message(
            serialize_message(baseline_message), PredictionArray), 'the baseline must give the same message'
        row = {'vehicles': len(forecast.vehicles), 'bytes': len(data), 'predict_ms': 1e3 * predict}
        # each lambda binds this iteration's values (timed at once, but said explicitly)
        for name, function in (('convert_ms', lambda forecast=forecast, header=header: prediction_message(
                                    forecast, header, 'nidm', 'bench', 0.0)),
                               ('baseline_convert_ms', lambda forecast=forecast, header=header: per_vehicle_conversion(
                                   forecast, header, 'nidm', 'bench', 0.0)),
                               ('serialize_ms', lambda ours=ours: serialize_message(ours)),
                               ('deserialize_ms', lambda data=data: deserialize_message(data, PredictionArray))):
            row[name] = 1e3 * timed(function, args.repeats)
        results[vehicles] = row
    if args.json:
        print(json.dumps(results, indent=1))
        return 0
    print(f'PredictionArray of the shipped NIDM, {args.samples} samples x {args.horizon_steps} steps (median of '
          f'{args.repeats}; a shared machine: compare the ratios, measured in the same run)')
    for r in results.values():
        print(f'{r["vehicles"]:3d} vehicles ({r["bytes"] / 1e6:.2f} MB): convert {r["convert_ms"]:.2f} ms '
              f'(per-vehicle baseline {r["baseline_convert_ms"]:.2f} ms, '
              f'ratio {r["convert_ms"] / r["baseline_convert_ms"]:.2f}), '
              f'serialize {r["serialize_ms"]:.2f} ms, deserialize {r["deserialize_ms"]:.2f} ms; predict() '
              f'{r["predict_ms"]:.1f} ms, conversion + serialisation / predict = '
              f'{(r["convert_ms"] + r["serialize_ms"]) / r["predict_ms"]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
