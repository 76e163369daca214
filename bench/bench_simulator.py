"""
Simulator throughput and dataset build time, against a plain per-vehicle Python step.

Run: .venv/bin/python bench/bench_simulator.py [--episodes 500] [--steps 200]

Prints vehicle-steps per second of the batched step (one process, one core: numpy's element-wise
kernels are single-threaded), of a single episode, and of the per-vehicle reference step of
nidm_ros.sim.reference measured in the same run, with the ratios; then the wall time of the
default dataset (`nidm dataset`). Targets on the 2-core CI machine: ≥ 1,000,000 vehicle-steps/s
batched, default dataset < 10 s.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))  # the source tree

from nidm_ros.data.dataset import DatasetConfig, build_dataset  # noqa: E402
from nidm_ros.sim import SimConfig, spawn, step  # noqa: E402
from nidm_ros.sim.reference import reference_step, vehicles_of  # noqa: E402


def vehicle_steps_per_second(episodes: int, steps: int, config: SimConfig, repeats: int = 3) -> float:
    """Best of `repeats` runs of the batched step over `episodes` episodes."""
    state0, drivers = spawn(config, seed=0, episodes=range(episodes))
    vehicles = int(drivers.exists.sum())
    best = np.inf
    for _ in range(repeats):
        state = state0
        started = time.perf_counter()
        for _ in range(steps):
            state, _ = step(state, drivers, config)
        best = min(best, time.perf_counter() - started)
    return vehicles * steps / best


def reference_vehicle_steps_per_second(episodes: int, steps: int, config: SimConfig) -> float:
    """The per-vehicle Python reference over the same kind of episodes."""
    state, drivers = spawn(config, seed=0, episodes=range(episodes))
    worlds = [vehicles_of(state, drivers, e) for e in range(episodes)]
    started = time.perf_counter()
    for _ in range(steps):
        worlds = [reference_step(w, config)[0] for w in worlds]
    return sum(len(w) for w in worlds) * steps / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--episodes', type=int, default=500)
    parser.add_argument('--steps', type=int, default=200)
    args = parser.parse_args()
    config = SimConfig()
    print(f'cores: {os.cpu_count()}; numpy {np.__version__}')
    reference = reference_vehicle_steps_per_second(20, 50, config)
    print(f'per-vehicle Python reference step : {reference:12,.0f} vehicle-steps/s')
    for episodes in (1, 100, args.episodes, 4 * args.episodes):
        rate = vehicle_steps_per_second(episodes, args.steps if episodes > 1 else 400, config)
        label = 'single episode' if episodes == 1 else f'batched, {episodes} episodes'
        print(f'{label:<34}: {rate:12,.0f} vehicle-steps/s  ({rate / reference:6.1f}x reference)')
    times = []
    for _ in range(3):
        started = time.perf_counter()
        dataset = build_dataset(DatasetConfig())
        with tempfile.TemporaryDirectory() as tmp:
            dataset.save(os.path.join(tmp, 'dataset.npz'))
        times.append(time.perf_counter() - started)
    print(f'default dataset (500 episodes, {len(dataset.windows)} windows, built and saved): '
          f'best {min(times):.2f} s of 3 (target < 10 s)')


if __name__ == '__main__':
    main()
