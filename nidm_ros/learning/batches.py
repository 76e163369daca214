"""
Training batches: dataset windows gathered into tensors.

A window (track, t) predicts from step t on: its history is rows t−H+1..t, its future actions
a^t..a^{t+F−1}, its future positions x^{t+1}..x^{t+F}. The features of every track step are
standardized once, up front; a batch is then a handful of gathers.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np
import torch

from nidm_ros.data.dataset import Dataset, DatasetError
from nidm_ros.data.features import CH, N_FEATURES, TRACK_CHANNELS
from nidm_ros.learning.scene import FeatureScaler, observable


class Batch(NamedTuple):
    """B windows as tensors; all float32."""

    history: torch.Tensor
    """(B, H, 13) standardized features of rows t−H+1..t."""
    future: torch.Tensor
    """(B, F, 13) standardized features of rows t+1..t+F (they carry a^t..a^{t+F−1}), for the posterior."""
    channels: torch.Tensor
    """(B, F, C) raw observable channels of rows t..t+F−1, the other vehicles' states to teacher-force."""
    accel: torch.Tensor
    """(B, F) true ego accelerations a^t..a^{t+F−1} [m/s²]."""
    displacement: torch.Tensor
    """(B, F) true ego displacement x^{t+k} − x^t for k = 1..F [m]."""
    speed: torch.Tensor
    """(B, F) true ego speeds v^{t+1}..v^{t+F} [m/s]."""
    history_accel: torch.Tensor
    """(B, H) true ego accelerations at the history rows a^{t−H+1}..a^t [m/s²] (Latent-MLP's targets)."""
    history_channels: torch.Tensor
    """(B, H, C) raw observable channels of the history rows t−H+1..t (what a policy that reads them sees)."""
    leader_rows: torch.Tensor | None = None
    """(M,) the rows whose leader is one predicted driver throughout the window (`WindowData.batch`
    with leaders=True), or None."""
    leader: Batch | None = None
    """The M leaders' own windows from the same step t (row m is the leader of row leader_rows[m]), or None."""


class WindowData:
    """A dataset's windows ready to be gathered into batches."""

    def __init__(self, dataset: Dataset, scaler: FeatureScaler | None = None):
        """
        Hold the dataset's batches.

        :param dataset: the loaded dataset.
        :param scaler: the feature standardization (default: the dataset's own, fitted on its training split).
        """
        if dataset.tracks.ndim != 3 or dataset.tracks.shape[2] != len(TRACK_CHANNELS):
            raise DatasetError(f'dataset tracks have shape {dataset.tracks.shape}, expected '
                               f'(tracks, steps, {len(TRACK_CHANNELS)})')
        if len(dataset.windows) == 0:
            raise DatasetError('dataset has no windows')
        self.dataset = dataset
        self.scaler = scaler or FeatureScaler(dataset.scaler, dataset.sim_config.road.ramp_end)
        self.history_steps = dataset.history_steps
        self.future_steps = dataset.future_steps
        tracks = torch.from_numpy(dataset.tracks).float()  # (tracks, steps, C)
        last = int(dataset.windows[:, 1].max()) + self.future_steps
        if int(dataset.windows[:, 1].min()) < self.history_steps - 1 or last >= tracks.shape[1]:
            raise DatasetError('dataset windows reach outside their tracks')
        self.tracks = observable(tracks)
        self.positions = tracks[..., CH['ego_position']].contiguous()
        self.accels = tracks[..., CH['ego_accel']].contiguous()
        self.speeds = tracks[..., CH['ego_speed']].contiguous()
        self.features = self.scaler.features(tracks).contiguous()  # (tracks, steps, 13)
        assert self.features.shape[-1] == N_FEATURES
        self.windows = torch.from_numpy(dataset.windows).long()
        self.train_index = torch.from_numpy(dataset.split).nonzero().squeeze(1)
        self.val_index = torch.from_numpy(~dataset.split).nonzero().squeeze(1)
        self._history_offsets = torch.arange(-self.history_steps + 1, 1)
        self._future_offsets = torch.arange(0, self.future_steps)

    def batch(self, index: torch.Tensor, leaders: bool = False) -> Batch:
        """
        Gather windows into a batch.

        :param index: (B,) window indices into dataset.windows.
        :param leaders: also gather, for every window whose leader is one predicted driver
            throughout (`leader_tracks`), that leader's window from the same step.
        :return: the batch.
        """
        track, start = self.windows[index, 0], self.windows[index, 1]
        batch = self._gather(track, start)
        if not leaders:
            return batch
        rows = torch.arange(self.future_steps)
        leader = self.leader_tracks[track[:, None], start[:, None] + rows]  # (B, F)
        chained = (leader == leader[:, :1]).all(dim=1) & (leader[:, 0] >= 0)  # (B,)
        chosen = chained.nonzero().squeeze(1)  # (M,)
        return batch._replace(leader_rows=chosen, leader=self._gather(leader[chosen, 0], start[chosen]))

    def starts_early(self, index: torch.Tensor, steps: int) -> torch.Tensor:
        """(B,) whether each window starts within `steps` steps of its track's first predictable one (3 s in)."""
        return self.windows[index, 1] <= self.history_steps - 1 + steps

    def merger_ahead(self, index: torch.Tensor) -> torch.Tensor:
        """(B,) whether each window's driver has a merger ahead of it at the prediction start t."""
        track, start = self.windows[index, 0], self.windows[index, 1]
        step = self.tracks[track, start]  # (B, C) raw channels at t
        return (step[:, CH['merger_exists']] > 0.5) & (step[:, CH['merger_position']] > step[:, CH['ego_position']])

    def from_ramp(self, index: torch.Tensor) -> torch.Tensor:
        """(B,) whether each window is an on-ramp car's, after its merge (`DatasetConfig.merged_cars`)."""
        return self._track_from_ramp[self.windows[index, 0]]

    @functools.cached_property
    def _track_from_ramp(self) -> torch.Tensor:
        """(tracks,) whether each track is an on-ramp car's."""
        return torch.from_numpy(np.asarray(self.dataset.track_info['from_ramp'], bool))

    @functools.cached_property
    def leader_tracks(self) -> torch.Tensor:
        """
        Return the track of each track step's leader where that leader is a predicted driver.

        (tracks, steps) long: the track of each step's leader where that leader is a predicted
        driver (a track with a leader of its own at that step, as the closed loop predicts it),
        else −1 (no leader, the ramp car, or the frontmost car, which the closed loop replays).
        A leader's track is the track of the same episode whose ego position equals the
        follower's leader position (both copied from the same simulated array).
        """
        tracks = self.dataset.tracks
        episode = np.asarray(self.dataset.track_info['episode'])
        position, leader_x = tracks[..., CH['ego_position']], tracks[..., CH['leader_position']]
        has_leader = tracks[..., CH['leader_exists']] > 0.5  # (tracks, steps)
        out = np.full(position.shape, -1, dtype=np.int64)
        for e in np.unique(episode):
            members = np.nonzero(episode == e)[0]  # the episode's tracks
            same = leader_x[members][:, None, :] == position[members][None, :, :]  # (n, n, steps)
            same &= has_leader[members][:, None, :] & has_leader[members][None, :, :]
            found = same.any(axis=1)
            out[members] = np.where(found, members[same.argmax(axis=1)], -1)
        return torch.from_numpy(out)

    def _gather(self, track: torch.Tensor, start: torch.Tensor) -> Batch:
        """Gather the windows (track, start) of any tracks and steps with a full history and future."""
        track2 = track[:, None]
        history_rows = start[:, None] + self._history_offsets  # (B, H)
        future_rows = start[:, None] + self._future_offsets  # (B, F): t..t+F−1
        positions = self.positions[track2, future_rows + 1]  # (B, F): x^{t+1}..x^{t+F}
        return Batch(
            history=self.features[track2, history_rows],
            future=self.features[track2, future_rows + 1],
            channels=self.tracks[track2, future_rows],
            accel=self.accels[track2, future_rows],
            displacement=positions - self.positions[track, start][:, None],
            speed=self.speeds[track2, future_rows + 1],
            history_accel=self.accels[track2, history_rows],
            history_channels=self.tracks[track2, history_rows],
        )

    def speed_change_std(self) -> torch.Tensor:
        """(F,) std of the ego's speed change v^{t+k} − v^t, k = 1..F, over the training windows [m/s]."""
        track, start = self.windows[self.train_index, 0], self.windows[self.train_index, 1]
        rows = start[:, None] + torch.arange(0, self.future_steps + 1)  # (B, F + 1): t..t+F
        speed = self.speeds[track[:, None], rows].double()
        return (speed[:, 1:] - speed[:, :1]).std(dim=0).clamp_min(1e-6).float()

    def validation_split(self, holdout: float, seed: int = 2021) -> tuple[torch.Tensor, torch.Tensor]:
        """
        Split the validation windows by episode.

        Split the validation windows by episode into a selection part (training's validation loss,
        the choice of epoch) and a calibration part held out from it (the choice of recipe, `diagnose`).

        :param holdout: share of the validation episodes held out, in [0, 1).
        :param seed: the split's seed (episodes drawn by a fixed permutation).
        :return: (selection, calibration) window indices; the calibration part is empty for holdout 0.
        """
        if not 0.0 <= holdout < 1.0:
            raise ValueError(f'validation_split: holdout must be in [0, 1), got {holdout}')
        episode = torch.as_tensor(self.dataset.track_info['episode'])[self.windows[self.val_index, 0]]  # (V,)
        episodes = torch.unique(episode)
        order = torch.randperm(len(episodes), generator=torch.Generator().manual_seed(seed))
        held = episodes[order[:int(round(holdout * len(episodes)))]]
        calibration = torch.isin(episode, held)
        return self.val_index[~calibration], self.val_index[calibration]
