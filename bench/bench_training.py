"""
Training throughput of NIDM (or another model) on the default dataset, and its wall time.

Measures steady-state optimiser steps (windows/s) and validation (windows/s) with the shipped
training configuration, projects the wall time of a full `nidm train` run from them, and prints
what the shipped checkpoint recorded; then the training throughput against the batch size
(128 … 1024) and against 1 or 2 torch threads, with the share of the matmul peak (the FLOPs of
one step counted by torch's FlopCounterMode, forward and backward). `--full` runs the whole
training instead (into runs/). The machine is shared: the load average is printed.

  .venv/bin/python bench/bench_training.py [--json runs/bench/training.json]   # a few minutes
  .venv/bin/python bench/bench_training.py --full            # the real thing, ~12-20 min
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import sys
import time

import common

ROOT = common.ROOT

import torch  # noqa: E402

from nidm_ros.configuration import ConfigError  # noqa: E402
from nidm_ros.data.dataset import Dataset, DatasetError  # noqa: E402
from nidm_ros.learning.batches import WindowData  # noqa: E402
from nidm_ros.learning.checkpoint import CheckpointError, read_checkpoint  # noqa: E402
from nidm_ros.learning.objective import LossContext, Objective  # noqa: E402
from nidm_ros.learning.registry import build_policy, default_config  # noqa: E402
from nidm_ros.learning.train import train, TrainConfig  # noqa: E402

AUTHORS_SECONDS_PER_BATCH = 0.50
"""The authors' TensorFlow NIDM on this kind of machine: 0.50 s per batch of 512 (upstream-facts §4)."""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--model', default='nidm')
    parser.add_argument('--dataset', type=Path, default=ROOT / 'data' / 'dataset.npz')
    parser.add_argument('--checkpoint', type=Path, default=None, help='default models/<model>.pt')
    parser.add_argument('--steps', type=int, default=20, help='timed optimiser steps')
    parser.add_argument('--full', action='store_true', help='run the full training and time it')
    parser.add_argument('--json', help='write the figures to this file')
    parser.add_argument('--batch-sizes', type=int, nargs='+', default=[128, 256, 512, 1024])
    args = parser.parse_args()
    info_machine = common.machine()
    common.print_machine(info_machine)
    checkpoint = args.checkpoint or ROOT / 'models' / f'{args.model}.pt'
    try:
        shipped = read_checkpoint(checkpoint)
        config = TrainConfig.of_mapping(shipped['train_config'])
    except (CheckpointError, ConfigError) as error:
        print(f'({error}; using the default training configuration)')
        shipped, config = None, TrainConfig()
    torch.set_num_threads(config.threads)
    try:
        dataset = Dataset.load(args.dataset)
    except DatasetError as error:
        print(f'bench_training: {error}', file=sys.stderr)
        return 2
    data = WindowData(dataset)
    n_train, n_val = len(data.train_index), len(data.val_index)
    print(f'{args.model}: {n_train} training / {n_val} validation windows, batch {config.batch_size}, '
          f'{config.epochs} epochs, {config.threads} thread(s), torch {torch.__version__}, '
          f'load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores')

    if args.full:
        out = ROOT / 'runs' / 'bench' / f'{args.model}.pt'
        result = train(args.model, data, out, config, progress=True, dataset_path=args.dataset)
        print(f'full training: {result.seconds / 60:.1f} min wall, {result.steps} steps, '
              f'{result.steps * config.batch_size / result.seconds:.0f} windows/s overall, '
              f'best validation loss {result.best_val_loss:.4f}')
        return 0

    torch.manual_seed(config.seed)
    policy = build_policy(args.model, default_config(args.model, dataset.sim_config), dataset.scaler)
    objective = Objective(policy)
    optimiser = torch.optim.Adam(policy.parameters(), lr=config.learning_rate)
    context = LossContext.of_data(data, rollout_loss=config.rollout_loss)
    generator = torch.Generator().manual_seed(0)

    def train_step():
        index = data.train_index[torch.randint(n_train, (config.batch_size,), generator=generator)]
        loss = objective(data.batch(index), context)['loss']
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()

    for _ in range(3):  # warm-up
        train_step()
    started = time.perf_counter()
    for _ in range(args.steps):
        train_step()
    step_seconds = (time.perf_counter() - started) / args.steps
    train_rate = config.batch_size / step_seconds

    objective.eval()
    chunk = data.val_index[:config.val_batch_size * 2]
    with torch.no_grad():
        objective(data.batch(chunk[:config.val_batch_size]), context)
        started = time.perf_counter()
        for start in range(0, len(chunk), config.val_batch_size):
            objective(data.batch(chunk[start:start + config.val_batch_size]), context)
        val_rate = len(chunk) / (time.perf_counter() - started)

    steps_per_epoch = math.ceil(n_train / config.batch_size)
    prior = min(config.prior_val_windows, n_val) if args.model in ('nidm', 'cvae') else 0
    epoch_seconds = steps_per_epoch * step_seconds + (n_val + prior) / val_rate
    print(f'training:   {train_rate:7.0f} windows/s  ({step_seconds:.3f} s per batch of {config.batch_size}; '
          f"the authors' TensorFlow code: {AUTHORS_SECONDS_PER_BATCH:.2f} s)")
    print(f'validation: {val_rate:7.0f} windows/s')
    print(f'projected wall time of `nidm train --model {args.model} --epochs {config.epochs}`: '
          f'{config.epochs * epoch_seconds / 60:.1f} min ({epoch_seconds:.0f} s per epoch)')
    if shipped is not None:
        metrics = shipped['metrics']
        print(f'shipped {checkpoint.name}: trained in {metrics.get("total_seconds", float("nan")) / 60:.1f} min wall, '
              f'{metrics.get("steps")} steps, best validation loss {metrics.get("best_val_loss"):.4f} '
              f'(wall time on a shared machine includes time lost to other jobs)')
    figures = {'machine': info_machine, 'model': args.model, 'train_windows_per_s': train_rate,
               'validation_windows_per_s': val_rate, 'projected_minutes': config.epochs * epoch_seconds / 60,
               'sweep': sweep(objective, optimiser, data, context, args.batch_sizes, info_machine)}
    common.write_json(args.json, figures)
    return 0


def sweep(objective, optimiser, data, context, batch_sizes, info_machine) -> list[dict]:
    """Training windows/s against the batch size and 1 or 2 torch threads, and the share of the matmul peak."""
    from torch.utils.flop_counter import FlopCounterMode
    generator = torch.Generator().manual_seed(1)
    rows = []
    objective.train()
    for threads in (1, 2):
        torch.set_num_threads(threads)
        peak = common.matmul_peak(threads)
        for batch in batch_sizes:
            def step(batch=batch):  # bound now: timed in this iteration only
                index = data.train_index[torch.randint(len(data.train_index), (batch,), generator=generator)]
                loss = objective(data.batch(index), context)['loss']
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
            step()
            with FlopCounterMode(display=False) as counter:
                step()
            flops = counter.get_total_flops()
            started, repeats = time.perf_counter(), max(3, 4096 // batch)
            for _ in range(repeats):
                step()
            seconds = (time.perf_counter() - started) / repeats
            rows.append({'threads': threads, 'batch': batch, 'windows_per_s': batch / seconds,
                         'peak_share': flops / seconds / peak})
            print(f'{threads} thread(s), batch {batch:5d}: {batch / seconds:8.0f} windows/s, '
                  f'{100 * flops / seconds / peak:4.1f} % of the {peak / 1e9:.0f} GFLOP/s matmul peak')
    torch.set_num_threads(1)
    return rows


if __name__ == '__main__':
    sys.exit(main())
