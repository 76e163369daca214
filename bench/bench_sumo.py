"""
SUMO world throughput and dataset build time, beside the built-in world's in the same run.

Run: .venv/bin/python bench/bench_sumo.py [--episodes 500] [--json]

Prints episodes/s and vehicle-steps/s of SUMO episodes (20 s at 10 Hz, logged) in one process
and in one libsumo process per core, of the built-in world's batched simulate over the same
episodes, the ratios, and the wall time of the default dataset (`nidm dataset`, 500 episodes)
in each world. Target on the 2-core CI machine: the SUMO dataset in at most 120 s. Then how the
two worlds' episodes of the same drivers differ: merges, merge times, attention, braking.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))  # the source tree

from nidm_ros.data.dataset import build_dataset, DatasetConfig  # noqa: E402
from nidm_ros.sim import MERGED, SimConfig  # noqa: E402
from nidm_ros.sim.episodes import simulate as simulate_builtin  # noqa: E402
from nidm_ros.sumo import network_file  # noqa: E402
from nidm_ros.sumo.episodes import available_cores  # noqa: E402
from nidm_ros.sumo.episodes import simulate as simulate_sumo  # noqa: E402
from nidm_ros.sumo.net import sumo_version  # noqa: E402

DATASET_TARGET_S = 120.0


def timed(run) -> tuple[float, object]:
    started = time.perf_counter()
    result = run()
    return time.perf_counter() - started, result


def world_statistics(log) -> dict[str, float]:
    """Return the merges, merge times, attention and braking of a log."""
    exists, ramp = log.drivers.exists, log.drivers.starts_on_ramp & log.drivers.exists
    main = exists & ~log.drivers.starts_on_ramp
    decided = log.merge_decision.any(axis=1) & ramp  # (E, V)
    merge_time = log.merge_decision.argmax(axis=1)[decided] * 0.1
    accel = log.accel[np.broadcast_to(exists[:, None], log.accel.shape)]
    return {
        'ramp cars merged by 20 s [%]': round(100.0 * (log.merge_state[:, -1] == MERGED)[ramp].mean(), 1),
        'median merge start [s]': round(float(np.median(merge_time)), 1),
        'main-road driver steps with attention [%]': round(100.0 * log.attention.sum() / (main.sum() * log.n_steps), 2),
        'episodes with a collision [%]': round(100.0 * log.collision.any(axis=(1, 2)).mean(), 1),
        'accel 1st percentile [m/s^2]': round(float(np.percentile(accel, 1)), 2),
        'hardest braking [m/s^2]': round(float(accel.min()), 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--episodes', type=int, default=500, help='episodes per measurement (default 500)')
    parser.add_argument('--json', action='store_true', help='print the figures as JSON')
    args = parser.parse_args()
    config, cores = SimConfig(), available_cores()
    network_file()  # build the cached network outside the timings
    single_n = max(1, args.episodes // 5)

    rows, logs = {}, {}
    for name, n, run in (
            ('builtin', args.episodes, lambda: simulate_builtin(config, 2021, args.episodes)),
            ('sumo_1_process', single_n, lambda: simulate_sumo(config, 2021, single_n, workers=1)),
            (f'sumo_{cores}_processes', args.episodes, lambda: simulate_sumo(config, 2021, args.episodes,
                                                                             workers=cores))):
        seconds, log = timed(run)
        logs[name] = log
        vehicle_steps = int(log.drivers.exists.sum()) * log.n_steps
        rows[name] = {'episodes': n, 'seconds': round(seconds, 3), 'episodes_per_s': round(n / seconds, 1),
                      'vehicle_steps_per_s': round(vehicle_steps / seconds)}
    datasets = {}
    for world in ('builtin', 'sumo'):
        with tempfile.TemporaryDirectory() as tmp:
            seconds, dataset = timed(lambda world=world: build_dataset(DatasetConfig(world=world)).save(
                os.path.join(tmp, 'dataset.npz')))
        datasets[world] = round(seconds, 2)
    worlds = {'builtin': world_statistics(logs['builtin']), 'sumo': world_statistics(logs[f'sumo_{cores}_processes'])}
    figures = {'cores': cores, 'sumo_version': sumo_version(), 'simulate': rows, 'dataset_500_s': datasets,
               'dataset_target_s': DATASET_TARGET_S, 'worlds': worlds}
    if args.json:
        print(json.dumps(figures, indent=1))
        return
    base = rows['builtin']['episodes_per_s']
    print(f'cores: {cores}; SUMO {figures["sumo_version"]} (libsumo, in-process); 20 s episodes at 10 Hz, logged')
    for name, row in rows.items():
        print(f'{name:<20}: {row["episodes"]:5d} episodes in {row["seconds"]:7.2f} s = {row["episodes_per_s"]:8.1f} '
              f'episodes/s, {row["vehicle_steps_per_s"]:10,d} vehicle-steps/s  '
              f'({row["episodes_per_s"] / base:6.3f}x builtin)')
    print(f'default dataset (500 episodes, built and saved): builtin {datasets["builtin"]:.2f} s, '
          f'SUMO {datasets["sumo"]:.2f} s ({datasets["sumo"] / datasets["builtin"]:.1f}x builtin; '
          f'target <= {DATASET_TARGET_S:.0f} s)')
    print(f'the same {args.episodes} episodes (seed 2021) in both worlds:')
    for key in worlds['builtin']:
        print(f'  {key:<42} builtin {worlds["builtin"][key]:>8}   SUMO {worlds["sumo"][key]:>8}')


if __name__ == '__main__':
    main()
