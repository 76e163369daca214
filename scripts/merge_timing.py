"""
When the service's on-ramp car merges, against when it truly did: what each assumption costs.

  .venv/bin/python scripts/merge_timing.py models/nidm.pt [--seeds 5 101] [--merger-particles 192 64 32]

Feeds the episodes of the service protocol (`nidm_ros.evaluation.service_protocol`, 40 per seed, a
prediction every 1 s from 3 s to 15 s, K = 10, 5 s horizon) to the predictor on validation seeds
(5 and 101 by default: neither the training seed 2021 nor an evaluation seed). For every prediction
made while an on-ramp car has not started to merge, it compares the step at which each sample's
car starts to move over with the step at which the true one did (the horizon, 50, where it did
not within it). It prints the mean distance of the samples' median start from the true start, and
how often the true start lies outside the range of the samples' starts. Each row is one pair of
assumptions:

- the merger's driver: `posterior` (the predictor's default), `prior`, or `truth` (an oracle);
- the followers, as the merger's MOBIL judges how the one it would cut in front of would brake:
  `model` (the model's θ_IDM where it has one, the default), `mid_range`, or `truth` (an oracle:
  every main-road driver's true parameters).

`--merger-particles` repeats the posterior rows for each P of the merger's filter
(`PredictorConfig.merger_particles`). Each row also prints the seconds its predictions took, so
the filter's cost reads against the prior merger's row of the same run.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np
import torch

from nidm_ros.configuration import ConfigError
from nidm_ros.evaluation.evaluate import load_for_validation
from nidm_ros.evaluation.service_protocol import _apply_oracles, scene_at, ServiceProtocolConfig
from nidm_ros.learning.checkpoint import CheckpointError
from nidm_ros.prediction.service import METHOD_SIMULATOR, predict_prepared, PredictorConfig, ScenePredictor
from nidm_ros.sim.config import SimConfig
from nidm_ros.sim.world import KEEP_LANE
from nidm_ros.threads import limit_threads
from nidm_ros.worlds import simulate

MERGERS = ('posterior', 'prior', 'truth')
FOLLOWERS = ('model', 'mid_range', 'truth')


def true_followers(prepared, truth, e: int) -> None:
    """Give every main-road vehicle of a prepared scene its true parameters (an oracle)."""
    if prepared.drivers is None:
        return
    ids = [v.id for v in prepared.vehicles]
    arrays = {name: values.copy() for name, values in prepared.drivers.as_arrays().items()}
    for i, vehicle_id in enumerate(ids):
        if not truth.drivers.starts_on_ramp[e, vehicle_id]:
            for name in arrays:
                if name not in ('exists', 'starts_on_ramp', 'length'):
                    arrays[name][0, i] = getattr(truth.drivers, name)[e, vehicle_id]
    prepared.drivers = dataclasses.replace(prepared.drivers, **arrays)


def merge_starts(policy, info, seed: int, merger: str, followers: str,
                 particles: int = PredictorConfig.merger_particles) -> tuple[np.ndarray, float]:
    """
    Return (n, 3) rows and the seconds the predictions took.

    Each row: the true start, the samples' median start, whether the true one lies outside their range.
    """
    protocol = ServiceProtocolConfig(seed=seed, merger=merger)
    h, steps = protocol.horizon_steps, list(protocol.prediction_steps)
    world = SimConfig()
    truth = simulate(protocol.world, world, seed, protocol.episodes, steps=steps[-1] + h + 1)
    config = PredictorConfig(samples=protocol.samples, horizon_steps=h,
                             merger_driver='mid_range' if merger == 'truth' else merger,
                             model_parameters_in_world=followers == 'model', merger_particles=particles)
    history = int((info.dataset or {}).get('config', {}).get('history_steps', 30))
    predictors = [ScenePredictor(policy, info.scaler, info.sim_config, history, config)
                  for _ in range(protocol.episodes)]
    generator = torch.Generator().manual_seed(0)
    rows, seconds = [], 0.0
    for t in range(steps[-1] + 1):
        for e, predictor in enumerate(predictors):
            predictor.update(scene_at(truth, e, t, world.road.dt))
        if t not in steps:
            continue
        prepared = [p.prepare() for p in predictors]
        for e, scene in enumerate(prepared):
            _apply_oracles(scene, truth, e, t, h, protocol)
            if followers == 'truth':
                true_followers(scene, truth, e)
        started = time.perf_counter()
        forecasts = predict_prepared(predictors, prepared, generator)
        seconds += time.perf_counter() - started
        for e, forecast in enumerate(forecasts):
            for vehicle in forecast.vehicles:
                v = vehicle.vehicle_id
                if vehicle.method != METHOD_SIMULATOR or truth.merge_state[e, t, v] != KEEP_LANE:
                    continue
                decided = truth.merge_decision[e, t:t + h, v]
                true_start = int(np.argmax(decided)) if decided.any() else h
                lateral = np.concatenate([np.full((len(vehicle.lateral), 1), truth.lateral[e, t, v]),
                                          vehicle.lateral], axis=1)  # (K, 1 + H)
                moved = np.diff(lateral, axis=1) > 1e-6  # (K, H): moving over during step j
                start = np.where(moved.any(axis=1), np.argmax(moved, axis=1), h)  # (K,)
                rows.append((true_start, np.median(start), true_start < start.min() or true_start > start.max()))
    return np.array(rows, float), seconds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('checkpoint')
    parser.add_argument('--seeds', type=int, nargs='+', default=[5, 101])
    parser.add_argument('--mergers', nargs='+', choices=MERGERS, default=list(MERGERS))
    parser.add_argument('--followers', nargs='+', choices=FOLLOWERS, default=list(FOLLOWERS))
    parser.add_argument('--merger-particles', type=int, nargs='+', default=[PredictorConfig.merger_particles],
                        help="P of the posterior merger's filter (each P a row)")
    args = parser.parse_args(argv)
    limit_threads(1)  # one thread, as the predictor node runs
    try:
        policy, info = load_for_validation(args.checkpoint, args.seeds)
    except (CheckpointError, ConfigError) as error:
        print(f'error: {error}', file=sys.stderr)
        return 2
    print(f'{info.model_name}: predicted merge starts against the true ones, seeds {args.seeds}')
    print(f'{"merger":>10} {"followers":>10} {"particles":>9} {"predictions":>11} {"|median - true| [steps]":>24} '
          f'{"true outside":>13} {"predicting [s]":>15}')
    for merger in args.mergers:
        for followers in args.followers:
            posterior = merger == 'posterior'  # the only merger the filter draws
            for particles in (args.merger_particles if posterior else [PredictorConfig.merger_particles]):
                results = [merge_starts(policy, info, seed, merger, followers, particles) for seed in args.seeds]
                rows = np.concatenate([r for r, _ in results])
                print(f'{merger:>10} {followers:>10} {particles if posterior else "-":>9} {len(rows):>11} '
                      f'{np.abs(rows[:, 1] - rows[:, 0]).mean():>24.2f} {100 * rows[:, 2].mean():>12.0f}% '
                      f'{sum(t for _, t in results):>15.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
