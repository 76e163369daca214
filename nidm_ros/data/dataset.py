"""
The training dataset: simulated episodes cut into 3 s history / 5 s future windows.

`build_dataset` simulates the episodes, follows every main-road driver as a track, keeps the
windows whose ego has a leader throughout (the authors' rule; the lead car is never predicted)
and that contain some acceleration (|a| > 0.1 m/s² in the history and in the future), splits
70/30 by episode and fits the standardization statistics on the training split only (the
authors' code fitted them on both splits). With `merged_cars` (the default) it also follows the
on-ramp car after its merge, as the predictor predicts it: from the step it has finished merging
and has a leader, its history reaching back onto the ramp (the authors followed main-road
drivers only, so a model never saw a car come in from the ramp). The file carries its metadata: seed, simulator
config, feature names and units, scaler, window sizes and a format tag, so that training can
refuse a dataset it does not understand.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
import json
import os
from pathlib import Path
import secrets
import time
from typing import Any, ClassVar
import zipfile

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from nidm_ros import __version__
from nidm_ros.configuration import Validated
from nidm_ros.data.features import (
    CH,
    episode_tracks,
    FEATURES,
    LEADER_FEATURES,
    MERGER_FEATURES,
    N_FEATURES,
    SCALED_FEATURES,
    scene_features,
    TRACK_CHANNELS,
)
from nidm_ros.errors import InputError
from nidm_ros.sim.config import ConfigError, SimConfig
from nidm_ros.worlds import check_world, describe, simulate

DATASET_FORMAT = 'nidm_ros.dataset/1'


class DatasetError(InputError):
    """A dataset file is missing, corrupt or of another format."""


@dataclass(frozen=True)
class DatasetConfig(Validated):
    """How episodes become training windows."""

    episodes: int = 500
    """Number of simulated episodes."""
    seed: int = 2021
    """Seed of the episodes (episode k spawns from SeedSequence([seed, k]))."""
    history_steps: int = 30
    """Length of the motion history, 3 s at 10 Hz."""
    future_steps: int = 50
    """Length of the predicted future, 5 s at 10 Hz."""
    train_fraction: float = 0.7
    """Share of episodes in the training split; the rest is validation."""
    min_activity: float = 0.1
    """A window is kept only if |a| exceeds this somewhere in its history and in its future [m/s²]."""
    split_seed: int = 2021
    """Seed of the episode shuffle that makes the split."""
    world: str = 'builtin'
    """Where the episodes come from: 'builtin' (nidm_ros.sim) or 'sumo' (nidm_ros.sumo)."""
    merged_cars: bool = True
    """Also keep the windows of every on-ramp car that start once it has merged and has a leader
    throughout its future (its history may lie on the ramp, without a leader: the scene the
    predictor sees). False: main-road drivers only, the authors' data (and every file written
    before the field existed)."""

    FIELDS_BEFORE_THEY_EXISTED: ClassVar[dict[str, Any]] = {'merged_cars': False}
    """What a dataset record written before a field existed meant by leaving it out (the convention
    of the model configurations too: `checkpoint.load_checkpoint`)."""

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> 'DatasetConfig':
        """Return the configuration that a dataset file or a checkpoint's dataset record holds."""
        return cls(**{**cls.FIELDS_BEFORE_THEY_EXISTED, **record})

    def validate(self) -> 'DatasetConfig':
        """Raise ConfigError for sizes that make no window."""
        if self.episodes < 2:
            raise ConfigError('dataset.episodes: need at least 2 episodes (one per split)')
        if self.seed < 0 or self.split_seed < 0:
            raise ConfigError(f'dataset: seed and split_seed must be >= 0, got {self.seed} and {self.split_seed}')
        if self.history_steps < 1 or self.future_steps < 1:
            raise ConfigError('dataset: history_steps and future_steps must be positive')
        if not 0.0 < self.train_fraction < 1.0:
            raise ConfigError('dataset.train_fraction: must be strictly between 0 and 1')
        check_world(self.world)
        return self


@dataclass(frozen=True)
class Scaler:
    """Standardization statistics, fitted on the training split only."""

    feature_mean: list[float]
    """Mean of each of the 13 features over training rows where the feature is defined."""
    feature_std: list[float]
    """Standard deviation of each feature (1 for merger_exists, which is not scaled)."""
    fill: list[float]
    """Value of a feature whose vehicle is missing: its training mean (the paper's dummy value)."""
    accel_mean: float
    """Mean of the future ego accelerations [m/s²]."""
    accel_std: float
    """Standard deviation of the future ego accelerations [m/s²]."""
    displacement_mean: list[float]
    """Mean of the ego displacement x^{t+k} − x^t for k = 1..future_steps [m]."""
    displacement_std: list[float]
    """Standard deviation of that displacement per step [m]."""


@dataclass
class Dataset:
    """Tracks, windows and metadata; windows index tracks as (track, start)."""

    tracks: NDArray[np.float32]
    """(n_tracks, steps, len(TRACK_CHANNELS)) raw channels."""
    windows: NDArray[np.int64]
    """(n_windows, 2): track index and the step t at which prediction starts."""
    split: NDArray[np.bool_]
    """(n_windows,) True for training windows, False for validation."""
    track_info: dict[str, NDArray]
    """Per track: episode, vehicle, ψ (aggressiveness) and the true driver parameters."""
    scaler: Scaler
    config: DatasetConfig
    sim_config: SimConfig
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def history_steps(self) -> int:
        return self.config.history_steps

    @property
    def future_steps(self) -> int:
        return self.config.future_steps

    def features(self) -> NDArray[np.float32]:
        """(n_tracks, steps, 13) unscaled features of every track step, missing vehicles filled."""
        return scene_features(self.tracks, np.asarray(self.scaler.fill, np.float32),
                              self.sim_config.road.ramp_end).astype(np.float32)

    def save(self, path: str | Path) -> Path:
        """
        Write the dataset to exactly `path` (one .npz file with its metadata), atomically.

        A partly written file never replaces a good one.

        :raises OSError: when the folder cannot be made or the file cannot be written.
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = dict(self.meta, format=DATASET_FORMAT, version=__version__, config=asdict(self.config),
                    sim_config=self.sim_config.to_dict(), scaler=asdict(self.scaler),
                    channels=list(TRACK_CHANNELS), features=[list(f) for f in FEATURES])
        tmp = path.with_name(f'.{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp')
        try:
            arrays = {'meta': np.array(json.dumps(meta)), 'tracks': self.tracks, 'windows': self.windows,
                      'split': self.split, **{f'info_{k}': v for k, v in self.track_info.items()}}
            # np.savez's uncompressed zip: several times the bytes of a deflated one, and much faster to
            # write and to read (`load` reads both)
            with open(tmp, 'xb') as handle, zipfile.ZipFile(handle, 'w', zipfile.ZIP_STORED) as zf:
                for name, values in arrays.items():
                    with zf.open(f'{name}.npy', 'w', force_zip64=True) as member:
                        np.lib.format.write_array(member, np.asanyarray(values), allow_pickle=False)
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()
        return path

    @staticmethod
    def load(path: str | Path) -> 'Dataset':
        """Read a dataset; raise DatasetError if it is not one this version understands."""
        path = Path(path)
        if path.is_dir():
            raise DatasetError(f'{path} is a folder, not a dataset file')
        if not path.is_file():
            raise DatasetError(f'{path}: no such dataset file (make one with `nidm dataset`)')
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data['meta']))
                arrays = {k: data[k] for k in data.files if k != 'meta'}
        except Exception as error:  # noqa: BLE001 - an empty or cut file: BadZipFile, EOFError, zlib.error, ...
            text = str(error).strip().splitlines()[0] if str(error).strip() else 'no detail'
            raise DatasetError(f'{path}: not a readable nidm dataset ({type(error).__name__}: {text})') from None
        if not isinstance(meta, dict) or meta.get('format') != DATASET_FORMAT:
            found = meta.get('format') if isinstance(meta, dict) else type(meta).__name__
            raise DatasetError(f'{path}: dataset format {found!r}, expected {DATASET_FORMAT!r}')
        if meta.get('channels') != list(TRACK_CHANNELS) or meta.get('features') != [list(f) for f in FEATURES]:
            raise DatasetError(f'{path}: its channels or features differ from this version of nidm_ros; '
                               'rebuild it with `nidm dataset`')
        try:
            dataset = Dataset(tracks=arrays.pop('tracks'), windows=arrays.pop('windows'), split=arrays.pop('split'),
                              track_info={k[5:]: v for k, v in arrays.items() if k.startswith('info_')},
                              scaler=Scaler(**meta['scaler']), config=DatasetConfig.from_record(meta['config']),
                              sim_config=SimConfig.from_dict(meta['sim_config']),
                              meta={k: meta[k] for k in ('seed', 'created_s', 'version', 'sumo_version',
                                                         'sumo_config') if k in meta})
        except (KeyError, TypeError, ConfigError) as error:
            raise DatasetError(f'{path}: incomplete dataset ({type(error).__name__}: {error})') from None
        if 'from_ramp' not in dataset.track_info:  # written before the merged cars: main-road drivers only
            dataset.track_info['from_ramp'] = np.zeros(len(dataset.tracks), bool)
        problem = dataset.problem()
        if problem:
            raise DatasetError(f'{path}: {problem}; rebuild it with `nidm dataset`')
        return dataset

    def problem(self) -> str:
        """'' for a usable dataset, else what is wrong (shapes, non-finite values, windows out of range)."""
        tracks, windows, split = self.tracks, self.windows, self.split
        if tracks.ndim != 3 or tracks.shape[2] != len(TRACK_CHANNELS) or tracks.dtype.kind != 'f':
            return f'tracks of shape {tracks.shape} ({tracks.dtype}), expected (tracks, steps, {len(TRACK_CHANNELS)})'
        if not np.isfinite(tracks).all():
            return f'{int((~np.isfinite(tracks)).sum())} of its {tracks.size} track values are not finite'
        if windows.ndim != 2 or windows.shape[1] != 2 or windows.dtype.kind not in 'iu' or len(windows) == 0:
            return f'windows of shape {windows.shape} ({windows.dtype}), expected (n > 0, 2) integers'
        if split.shape != (len(windows),) or split.dtype != np.bool_:
            return f'split of shape {split.shape} ({split.dtype}), expected ({len(windows)},) booleans'
        h, f = self.config.history_steps, self.config.future_steps
        if (windows[:, 0].min() < 0 or windows[:, 0].max() >= len(tracks) or windows[:, 1].min() < h
                or windows[:, 1].max() + f >= tracks.shape[1]):
            return 'windows point outside the tracks'
        scaler = asdict(self.scaler)
        if not all(np.isfinite(np.asarray(v, np.float64)).all() for v in scaler.values()):
            return 'its scaler has non-finite values'
        return ''


def find_windows(tracks: NDArray[np.float32], has_leader: NDArray[np.bool_], config: DatasetConfig,
                 from_ramp: NDArray[np.bool_] | None = None,
                 merged: NDArray[np.bool_] | None = None) -> NDArray[np.int64]:
    """
    Find every (track, t) whose history t−H+1..t and future t..t+F are usable.

    A main-road driver's window needs a leader in every row (the authors' rule). An on-ramp car's
    needs to have merged by row t and a leader from row t on: what the predictor asks of a vehicle
    it predicts; its history may lie on the ramp.

    :param has_leader: (n_tracks, steps) the ego has a leader.
    :param from_ramp: (n_tracks,) the track is an on-ramp car's (default: none is).
    :param merged: (n_tracks, steps) an on-ramp car has finished its merge (read where from_ramp).
    :return: (n_windows, 2) track index and prediction start t.
    """
    h, f = config.history_steps, config.future_steps
    n_tracks, n_steps, _ = tracks.shape
    starts = np.arange(h, n_steps - f)  # t − h + 1 ≥ 1, so a^{t−1} exists in every history row
    if len(starts) == 0:
        raise ConfigError(f'episodes of {n_steps} steps are too short for {h} + {f} step windows')
    leader_ok = _count_in_rows(has_leader, starts, -h + 1, f + 1) == h + f  # (n_tracks, n_starts): rows t−H+1 … t+F
    if from_ramp is not None and from_ramp.any():
        assert merged is not None, 'find_windows: an on-ramp track needs its merged rows'
        after_merge = merged[:, starts] & (_count_in_rows(has_leader, starts, 0, f + 1) == f + 1)  # rows t … t+F
        leader_ok = np.where(from_ramp[:, None], after_merge, leader_ok)
    active = np.abs(tracks[..., CH['ego_accel']]) > config.min_activity
    history_active = _count_in_rows(active, starts, -h + 1, 1) > 0  # a^{t−H+1} … a^t
    future_active = _count_in_rows(active, starts, 0, f) > 0  # a^t … a^{t+F−1}
    keep = leader_ok & history_active & future_active
    track, start = np.nonzero(keep)
    return np.stack([track, starts[start]], axis=1).astype(np.int64)


def _count_in_rows(flags: NDArray[np.bool_], starts: NDArray[np.int64], first: int, end: int) -> NDArray[np.int64]:
    """(n_tracks, n_starts) how many of the rows t+first … t+end−1 are flagged, for every t in starts (prefix sums)."""
    counts = np.zeros((flags.shape[0], flags.shape[1] + 1), dtype=np.int64)
    np.cumsum(flags, axis=1, out=counts[:, 1:])  # counts[:, k]: flagged rows before row k
    return counts[:, starts + end] - counts[:, starts + first]


def fit_scaler(tracks: NDArray[np.float32], windows: NDArray[np.int64], ramp_end: float,
               config: DatasetConfig) -> Scaler:
    """Fit the feature, acceleration and displacement statistics on the given (training) windows."""
    h, f = config.history_steps, config.future_steps
    edges = np.zeros((tracks.shape[0], tracks.shape[1] + 1), dtype=np.int64)  # +1 at a window's first row, -1 after
    np.add.at(edges, (windows[:, 0], windows[:, 1] - h + 1), 1)
    np.add.at(edges, (windows[:, 0], windows[:, 1] + f), -1)
    used = np.cumsum(edges, axis=1)[:, :-1] > 0  # (n_tracks, steps): the rows some window covers
    # (n_rows, C): np.compress is the same selection as tracks[used], and faster
    rows = np.compress(used.reshape(-1), tracks.reshape(-1, tracks.shape[-1]), axis=0).astype(np.float64)
    raw = scene_features(rows, np.zeros(N_FEATURES), ramp_end)
    mean, std = np.zeros(N_FEATURES), np.ones(N_FEATURES)
    # each feature's statistics over the rows where it is defined: the leader's and the merger's
    # features where that vehicle exists, the others everywhere (one row selection per group)
    groups = [(sorted(LEADER_FEATURES), rows[:, CH['leader_exists']] > 0.5),
              (sorted(MERGER_FEATURES), rows[:, CH['merger_exists']] > 0.5),
              ([i for i in range(N_FEATURES) if i not in LEADER_FEATURES and i not in MERGER_FEATURES], None)]
    for members, present in groups:
        selected = raw if present is None else raw[present]  # (n_present, N_FEATURES)
        for i in members:
            values = np.ascontiguousarray(selected[:, i]) if len(selected) else np.zeros(1)
            mean[i] = values.mean()
            if i < SCALED_FEATURES:
                std[i] = max(values.std(), 1e-6)
    mean[SCALED_FEATURES:], std[SCALED_FEATURES:] = 0.0, 1.0
    track, t = windows[:, 0], windows[:, 1]
    # a window's future rows are consecutive: gathered as runs of a sliding view of each track's channel
    accel_runs = sliding_window_view(np.ascontiguousarray(tracks[..., CH['ego_accel']]), f, axis=1)
    position_runs = sliding_window_view(np.ascontiguousarray(tracks[..., CH['ego_position']]), f + 1, axis=1)
    accel = accel_runs[track, t].astype(np.float64)  # (n_windows, F): a^t ... a^{t+F-1}
    position = position_runs[track, t].astype(np.float64)  # (n_windows, F + 1): x^t ... x^{t+F}
    displacement = position[:, 1:] - position[:, :1]
    return Scaler(feature_mean=mean.tolist(), feature_std=std.tolist(), fill=mean.tolist(),
                  accel_mean=float(accel.mean()), accel_std=float(max(accel.std(), 1e-6)),
                  displacement_mean=displacement.mean(axis=0).tolist(),
                  displacement_std=np.maximum(displacement.std(axis=0), 1e-6).tolist())


def build_dataset(config: DatasetConfig = DatasetConfig(), sim_config: SimConfig = SimConfig(),
                  progress: bool = False) -> Dataset:
    """
    Simulate episodes and cut them into windows, split by episode, with a training-only scaler.

    :param config: dataset sizes, seed and split.
    :param sim_config: the world.
    :param progress: show a progress bar while simulating.
    """
    config.validate()
    sim_config.validate()
    started = time.perf_counter()
    log = simulate(config.world, sim_config, config.seed, config.episodes, progress=progress)
    tracks, info = episode_tracks(log, sim_config, ramp_cars=config.merged_cars)
    windows = find_windows(tracks, info.pop('has_leader'), config, info['from_ramp'], info.pop('merged'))
    rng = np.random.default_rng(config.split_seed)
    shuffled = rng.permutation(log.episode_index)
    train_episodes = set(shuffled[:int(round(config.train_fraction * len(shuffled)))].tolist())
    split = np.isin(info['episode'][windows[:, 0]], list(train_episodes))
    if split.all() or not split.any():
        raise ConfigError('dataset: the split left one side without windows; use more episodes')
    # the statistics of the main-road drivers' windows, with or without the merged cars: a checkpoint
    # trained before they were added keeps its scaler and can be fine-tuned on them
    main_road = ~info['from_ramp'][windows[:, 0]]
    scaler = fit_scaler(tracks, windows[split & main_road], sim_config.road.ramp_end, config)
    return Dataset(tracks=tracks, windows=windows, split=split, track_info=info, scaler=scaler,
                   config=config, sim_config=sim_config,
                   meta={'seed': config.seed, 'created_s': round(time.perf_counter() - started, 3),
                         **describe(config.world)})
