"""
A quick check of trained checkpoints on validation windows, without the closed-loop simulator.

K prior samples per window rolled out over the 5 s future with the other vehicles from the data:
RWSE, the share of truths outside the samples, rank-histogram KS, θ_IDM coverage and Spearman ρ,
merger attention (nidm_ros.learning.diagnose). By default on the calibration split the training
held out of its validation loss. The closed-loop evaluation proper is `nidm evaluate`.

Examples
--------
  nidm diagnose models/nidm.pt models/cvae.pt
  nidm diagnose models/calibrated/nidm.pt --windows 500 --json runs/diagnosis.json
  nidm diagnose models/huber/nidm.pt models/nidm.pt --early-steps 6   # where the closed loop starts

"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import torch

from nidm_ros.cli import CommandError
from nidm_ros.data.dataset import Dataset
from nidm_ros.learning.batches import WindowData
from nidm_ros.learning.diagnose import BYTES_PER_ROW, diagnose, diagnosis_windows
from nidm_ros.learning.train import short_of_memory


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('checkpoints', type=Path, nargs='+')
    parser.add_argument('--dataset', type=Path, default=Path('data/dataset.npz'))
    parser.add_argument('--split', choices=('calibration', 'selection', 'validation'), default='calibration',
                        help='which validation windows (default: the calibration split the training held out)')
    parser.add_argument('--windows', type=int, default=3000, help='windows of the split (random, fixed seed)')
    parser.add_argument('--samples', type=int, default=10, help='prior samples per window')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--early-steps', type=int, default=-1,
                        help="only windows that start within this many steps of their track's first one "
                             '(3 s into the episode, where the closed loop starts); default: all')
    parser.add_argument('--json', type=Path, help='also write the figures to this file')


def run(args: argparse.Namespace) -> int:
    if args.windows < 1 or args.samples < 1:
        raise CommandError('--windows and --samples must be >= 1')
    need = args.windows * args.samples * BYTES_PER_ROW
    free = short_of_memory(need)  # every window's samples are rolled out in one batch
    if free is not None:
        raise CommandError(f'{args.windows} windows x {args.samples} samples need about {need / 1e9:.1f} GB and '
                           f'{free / 1e9:.1f} GB are free; lower --windows or --samples')
    torch.set_num_threads(1)
    data = WindowData(Dataset.load(args.dataset))
    results: dict[str, Any] = {}
    windows = diagnosis_windows(data, args.checkpoints, args.split, args.windows, args.seed, args.early_steps)
    if len(windows) == 0:
        raise CommandError(f"no {args.split} windows start within {args.early_steps} steps of their track's first one")
    print(f'{len(windows)} {args.split} windows × {args.samples} prior samples, other vehicles from the data')
    for path in args.checkpoints:
        results[str(path)] = out = diagnose(path, data, windows, args.samples, args.seed)
        _print(path, out)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


def _print(path: Path, out: dict) -> None:
    line = '  '.join(f'{h:g} s {out["rwse_position"][h]:.3f} m / {out["rwse_speed"][h]:.3f} m/s'
                     for h in out['rwse_position'])
    print(f'{path}: RWSE position / speed at {line}')
    if 'outside' in out:
        outside = ', '.join(f'{h:g} s {100 * v:.1f} %' for h, v in out['outside'].items())
        ks = ', '.join(f'{v:.3f}' for v in out['rank_ks'].values())
        print(f'  truth outside the samples at {outside} (calibrated {100 * out["calibrated_outside"]:.1f} %); '
              f'rank KS {ks} (calibrated {out["calibrated_rank_ks"]:.3f})')
    if 'theta_coverage' in out:
        print('  θ_IDM inside the central 90 %: '
              + ', '.join(f'{k} {100 * v:.1f} %' for k, v in out['theta_coverage'].items())
              + f' (calibrated {100 * out["calibrated_theta_coverage"]:.1f} %)')
    if 'spearman' in out:
        print('  Spearman ρ of θ_IDM vs truth: ' + ', '.join(f'{k} {v:.3f}' for k, v in out['spearman'].items()))
    if 'attention' in out:
        print(f'  mean w_merger: {out["attention"]["yielding"]:.3f} where the driver yielded, '
              f'{out["attention"]["not_yielding"]:.4f} elsewhere')
