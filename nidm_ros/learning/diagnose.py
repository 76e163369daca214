"""
A quick check of trained checkpoints on validation windows, without the closed-loop simulator.

Each checkpoint rolls out K prior samples per validation window over the 5 s future with the
other vehicles teacher-forced from the data (the training rollout, at test time), and reports
the RWSE of position and speed at 1, 3 and 5 s; how calibrated the samples are: the share of
windows whose true position lies outside the samples' range (calibrated: 2/(K + 1)) and the KS
distance of the rank histogram from uniform (with a calibrated predictor's for the same counts)
at 1, 3 and 5 s; and for NIDM the coverage of the true θ_IDM by the central 90 % of its samples
(calibrated: (K − 1)·0.9/(K + 1), 73.6 % at K = 10), the Spearman rank correlation of the
estimated θ_IDM (mean over samples) with the drivers' true parameters, and the mean merger
attention where the simulated driver did and did not yield. The closed-loop evaluation proper
is `nidm evaluate`.

The windows are drawn from the calibration split by default: the validation episodes that the
checkpoint's training held out of its validation loss (`TrainConfig.calibration_holdout`), so
that a recipe chosen on these figures was chosen on data that chose nothing else.

Its command line is `nidm diagnose` (nidm_ros.commands.diagnose).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from nidm_ros.data.features import CH
from nidm_ros.errors import InputError
from nidm_ros.evaluation.calibration import (
    calibrated_interval_coverage,
    calibrated_outside_share,
    calibrated_rank_ks,
    horizon_indices,
    outside_range,
    parameter_coverage,
    pit_ranks,
    rank_histogram,
    rank_ks,
)
from nidm_ros.learning.batches import WindowData
from nidm_ros.learning.checkpoint import load_checkpoint
from nidm_ros.learning.objective import rollout
from nidm_ros.learning.scene import FeatureScaler
from nidm_ros.learning.train import TrainConfig
from nidm_ros.sim.config import IDM_PARAMETERS

HORIZONS_S = (1.0, 3.0, 5.0)
BYTES_PER_ROW = 7_000
"""Memory a diagnosis holds per rolled-out row (window × sample, 50 steps, no gradients): the growth of the peak RSS
of `nidm diagnose models/nidm.pt` from 3000 × 10 to 3000 × 40 rows [B]."""
THETA_LEVEL = 0.9
"""Nominal level of the central θ_IDM interval whose coverage is reported."""


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman rank correlation of two samples (continuous values, so ties are negligible)."""
    ranks = [np.argsort(np.argsort(x)).astype(np.float64) for x in (a, b)]
    return float(np.corrcoef(ranks[0], ranks[1])[0, 1])


def sample_calibration(position: np.ndarray, true_position: np.ndarray, dt: float,
                       theta: np.ndarray | None = None, true_theta: np.ndarray | None = None) -> dict:
    """
    How calibrated K sampled futures (and θ_IDM samples) are, at HORIZONS_S.

    :param position: (m, K, F) sampled positions [m].
    :param true_position: (m, F) true positions [m].
    :param dt: Δt [s].
    :param theta: (m, K, 5) sampled θ_IDM, or None.
    :param true_theta: (m, 5) the drivers' true θ_IDM.
    :return: 'outside' {horizon s: share}, 'rank_ks' {horizon s: KS distance}, their calibrated
        references 'calibrated_outside' and 'calibrated_rank_ks' (mean), and with θ 'theta_coverage'
        {parameter: share inside the central 90 %} and 'calibrated_theta_coverage'.
    """
    drivers, samples, steps = position.shape
    horizons = [h for h in HORIZONS_S if round(h / dt) <= steps]
    index = horizon_indices(horizons, dt, steps)
    outside = outside_range(position, true_position, index).mean(axis=0)  # (S,)
    ks = rank_ks(rank_histogram(pit_ranks(position, true_position, index), samples))  # (S,)
    out = {'samples': samples, 'windows': drivers,
           'outside': {h: float(v) for h, v in zip(horizons, outside)},
           'rank_ks': {h: float(v) for h, v in zip(horizons, ks)},
           'calibrated_outside': calibrated_outside_share(samples),
           'calibrated_rank_ks': calibrated_rank_ks(drivers, samples).mean}
    if theta is not None and true_theta is not None:
        covered = parameter_coverage(theta, true_theta, THETA_LEVEL).mean(axis=0)  # (5,)
        out['theta_coverage'] = {name: float(v) for name, v in zip(IDM_PARAMETERS, covered)}
        out['calibrated_theta_coverage'] = calibrated_interval_coverage(samples, THETA_LEVEL)
    return out


@torch.no_grad()
def diagnose(path: Path, data: WindowData, windows: torch.Tensor, samples: int, seed: int) -> dict:
    """
    Teacher-forced prior rollouts of one checkpoint on the given validation windows.

    :return: 'rwse_position' and 'rwse_speed' {horizon s: value}, the keys of `sample_calibration`,
        and for NIDM 'spearman' {parameter: ρ} and 'attention' {'yielding': mean w_m, 'not_yielding': mean w_m}.
    """
    policy, info = load_checkpoint(path)
    dataset, dt = data.dataset, info.dt
    features = FeatureScaler(info.scaler, info.ramp_end)
    batch = data.batch(windows)
    torch.manual_seed(seed)
    state = policy.begin(batch.history, samples)
    result, state = rollout(policy, state, batch.channels.repeat_interleave(samples, 0), features, dt)
    steps = batch.channels.shape[1]
    track, start = data.windows[windows, 0], data.windows[windows, 1]
    future = start[:, None] + torch.arange(1, steps + 1)
    true_x, true_v = data.positions[track[:, None], future], data.tracks[track[:, None], future, CH['ego_speed']]
    position = result.position.view(len(windows), samples, steps)
    speed = result.speed.view(len(windows), samples, steps)
    out: dict = {'rwse_position': {}, 'rwse_speed': {}}
    for horizon in HORIZONS_S:
        k = int(round(horizon / dt)) - 1
        if k < steps:
            out['rwse_position'][horizon] = float(((position[..., k] - true_x[:, None, k]) ** 2).mean().sqrt())
            out['rwse_speed'][horizon] = float(((speed[..., k] - true_v[:, None, k]) ** 2).mean().sqrt())
    theta = policy.idm_parameters(state)
    tracks = track.numpy()
    true_theta = np.stack([dataset.track_info[name][tracks] for name in IDM_PARAMETERS], axis=-1)  # (m, 5)
    sampled_theta = None if theta is None else theta.view(len(windows), samples, -1).double().numpy()  # (m, K, 5)
    if samples >= 2:
        out.update(sample_calibration(position.double().numpy(), true_x.double().numpy(), dt, sampled_theta,
                                      true_theta))
    if sampled_theta is not None:
        estimate = sampled_theta.mean(1)
        out['spearman'] = {name: spearman(estimate[:, i], true_theta[:, i]) for i, name in enumerate(IDM_PARAMETERS)}
    if result.attention is not None:
        yielding = dataset.tracks[tracks[:, None], (start[:, None] + torch.arange(steps)).numpy(), CH['attention']] > 0
        w_merger = result.attention[..., 1].view(len(windows), samples, steps).mean(1).numpy()
        out['attention'] = {'yielding': float(w_merger[yielding].mean()) if yielding.any() else float('nan'),
                            'not_yielding': float(w_merger[~yielding].mean())}
    return out


def diagnosis_windows(data: WindowData, checkpoints: list[Path], split: str, count: int, seed: int,
                      early_steps: int = -1) -> torch.Tensor:
    """
    Return random windows of a validation split, the same for every checkpoint so that their figures compare.

    `count` random windows (fixed seed) of a validation split: 'calibration' (the episodes a
    training held out of its validation loss), 'selection' (the rest) or 'validation' (all). The
    split is that of the checkpoints that hold episodes out; checkpoints that held none out (trained
    before the split existed) are scored on the same windows, which their validation loss saw (it
    chose their epoch and nothing else).

    With `early_steps` >= 0, only the windows that start within that many steps of their track's
    first predictable step (where the closed-loop protocol starts) are drawn from.
    """
    splits = set()
    for checkpoint in checkpoints:
        _, info = load_checkpoint(checkpoint)
        trained = TrainConfig.of_mapping(info.train_config)  # older checkpoints: no held-out episodes
        if trained.calibration_holdout > 0:
            splits.add((trained.calibration_holdout, trained.seed))
    if len(splits) > 1:
        raise InputError('the checkpoints hold different validation episodes out '
                         f'(calibration_holdout, seed: {sorted(splits)}); diagnose them apart')
    if not splits and split != 'validation':
        raise InputError(f'{", ".join(str(c) for c in checkpoints)}: no training held validation episodes out '
                         '(calibration_holdout 0); use --split validation')
    selection, calibration = data.validation_split(*splits.pop()) if splits else (data.val_index, data.val_index[:0])
    index = {'calibration': calibration, 'selection': selection, 'validation': data.val_index}[split]
    if early_steps >= 0:
        index = index[data.starts_early(index, early_steps)]
    order = torch.randperm(len(index), generator=torch.Generator().manual_seed(seed))
    return index[order[:count]]
