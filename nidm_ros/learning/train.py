"""
Train NIDM or a baseline on a dataset and save its best checkpoint and loss curves.

NIDM and the CVAE learn from closed-loop rollouts over the 5 s future (the ego rolled out from
its own actions, the other vehicles teacher-forced from the data): by default the fair CRPS of
K = 8 prior rollouts per window + β·KL − a small θ_IDM spread bonus, with a linear KL warm-up
(`RolloutLossConfig`; the paper's single-sample Huber losses L_a + L_x with --huber-rollout true).
MLP, LSTM and Latent-MLP learn one-step action likelihoods. Validation runs after every epoch
(on the validation episodes not held out for calibration); the checkpoint with the lowest
validation loss is kept. Next to the checkpoint go <name>_loss.csv (per epoch), <name>_steps.csv
(per step) and <name>_loss.png.

`nidm train` (nidm_ros.commands.train) is the command line of `train`; with torchrun, the
processes share every batch (`_distributed`).
"""

from __future__ import annotations

import csv
import dataclasses
from dataclasses import dataclass
import hashlib
import json
import math
import os
from pathlib import Path
import sys
import time
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel

from nidm_ros.configuration import ConfigError, from_mapping, Validated
from nidm_ros.data.dataset import DatasetError
from nidm_ros.learning.batches import WindowData
from nidm_ros.learning.checkpoint import CheckpointError, load_checkpoint, save_checkpoint, update_metrics
from nidm_ros.learning.nidm import LatentRolloutPolicy
from nidm_ros.learning.objective import HUBER_ONLY, LossContext, Objective, RolloutLossConfig
from nidm_ros.learning.registry import build_policy, default_config


@dataclass(frozen=True)
class TrainConfig(Validated):
    """How a model is trained; every default in one place (the CLI flags are these fields)."""

    epochs: int = 6
    """Passes over the training windows."""
    batch_size: int = 512
    """Windows per optimizer step, over all processes together."""
    learning_rate: float = 1e-3
    """Adam's initial learning rate."""
    final_lr_fraction: float = 0.1
    """The learning rate decays along a cosine to this fraction of the initial one by the last step."""
    kl_warmup_steps: int = 200
    """Steps over which the KL weight rises linearly from 0 to the model's β."""
    huber_delta: float = 1.0
    """δ of the Huber losses, in standard deviations."""
    grad_clip: float = 5.0
    """Gradients are clipped to this global norm (0 disables)."""
    seed: int = 2021
    """Seed of the initial weights, the shuffling and the latent draws."""
    threads: int = 1
    """torch threads per process. 1 suits cores shared with other jobs (OpenMP barriers stall under load);
    on idle cores more pay (bench/bench_training.py measures 1 and 2; models/README.md times NIDM's recipe on 2)."""
    val_batch_size: int = 2048
    """Windows per validation batch."""
    prior_val_windows: int = 8192
    """Validation windows also rolled out with Z from the prior (the test-time behaviour); 0 disables."""
    max_steps: int = 0
    """Stop after this many optimizer steps in all (0: no limit); for tests and benchmarks."""
    val_windows: int = 0
    """Validate on the first this many of the (shuffled) validation windows only (0: all); for short experiments."""
    calibration_holdout: float = 0.25
    """Share of the validation episodes held out of the validation loss, for choosing the recipe on
    calibration (`nidm diagnose`); the rest choose the epoch."""
    rollout_loss: RolloutLossConfig = RolloutLossConfig()
    """The terms of NIDM's and the CVAE's rollout loss (its fields are flags of their own)."""
    early_window_weight: float = 1.0
    """Draw the training windows that start within `early_window_steps` of a track's first predictable
    step (3 s into the episode, where the closed-loop protocol starts and most merges happen) this
    many times as often as the others (1: every window alike, each once per epoch; otherwise an
    epoch draws as many windows with replacement)."""
    early_window_steps: int = 10
    """What `early_window_weight` counts as early: starts up to this many steps after the first one."""
    merger_window_weight: float = 1.0
    """Draw the training windows whose driver has a merger ahead at the prediction start (the only
    windows in which it can yield) this many times as often; it multiplies `early_window_weight`. All the weights
    weigh windows by what the model sees before the prediction starts, never by their future, so the
    learned distribution of the future given the history stays the data's."""
    merged_car_window_weight: float = 1.0
    """Draw the windows of the on-ramp cars after their merge (`DatasetConfig.merged_cars`) this many
    times as often as a main-road driver's (below 1: less often); it multiplies the other two weights."""
    init: str = ''
    """Start from this checkpoint's weights instead of random ones (fine-tuning; '' trains from scratch).
    It must hold the same model, with the same configuration, trained on data with the same scaler."""

    def validate(self) -> 'TrainConfig':
        if self.epochs < 1 or self.batch_size < 1 or self.val_batch_size < 1:
            raise ConfigError('train: epochs, batch_size and val_batch_size must be positive')
        if not self.learning_rate > 0 or not 0 < self.final_lr_fraction <= 1:
            raise ConfigError('train: need learning_rate > 0 and 0 < final_lr_fraction <= 1')
        if self.threads < 1 or self.kl_warmup_steps < 0 or self.max_steps < 0 or self.prior_val_windows < 0:
            raise ConfigError('train: threads must be >= 1; kl_warmup_steps, max_steps, prior_val_windows >= 0')
        if self.val_windows < 0:
            raise ConfigError('train: val_windows must be >= 0')
        if not self.huber_delta > 0 or not self.grad_clip >= 0:
            raise ConfigError(f'train: need huber_delta > 0 and grad_clip >= 0 (0: no clipping), got '
                              f'{self.huber_delta} and {self.grad_clip}')
        if not 0.0 <= self.calibration_holdout < 1.0:
            raise ConfigError('train: calibration_holdout must be in [0, 1)')
        if not self.early_window_weight > 0 or self.early_window_steps < 0:
            raise ConfigError('train: early_window_weight must be > 0 and early_window_steps >= 0')
        if not self.merger_window_weight > 0 or not self.merged_car_window_weight > 0:
            raise ConfigError('train: merger_window_weight and merged_car_window_weight must be > 0')
        if not isinstance(self.rollout_loss, RolloutLossConfig):
            raise ConfigError('train: rollout_loss must be a RolloutLossConfig')
        return self

    @staticmethod
    def of_mapping(data: dict[str, Any]) -> 'TrainConfig':
        """
        Build a configuration from plain data (a checkpoint's train_config).

        A record from before issue 13 has no rollout_loss and no calibration_holdout: it was trained with the
        Huber recipe (HUBER_ONLY) and validated on every validation window; other missing fields take their defaults.
        """
        data = dict(data)
        if 'rollout_loss' not in data:
            data['rollout_loss'] = dataclasses.asdict(HUBER_ONLY)
            data.setdefault('calibration_holdout', 0.0)
        return from_mapping(TrainConfig, data)


@dataclass
class TrainResult:
    """What a training run produced."""

    checkpoint: Path
    best_val_loss: float
    best_epoch: int
    epochs: list[dict[str, float]]
    """Per epoch: train and validation metrics, seconds."""
    seconds: float
    steps: int


# ----------------------------------------------------------------------------------------------
# distributed helpers

def _distributed() -> tuple[int, int]:
    """(rank, world size), initializing gloo when launched by torchrun."""
    world = int(os.environ.get('WORLD_SIZE', '1'))
    if world <= 1:
        return 0, 1
    if not dist.is_initialized():
        if os.environ.get('MASTER_ADDR', '127.0.0.1') in ('127.0.0.1', 'localhost', '::1'):
            os.environ.setdefault('GLOO_SOCKET_IFNAME', 'lo')  # keep gloo's sockets on loopback
        dist.init_process_group('gloo')
    return dist.get_rank(), dist.get_world_size()


def _reduce_sums(sums: dict[str, float], world: int) -> dict[str, float]:
    if world <= 1:
        return sums
    keys = sorted(sums)
    values = torch.tensor([sums[k] for k in keys], dtype=torch.float64)
    dist.all_reduce(values)
    return dict(zip(keys, values.tolist()))


# ----------------------------------------------------------------------------------------------
# validation

@torch.no_grad()
def evaluate(objective: Objective, data: WindowData, index: torch.Tensor, context: LossContext,
             batch_size: int, rank: int, world: int) -> dict[str, float]:
    """
    Mean of every loss term over the given windows (sharded over processes).

    :return: term -> mean over windows.
    """
    shard = index[rank::world]
    sums: dict[str, float] = {'windows': 0.0}
    for start in range(0, len(shard), batch_size):
        chunk = shard[start:start + batch_size]
        terms = objective(data.batch(chunk, leaders=context.rollout_loss.leader_rollout), context)
        for key, value in terms.items():
            sums[key] = sums.get(key, 0.0) + float(value) * len(chunk)
        sums['windows'] += len(chunk)
    sums = _reduce_sums(sums, world)
    count = max(sums.pop('windows'), 1.0)
    return {k: v / count for k, v in sums.items()}


# ----------------------------------------------------------------------------------------------
# the training loop

def train(model_name: str, data: WindowData, out: str | Path, config: TrainConfig = TrainConfig(),
          model_config: Any = None, progress: bool = True, dataset_path: str | Path | None = None) -> TrainResult:
    """
    Train a model and keep its best checkpoint.

    :param model_name: one of LEARNED_MODELS.
    :param data: the dataset's windows.
    :param out: checkpoint path; the loss curves go next to it.
    :param config: the training configuration.
    :param model_config: the model configuration (default: the model's defaults for this dataset).
    :param progress: show a progress bar (on the first process).
    :param dataset_path: recorded in the checkpoint.
    :return: what was trained, with the per-epoch metrics.
    """
    config.validate()
    rank, world = _distributed()
    torch.set_num_threads(config.threads)
    dataset = data.dataset
    sim = dataset.sim_config
    model_config = model_config if model_config is not None else default_config(model_name, sim)
    out = Path(out)
    val_index, calibration_index = _validation_windows(data, config, world)

    torch.manual_seed(config.seed)
    policy = build_policy(model_name, model_config, dataset.scaler)
    if config.init:
        _start_from(policy, config.init, model_name, model_config, dataset.scaler)
    n_train = len(data.train_index)
    local_batch, steps_per_epoch, total_steps = _schedule(config, n_train, world)
    _memory_check(policy, config, min(local_batch, n_train), data.future_steps)
    objective = Objective(policy)
    model = DistributedDataParallel(objective) if world > 1 else objective
    torch.manual_seed(config.seed + 1 + rank)  # latent draws differ between processes
    optimizer = torch.optim.Adam(policy.parameters(), lr=config.learning_rate)
    context = LossContext.of_data(data, huber_delta=config.huber_delta, rollout_loss=config.rollout_loss)
    prior_index = val_index[:config.prior_val_windows]

    paths = _curve_paths(out)
    dataset_meta = _dataset_record(data, dataset_path, val_index, calibration_index)
    bar = _progress_bar(model_name, total_steps) if progress and rank == 0 else None
    step_rows: list[dict[str, float]] = []
    epoch_rows: list[dict[str, float]] = []
    best, best_epoch, step = math.inf, 0, 0
    started = time.perf_counter()
    for epoch in range(1, config.epochs + 1):
        epoch_started = time.perf_counter()
        objective.train()
        order = _epoch_order(data, config, epoch)[rank::world]
        train_metrics, step = _train_epoch(_Step(model, policy, optimizer, context, config, total_steps), data,
                                           order, local_batch, steps_per_epoch, step, epoch, bar, step_rows, world)
        val, prior = _validate(objective, data, val_index, prior_index, context, config, rank, world)
        row = {'epoch': epoch, 'step': step, 'seconds': round(time.perf_counter() - epoch_started, 2),
               **{f'train_{k}': v for k, v in train_metrics.items()}, **{f'val_{k}': v for k, v in val.items()},
               **{f'val_prior_{k}': v for k, v in prior.items() if k != 'kl'}}
        epoch_rows.append(row)
        improved = val['loss'] < best
        if improved:
            best, best_epoch = val['loss'], epoch
        if rank == 0:
            (bar.write if bar is not None else print)(_epoch_message(config, row, train_metrics, val, prior, improved))
            if improved:
                metrics = {'best_val_loss': best, 'best_epoch': best_epoch, 'epoch': row,
                           'train_seconds': round(time.perf_counter() - started, 1), 'steps': step,
                           'processes': world}
                save_checkpoint(out, policy, model_name=model_name, model_config=model_config, train_config=config,
                                scaler=dataset.scaler, sim_config=sim, dataset=dataset_meta, metrics=metrics)
            _write_csv(paths['epochs'], epoch_rows)
            _write_csv(paths['steps'], step_rows)
        if config.max_steps and step >= config.max_steps:
            break
    seconds = time.perf_counter() - started
    if bar is not None:
        bar.close()
    if not best_epoch:  # NaN or inf at every epoch: nothing was worth keeping, and nothing was written
        raise _nothing_trained(model_name, epoch_rows, out)
    if rank == 0:
        _plot(paths['plot'], model_name, step_rows, epoch_rows)
        _record_final(out, epoch_rows, seconds)
    if world > 1:
        dist.barrier()
    return TrainResult(checkpoint=out, best_val_loss=best, best_epoch=best_epoch, epochs=epoch_rows,
                       seconds=seconds, steps=step)


def _start_from(policy: Any, path: str, model_name: str, model_config: Any, scaler: Any) -> None:
    """Load a checkpoint's weights into `policy` (TrainingError if it holds another model or other features)."""
    try:
        trained, info = load_checkpoint(path)
    except CheckpointError as error:
        raise TrainingError(f'init: {error}') from None
    tunable = set(getattr(type(model_config), 'FINE_TUNABLE', ()))
    if info.model_name != model_name or type(info.model_config) is not type(model_config) or any(
            getattr(info.model_config, f.name) != getattr(model_config, f.name)
            for f in dataclasses.fields(model_config) if f.name not in tunable):
        allowed = f' (a fine-tune may change only {", ".join(sorted(tunable))})' if tunable else ''
        raise TrainingError(f'init: {path} holds {info.model_name!r} with another configuration than the '
                            f"{model_name!r} being trained: train it with the checkpoint's own configuration{allowed}")
    theirs, ours = dataclasses.asdict(info.scaler), dataclasses.asdict(scaler)
    if any(not np.allclose(np.asarray(theirs[k], np.float64), np.asarray(ours[k], np.float64)) for k in ours):
        raise TrainingError(f"init: {path} was trained on data with another scaler than this dataset's")
    policy.load_state_dict(trained.state_dict(), strict=True)


@dataclass
class _Step:
    """What one optimizer step needs: the (maybe distributed) model, its policy, optimizer and loss context."""

    model: Any
    policy: Any
    optimizer: torch.optim.Optimizer
    context: LossContext
    config: TrainConfig
    total_steps: int


def _epoch_order(data: WindowData, config: TrainConfig, epoch: int) -> torch.Tensor:
    """(n_train,) positions in data.train_index in the order an epoch draws them (every weight applied)."""
    generator = torch.Generator().manual_seed(config.seed * 1000 + epoch)
    n_train = len(data.train_index)
    if config.early_window_weight == config.merger_window_weight == config.merged_car_window_weight == 1.0:
        return torch.randperm(n_train, generator=generator)
    early = data.starts_early(data.train_index, config.early_window_steps)  # (n_train,)
    merger = data.merger_ahead(data.train_index)  # (n_train,)
    merged_car = data.from_ramp(data.train_index)  # (n_train,)
    weights = (torch.where(early, config.early_window_weight, 1.0)
               * torch.where(merger, config.merger_window_weight, 1.0)
               * torch.where(merged_car, config.merged_car_window_weight, 1.0)).double()
    return torch.multinomial(weights, n_train, replacement=True, generator=generator)


def _train_epoch(run: _Step, data: WindowData, order: torch.Tensor, local_batch: int, steps_per_epoch: int,
                 step: int, epoch: int, bar: Any, step_rows: list[dict[str, float]],
                 world: int) -> tuple[dict[str, float], int]:
    """One epoch of optimizer steps; returns the window-weighted mean of each loss term and the step count."""
    config, context, optimizer = run.config, run.context, run.optimizer
    sums: dict[str, float] = {}
    seen = 0
    for i in range(steps_per_epoch):
        if config.max_steps and step >= config.max_steps:
            break
        chunk = data.train_index[order[i * local_batch:(i + 1) * local_batch]]
        if len(chunk) == 0:
            break
        context.kl_scale = min(1.0, (step + 1) / config.kl_warmup_steps) if config.kl_warmup_steps else 1.0
        for group in optimizer.param_groups:
            group['lr'] = _learning_rate(config, step, run.total_steps)
        terms = run.model(data.batch(chunk, leaders=context.rollout_loss.leader_rollout), context)
        optimizer.zero_grad(set_to_none=True)
        terms['loss'].backward()
        if config.grad_clip:
            torch.nn.utils.clip_grad_norm_(run.policy.parameters(), config.grad_clip)
        optimizer.step()
        step += 1
        values = {k: float(v.detach()) for k, v in terms.items()}
        for key, value in values.items():
            sums[key] = sums.get(key, 0.0) + value * len(chunk)
        seen += len(chunk)
        step_rows.append({'step': step, 'epoch': epoch, 'lr': optimizer.param_groups[0]['lr'], **values})
        if bar is not None:
            bar.update(1)
            bar.set_postfix(epoch=epoch, loss=f'{values["loss"]:.4f}', refresh=False)
    totals = _reduce_sums(dict(sums, windows=float(seen)), world)
    windows = max(totals.pop('windows'), 1.0)
    return {k: v / windows for k, v in totals.items()}, step


def _validate(objective: Objective, data: WindowData, val_index: torch.Tensor, prior_index: torch.Tensor,
              context: LossContext, config: TrainConfig, rank: int,
              world: int) -> tuple[dict[str, float], dict[str, float]]:
    """Return the validation losses (full β, with their own seeded latent draws, so training is not disturbed)."""
    objective.eval()
    context.kl_scale = 1.0
    with torch.random.fork_rng():
        torch.manual_seed(config.seed + 7919 + rank)
        val = evaluate(objective, data, val_index, context, config.val_batch_size, rank, world)
        prior: dict[str, float] = {}
        # with Huber terms, the prior's rollouts beside the posterior's; the score's are the prior's already
        if len(prior_index) and isinstance(objective.policy, LatentRolloutPolicy) and config.rollout_loss.huber_rollout:
            context.from_prior = True
            prior = evaluate(objective, data, prior_index, context, config.val_batch_size, rank, world)
            context.from_prior = False
    return val, prior


def _dataset_record(data: WindowData, dataset_path: str | Path | None, val_index: torch.Tensor,
                    calibration_index: torch.Tensor) -> dict[str, Any]:
    """Return what the checkpoint records of its training data."""
    dataset = data.dataset
    return {'path': str(dataset_path) if dataset_path else None,
            'sha256': _sha256(dataset_path) if dataset_path else None, 'seed': dataset.config.seed,
            'config': dataclasses.asdict(dataset.config), 'meta': dataset.meta,
            'train_windows': int(len(data.train_index)), 'val_windows': int(len(val_index)),
            'calibration_windows': int(len(calibration_index))}


def _epoch_message(config: TrainConfig, row: dict[str, Any], train_metrics: dict[str, float],
                   val: dict[str, float], prior: dict[str, float], improved: bool) -> str:
    """Return the line printed after each epoch."""
    return (f'epoch {row["epoch"]}/{config.epochs}: train {train_metrics.get("loss", math.nan):.4f}  '
            f'val {val["loss"]:.4f}' + (f'  val(prior) {prior["loss"]:.4f}' if prior else '')
            + f'  {row["seconds"]:.0f} s' + ('  * best' if improved else ''))


def _validation_windows(data: WindowData, config: TrainConfig, world: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Return the validation windows (at most config.val_windows of them) and the calibration windows held out."""
    val_index, calibration_index = data.validation_split(config.calibration_holdout, config.seed)
    if config.val_windows:
        shuffled = torch.randperm(len(val_index), generator=torch.Generator().manual_seed(config.seed))
        val_index = val_index[shuffled[:config.val_windows]]
    if len(data.train_index) < world or len(val_index) == 0:
        raise DatasetError('dataset: need training and validation windows (use more episodes)')
    return val_index, calibration_index


def _schedule(config: TrainConfig, n_train: int, world: int) -> tuple[int, int, int]:
    """(windows per process and step, steps per epoch, steps in all)."""
    local_batch = max(1, config.batch_size // world)
    steps_per_epoch = max(1, n_train // (local_batch * world)) if world > 1 else math.ceil(n_train / local_batch)
    total_steps = steps_per_epoch * config.epochs
    if config.max_steps:
        total_steps = min(total_steps, config.max_steps)
    return local_batch, steps_per_epoch, total_steps


def _progress_bar(model_name: str, total_steps: int) -> Any:
    from tqdm import tqdm
    return tqdm(total=total_steps, desc=f'train {model_name}', unit='step', dynamic_ncols=True,
                mininterval=0.5 if sys.stderr.isatty() else 30.0)


def _curve_paths(out: Path) -> dict[str, Path]:
    """Where the loss curves of a checkpoint go: beside it."""
    stem = out.with_suffix('')
    return {'epochs': Path(f'{stem}_loss.csv'), 'steps': Path(f'{stem}_steps.csv'), 'plot': Path(f'{stem}_loss.png')}


def _nothing_trained(model_name: str, epoch_rows: list[dict[str, float]], out: Path) -> 'TrainingError':
    last = epoch_rows[-1]['val_loss'] if epoch_rows else math.nan
    return TrainingError(f'{model_name}: no epoch gave a finite validation loss (last: {last}); '
                         f'no checkpoint written to {out}')


class TrainingError(RuntimeError):
    """Training ran but produced nothing usable (e.g. the losses were never finite)."""


ROLLOUT_BYTES_PER_ROW_STEP = 3_300
"""Memory that training holds per rolled-out row and future step of NIDM's shipped configuration, gradients
included: measured as the growth of the peak RSS of `nidm train` with batch × K from 2,048 to 16,384 rows
(about 160 kB per row over 50 steps). An estimate for the other rollout models' sizes too [B]."""


def _memory_check(policy: Any, config: TrainConfig, local_batch: int, future_steps: int) -> None:
    """Refuse a batch whose closed-loop rollouts would not fit in the memory the machine has free (TrainingError)."""
    if not isinstance(policy, LatentRolloutPolicy):
        return  # the one-step likelihoods of the other models hold one window's history per row
    loss = config.rollout_loss
    rows = local_batch * ((loss.prior_samples if loss.samples_rolled_out else 0) + (1 if loss.huber_rollout else 0))
    need = rows * future_steps * ROLLOUT_BYTES_PER_ROW_STEP
    free = short_of_memory(need)
    if free is not None:
        raise TrainingError(f'a batch of {local_batch} windows x {rows // local_batch} rollouts needs about '
                            f'{need / 1e9:.1f} GB for its rollouts and {free / 1e9:.1f} GB are free; lower '
                            '--batch-size or --prior-samples')


def short_of_memory(need: int) -> int | None:
    """Return the bytes free where `need` bytes would take more than 80 % of them, else None (also where unknown)."""
    free = available_memory()
    return free if free is not None and need > 0.8 * free else None


def available_memory() -> int | None:
    """Bytes the machine has available now (Linux's MemAvailable), or None where that cannot be read."""
    try:
        with open('/proc/meminfo') as meminfo:
            for line in meminfo:
                if line.startswith('MemAvailable:'):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, 'rb') as handle:
        for block in iter(lambda: handle.read(1 << 20), b''):
            digest.update(block)
    return digest.hexdigest()


def _learning_rate(config: TrainConfig, step: int, total_steps: int) -> float:
    """Cosine decay from learning_rate to final_lr_fraction·learning_rate over the run."""
    progress = min(1.0, step / max(total_steps - 1, 1))
    fraction = config.final_lr_fraction + (1.0 - config.final_lr_fraction) * 0.5 * (1.0 + math.cos(math.pi * progress))
    return config.learning_rate * fraction


def _record_final(out: Path, epoch_rows: list[dict[str, float]], seconds: float) -> None:
    """Add the final epoch's losses and the total time to the kept checkpoint's metrics (its digest renewed)."""
    update_metrics(out, final_epoch=json.loads(json.dumps(epoch_rows[-1])), total_seconds=round(seconds, 1),
                   epochs_run=len(epoch_rows))


def _write_csv(path: Path, rows: list[dict[str, float]]) -> None:
    if not rows:
        return
    keys = list(dict.fromkeys(k for row in rows for k in row))
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, 'w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=keys)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f'{v:.6g}' if isinstance(v, float) else v) for k, v in row.items()})


def _plot(path: Path, model_name: str, step_rows: list[dict[str, float]], epoch_rows: list[dict[str, float]]) -> None:
    """Loss curves: every term per training step (smoothed) and per validation epoch."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    if not step_rows:
        return
    terms = [k for k in step_rows[0] if k not in ('step', 'epoch', 'lr')]
    fig, axes = plt.subplots(1, len(terms), figsize=(4.2 * len(terms), 3.4), squeeze=False)
    steps = np.array([r['step'] for r in step_rows])
    val_steps = np.array([r['step'] for r in epoch_rows])
    window = max(1, min(20, len(step_rows) // 10))
    for ax, term in zip(axes[0], terms):
        values = np.array([r[term] for r in step_rows])
        smooth = np.convolve(values, np.ones(window) / window, mode='valid')
        ax.plot(steps[window - 1:], smooth, color='tab:red', label='train')
        if f'val_{term}' in epoch_rows[0]:
            ax.plot(val_steps, [r[f'val_{term}'] for r in epoch_rows], 'o-', color='tab:blue', label='validation')
        if f'val_prior_{term}' in epoch_rows[0]:
            ax.plot(val_steps, [r[f'val_prior_{term}'] for r in epoch_rows], 's--', color='tab:green',
                    label='validation, Z from prior')
        ax.set_title(term)
        ax.set_xlabel('step')
        if (values > 0).all():  # likelihoods can be negative; losses and KL are not
            ax.set_yscale('log')
        ax.grid(alpha=0.3)
    axes[0][0].legend()
    fig.suptitle(f'{model_name} training')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
