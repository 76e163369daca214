"""
Build the training dataset: 500 episodes cut into 3 s history / 5 s future windows.

The episodes are simulated at once, so a count whose log does not fit in the memory limit of
`nidm simulate` is refused, with the largest count that fits. --out must name a .npz file; it is
written atomically, exactly there.

Examples
--------
  nidm dataset --out data/dataset.npz
  nidm dataset --episodes 50 --seed 1 --out data/small.npz
  nidm dataset --world sumo --out data/dataset_sumo.npz

"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
import time

import numpy as np

from nidm_ros.commands import flag_type, output_file
from nidm_ros.commands.simulate import add_config_arguments, config_from_args, memory_check
from nidm_ros.data.dataset import build_dataset, DatasetConfig
from nidm_ros.sim.config import ConfigError

DEFAULT_PATH = Path('data/dataset.npz')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    defaults = DatasetConfig()
    parser.add_argument('--out', type=Path, default=DEFAULT_PATH, help=f'output file (default {DEFAULT_PATH})')
    for f in dataclasses.fields(DatasetConfig):
        value = getattr(defaults, f.name)
        parser.add_argument('--' + f.name.replace('_', '-'), type=flag_type(value), default=value,
                            help=f'(default {str(value).lower() if isinstance(value, bool) else value})')
    add_config_arguments(parser)


def run(args: argparse.Namespace) -> int:
    sim_config = config_from_args(args).validate()
    config = DatasetConfig(**{f.name: getattr(args, f.name) for f in dataclasses.fields(DatasetConfig)}).validate()
    output_file(args.out, suffixes=('.npz',))
    memory_check(sim_config, sim_config.scenario.steps, config.episodes, '--episodes')
    started = time.perf_counter()
    dataset = build_dataset(config, sim_config, progress=True)
    try:
        path = dataset.save(args.out)
    except OSError as error:
        raise ConfigError(f'--out {args.out}: cannot write it ({error.strerror or error})') from None
    train = int(dataset.split.sum())
    print(f'{config.episodes} episodes (seed {config.seed}) -> {len(dataset.tracks)} driver tracks, '
          f'{len(dataset.windows)} windows: {train} train / {len(dataset.windows) - train} validation')
    print(f'attention to a merger in {np.mean(dataset.tracks[..., -1] > 0) * 100:.1f} % of driver steps')
    print(f'wrote {path} in {time.perf_counter() - started:.1f} s')
    return 0
