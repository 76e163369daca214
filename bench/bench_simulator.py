"""
Simulator throughput against the size of the work, beside the plain-Python reference and SUMO.

Run: .venv/bin/python bench/bench_simulator.py [--quick] [--json runs/bench/simulator.json]

Measured in one process on one core, vehicle-steps per second of:
- the per-vehicle Python reference step (nidm_ros.sim.reference), the baseline;
- `step()` called from Python once per step, on one episode and batched over 10 … 10,000 episodes;
- `simulate()` (the spawn and the compiled episode loop), over the same episode counts;
- one episode and 100 episodes of N = 4 … 200 vehicles (`step()`);
- SUMO (libsumo, in-process) stepping the 7-vehicle ramp and episodes of N vehicles, one
  `simulationStep` per step from Python, as `step()` is called;
and the wall time of the default dataset (500 episodes, built and saved). Targets (issue 11):
one episode ≥ 500,000 vehicle-steps/s (≥ 1.5× SUMO's 7-vehicle ramp), batched ≥ 5,000,000,
default dataset ≤ 1 s. The share of the matmul peak is an estimate (the kernel's arithmetic,
about FLOPS_PER_VEHICLE_STEP floating point operations per vehicle-step; it is no matmul).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import common
import numpy as np

from nidm_ros.data.dataset import build_dataset, DatasetConfig
from nidm_ros.sim import SimConfig, simulate, spawn, step, with_overrides
from nidm_ros.sim.reference import reference_step, vehicles_of

FLOPS_PER_VEHICLE_STEP = 60
"""About this many floating point operations per vehicle-step (two or three IDM demands of ~18, the
C-IDM test, integration, lateral motion, the collision test): an estimate, for the peak share."""
TARGETS = {'single_episode': 500_000, 'batched': 5_000_000, 'dataset_s': 1.0}


def timed_steps(config: SimConfig, episodes: int, steps: int, seed: int = 0, repeats: int = 3) -> float:
    """Vehicle-steps/s of `step()` over a batch, best of `repeats`."""
    state0, drivers = spawn(config, seed, range(episodes))
    step(state0, drivers, config)  # compiled or loaded from the cache before the timing
    best = np.inf
    for _ in range(repeats):
        state = state0
        started = time.perf_counter()
        for _ in range(steps):
            state, _ = step(state, drivers, config)
        best = min(best, time.perf_counter() - started)
    return int(drivers.exists.sum()) * steps / best


def timed_simulate(config: SimConfig, episodes: int, repeats: int = 3) -> tuple[float, float]:
    """Vehicle-steps/s of `simulate()` (spawn included) and of its compiled episode loop alone."""
    from nidm_ros.sim import kernel
    from nidm_ros.sim.world import traffic_of
    best_total = best_loop = np.inf
    for _ in range(repeats):
        started = time.perf_counter()
        log = simulate(config, 0, episodes)
        best_total = min(best_total, time.perf_counter() - started)
    state, drivers = spawn(config, 0, range(episodes))
    arrays = kernel.EpisodeArrays(*(np.zeros_like(getattr(log, f)) for f in kernel.EpisodeArrays._fields))
    for _ in range(repeats):
        traffic = traffic_of(state, drivers)
        started = time.perf_counter()
        kernel.run_episodes(traffic, kernel.Road.of(config), arrays)
        best_loop = min(best_loop, time.perf_counter() - started)
    vehicle_steps = int(log.drivers.exists.sum()) * log.n_steps
    return vehicle_steps / best_total, vehicle_steps / best_loop


def reference_rate(config: SimConfig, episodes: int = 20, steps: int = 50) -> float:
    state, drivers = spawn(config, 0, range(episodes))
    worlds = [vehicles_of(state, drivers, e) for e in range(episodes)]
    started = time.perf_counter()
    for _ in range(steps):
        worlds = [reference_step(w, config)[0] for w in worlds]
    return sum(len(w) for w in worlds) * steps / (time.perf_counter() - started)


def sumo_rate(config: SimConfig, steps: int = 400) -> float | None:
    """Vehicle-steps/s of libsumo's simulationStep on one episode of this configuration, or None without SUMO."""
    try:
        import libsumo

        from nidm_ros.sumo.world import SumoEpisode
    except ImportError:
        return None
    episode = SumoEpisode(config, 0, 0)
    try:
        libsumo.simulationStep()
        vehicles = libsumo.vehicle.getIDCount()
        started = time.perf_counter()
        for _ in range(steps):
            libsumo.simulationStep()
        return vehicles * steps / (time.perf_counter() - started)
    finally:
        episode.close()


def sized(n: int) -> SimConfig:
    """
    Configure episodes of exactly n vehicles (one on the ramp).

    The lead is far enough ahead that the platoon fits behind it (past the 500 m road if need be:
    vehicles drive on past its end, in both worlds).
    """
    return with_overrides(SimConfig(), {'scenario.vehicle_counts': [n],
                                        'scenario.lead_position': max(250.0, 30.0 * n)})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--quick', action='store_true', help='smaller sizes (a smoke run)')
    parser.add_argument('--json', help='write the figures to this file')
    args = parser.parse_args()
    info = common.machine()
    common.print_machine(info)
    config = SimConfig()
    counts = (1, 10, 100, 1000) if args.quick else (1, 10, 100, 1000, 10000)
    sizes = (4, 7, 20) if args.quick else (4, 7, 20, 50, 100, 200)
    figures = {'machine': info, 'targets': TARGETS, 'reference': reference_rate(config)}
    print(f'per-vehicle Python reference step: {figures["reference"]:12,.0f} vehicle-steps/s (the baseline)')
    figures['sumo_7_vehicle_ramp'] = sumo_rate(sized(7))
    figures['episodes'] = {}
    for n in counts:
        steps = 400 if n == 1 else max(20, 2000 // n)
        row = {'step': timed_steps(config, n, steps)}
        row['simulate'], row['episode_loop'] = timed_simulate(config, n, repeats=3 if n <= 1000 else 1)
        figures['episodes'][n] = row
        print(f'{n:6d} episodes: step() {row["step"]:12,.0f}  simulate() {row["simulate"]:12,.0f}  compiled loop '
              f'{row["episode_loop"]:12,.0f} vehicle-steps/s  ({row["step"] / figures["reference"]:6.1f}x, '
              f'{row["episode_loop"] / figures["reference"]:6.1f}x reference)')
    figures['vehicles'] = {}
    for n in sizes:
        row = {'single_episode': timed_steps(sized(n), 1, 200), 'batched_100': timed_steps(sized(n), 100, 20),
               'sumo': sumo_rate(sized(n), 200)}
        figures['vehicles'][n] = row
        sumo = f'SUMO {row["sumo"]:12,.0f} ({row["single_episode"] / row["sumo"]:5.2f}x)' if row['sumo'] else 'SUMO –'
        print(f'N = {n:3d}: one episode {row["single_episode"]:12,.0f}, 100 episodes {row["batched_100"]:12,.0f} '
              f'vehicle-steps/s; {sumo}')
    times = []
    for _ in range(3):
        started = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            build_dataset(DatasetConfig()).save(os.path.join(tmp, 'dataset.npz'))
        times.append(time.perf_counter() - started)
    figures['dataset_s'] = min(times)
    single, batched = figures['episodes'][1]['step'], max(r['episode_loop'] for r in figures['episodes'].values())
    sumo7 = figures['sumo_7_vehicle_ramp']
    figures['peak_share_batched'] = common.peak_share(batched * FLOPS_PER_VEHICLE_STEP, info)
    print(f'default dataset (500 episodes, built and saved): best {figures["dataset_s"]:.2f} s of 3 '
          f'(target ≤ {TARGETS["dataset_s"]:g} s)')
    print(f'one episode: {single:,.0f} vehicle-steps/s (target ≥ {TARGETS["single_episode"]:,}'
          + (f"; {single / sumo7:.2f}x SUMO's 7-vehicle ramp at {sumo7:,.0f}" if sumo7 else '') + ')')
    print(f'batched: {batched:,.0f} vehicle-steps/s (target ≥ {TARGETS["batched"]:,}); about '
          f'{100 * figures["peak_share_batched"]:.1f} % of the one-thread matmul peak (estimated arithmetic)')
    common.write_json(args.json, figures)


if __name__ == '__main__':
    main()
