"""
Train NIDM or a baseline on a dataset and save its best checkpoint and loss curves.

NIDM and the CVAE learn from closed-loop rollouts over the 5 s future (the ego rolled out from
its own actions, the other vehicles teacher-forced from the data): L_a + L_x + β·KL with a
linear KL warm-up. MLP, LSTM and Latent-MLP learn one-step action likelihoods. Validation runs
after every epoch; the checkpoint with the lowest validation loss is kept. Next to the
checkpoint go <name>_loss.csv (per epoch), <name>_steps.csv (per step) and <name>_loss.png.

Runs on more processes with torchrun (gloo; one node):
  GLOO_SOCKET_IFNAME=lo torchrun --nproc-per-node 2 --master-addr 127.0.0.1 --master-port 29500 \
      -m nidm_ros.cli train --model nidm ...
--batch-size is the global batch, split over the processes (each takes its share of every batch).
gloo's sockets stay on loopback, but torchrun's own rendezvous store (torch's TCPStore) listens on
every interface of the port it is given: where only loopback may be used, train one process on
more threads (--threads 2) instead.

Examples
--------
  nidm train --model nidm --dataset data/dataset.npz --out models/nidm.pt --epochs 6 --seed 2021
  nidm train --model mlp --epochs 20 --set hidden=64
  nidm train --model nidm --init models/nidm.pt --epochs 1 --out runs/nidm_finetuned.pt   # fine-tune

"""

from __future__ import annotations

import argparse
import dataclasses
import os
from pathlib import Path
from typing import Any

import torch.distributed as dist

from nidm_ros.cli import CommandError
from nidm_ros.commands import flag_type, output_file
from nidm_ros.configuration import ConfigError, with_overrides
from nidm_ros.data.dataset import Dataset
from nidm_ros.learning.batches import WindowData
from nidm_ros.learning.checkpoint import CheckpointError, load_checkpoint
from nidm_ros.learning.objective import RolloutLossConfig
from nidm_ros.learning.registry import default_config, LEARNED_MODELS
from nidm_ros.learning.train import train, TrainConfig, TrainingError

DEFAULT_DATASET = Path('data/dataset.npz')


def _flag_fields() -> list[tuple[str, Any]]:
    """(field name, default) of every flag: TrainConfig's fields, and the rollout loss's fields by their own names."""
    defaults = TrainConfig()
    top = [(f.name, getattr(defaults, f.name)) for f in dataclasses.fields(TrainConfig) if f.name != 'rollout_loss']
    nested = [(f.name, getattr(defaults.rollout_loss, f.name)) for f in dataclasses.fields(RolloutLossConfig)]
    return top + nested


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--model', required=True, choices=sorted(LEARNED_MODELS), help='which model to train')
    parser.add_argument('--dataset', type=Path, default=DEFAULT_DATASET,
                        help=f'dataset file (default {DEFAULT_DATASET})')
    parser.add_argument('--out', type=Path, default=None, help='checkpoint file (default models/<model>.pt)')
    for name, value in _flag_fields():
        parser.add_argument('--' + name.replace('_', '-'), type=flag_type(value), default=value,
                            help=f'(default {str(value).lower() if isinstance(value, bool) else value})')
    parser.add_argument('--set', dest='overrides', action='append', default=[], metavar='KEY=VALUE',
                        help='override a model configuration field, e.g. --set latent_dim=3 (repeatable)')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')


def config_of_arguments(args: argparse.Namespace) -> TrainConfig:
    """Return the TrainConfig that parsed flags name (ConfigError for values it refuses)."""
    top = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig) if f.name != 'rollout_loss'}
    rollout_loss = RolloutLossConfig(**{f.name: getattr(args, f.name) for f in dataclasses.fields(RolloutLossConfig)})
    return TrainConfig(**top, rollout_loss=rollout_loss)


def _config_of_init(path: str, model_name: str) -> Any:
    """Return the model configuration of the checkpoint training starts from (--init)."""
    try:
        _, info = load_checkpoint(path)
    except CheckpointError as error:
        raise CommandError(f'--init: {error}') from None
    if info.model_name != model_name:
        raise CommandError(f'--init: {path} holds a {info.model_name!r} model, not {model_name!r}')
    return info.model_config


def run(args: argparse.Namespace) -> int:
    try:
        config = config_of_arguments(args)
    except ConfigError as error:
        raise CommandError(str(error)) from None
    out = args.out or Path('models') / f'{args.model}.pt'
    output_file(out)  # before any training
    dataset = Dataset.load(args.dataset)
    data = WindowData(dataset)
    model_config = default_config(args.model, dataset.sim_config) if not config.init \
        else _config_of_init(config.init, args.model)
    if args.overrides:
        try:
            model_config = with_overrides(model_config, args.overrides)
        except ConfigError as error:
            raise CommandError(f'--set: {error}') from None
    try:
        result = train(args.model, data, out, config, model_config, progress=not args.no_progress,
                       dataset_path=args.dataset)
    except TrainingError as error:
        raise CommandError(str(error)) from None
    except RuntimeError as error:  # torch's CPU allocator refuses a tensor larger than the machine
        if "can't allocate memory" not in str(error):
            raise
        raise CommandError(f'training ran out of memory ({str(error).splitlines()[-1].strip()}); lower --batch-size '
                           'or --prior-samples (nothing was written)') from None
    if int(os.environ.get('RANK', '0')) == 0:
        print(f'{args.model}: best validation loss {result.best_val_loss:.4f} at epoch {result.best_epoch}, '
              f'{result.steps} steps in {result.seconds / 60:.1f} min -> {result.checkpoint}')
    if dist.is_initialized():
        dist.destroy_process_group()
    return 0
