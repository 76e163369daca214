"""
Run whole episodes: seeded spawn, a batched rollout of `step`, and the log of every step.

Episode k of seed s always spawns from its own generator, SeedSequence([s, k]), so an episode is
the same whether it is simulated alone or in a batch of any size.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
import json
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from nidm_ros import __version__
from nidm_ros.sim import kernel
from nidm_ros.sim.config import ConfigError, SimConfig
from nidm_ros.sim.drivers import Drivers, spawn_episode
from nidm_ros.sim.world import initial_state, traffic_of, TrafficState

LOG_FORMAT = 'nidm_ros.episode_log/1'
EPISODE_CHUNK = 200_000
"""Vehicle-steps per call of the compiled episode loop (a progress bar advances between calls)."""


@dataclass(frozen=True)
class EpisodeLog:
    """
    Every step of a batch of episodes.

    Per-step fields are (episodes, steps, vehicles): row t holds the state at time t·dt and what
    was decided at t. Driver fields are (episodes, vehicles); padding slots have exists False.
    """

    seed: int
    episode_index: NDArray[np.int64]
    drivers: Drivers
    position: NDArray[np.float64]
    speed: NDArray[np.float64]
    accel: NDArray[np.float64]
    lateral: NDArray[np.float64]
    lane: NDArray[np.int8]
    merge_state: NDArray[np.int8]
    leader: NDArray[np.int64]
    merger: NDArray[np.int64]
    attention: NDArray[np.bool_]
    merge_decision: NDArray[np.bool_]
    collision: NDArray[np.bool_]

    @property
    def n_episodes(self) -> int:
        """Return the number of episodes."""
        return self.position.shape[0]

    @property
    def n_steps(self) -> int:
        """Return the number of logged steps per episode."""
        return self.position.shape[1]

    def episode(self, k: int) -> 'EpisodeLog':
        """Return the log of the k-th episode of the batch, as a batch of one."""
        def cut(a):
            return a[k:k + 1]
        return EpisodeLog(seed=self.seed, episode_index=cut(self.episode_index),
                          drivers=Drivers(**{n: cut(a) for n, a in self.drivers.as_arrays().items()}),
                          **{f.name: cut(getattr(self, f.name)) for f in fields(self)
                             if f.name not in ('seed', 'episode_index', 'drivers')})

    def save(self, path: str | Path, config: SimConfig) -> None:
        """Write the log and its configuration to one .npz file."""
        arrays = {f.name: getattr(self, f.name) for f in fields(self)
                  if f.name not in ('seed', 'drivers')}
        arrays.update({f'driver_{n}': a for n, a in self.drivers.as_arrays().items()})
        meta = {'format': LOG_FORMAT, 'version': __version__, 'seed': self.seed, 'config': config.to_dict()}
        np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)

    @staticmethod
    def load(path: str | Path) -> tuple['EpisodeLog', SimConfig]:
        """Read a log written by save; raise ConfigError if the file is not one."""
        with np.load(path, allow_pickle=False) as data:
            try:
                meta = json.loads(str(data['meta']))
            except KeyError:
                raise ConfigError(f'{path}: not an episode log (no metadata)') from None
            if meta.get('format') != LOG_FORMAT:
                raise ConfigError(f'{path}: unsupported episode log format {meta.get("format")!r}')
            drivers = Drivers(**{f.name: data[f'driver_{f.name}'] for f in fields(Drivers)})
            arrays = {f.name: data[f.name] for f in fields(EpisodeLog) if f.name not in ('seed', 'drivers')}
        return EpisodeLog(seed=int(meta['seed']), drivers=drivers, **arrays), SimConfig.from_dict(meta['config'])


def spawn(config: SimConfig, seed: int, episodes: Sequence[int]) -> tuple[TrafficState, Drivers]:
    """
    Spawn the given episode indices of a seed into one padded batch.

    :param config: the world configuration.
    :param seed: the dataset or experiment seed.
    :param episodes: episode indices; each spawns from SeedSequence([seed, index]).
    :return: the state at t = 0 and the drivers, arrays (len(episodes), max_vehicles).
    """
    n_slots = config.scenario.max_vehicles
    batch = len(episodes)
    columns: dict[str, NDArray] = {}
    for row, index in enumerate(episodes):
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index)]))
        spawned = spawn_episode(rng, config)
        n = len(spawned['position'])
        for name, values in spawned.items():
            if name not in columns:  # padding slots get harmless non-zero parameters
                fill = 1.0 if values.dtype.kind == 'f' else 0
                columns[name] = np.full((batch, n_slots), fill, dtype=values.dtype)
            columns[name][row, :n] = values
        columns.setdefault('exists', np.zeros((batch, n_slots), dtype=bool))[row, :n] = True
    position, speed = columns.pop('position'), columns.pop('speed')
    drivers = Drivers(**columns)
    return initial_state(position, speed, drivers, config), drivers


def simulate(config: SimConfig, seed: int, episodes: int | Iterable[int], steps: int | None = None,
             progress: bool = False) -> EpisodeLog:
    """
    Simulate a batch of episodes and log every step.

    :param config: the world configuration (validated here).
    :param seed: the seed; see the module docstring.
    :param episodes: a count n (indices 0..n−1) or explicit episode indices.
    :param steps: steps per episode; config.scenario.steps by default.
    :param progress: show a progress bar.
    :return: the log of every step.
    """
    config.validate()
    indices = list(range(episodes)) if isinstance(episodes, int) else [int(k) for k in episodes]
    if not indices:
        raise ConfigError('simulate: no episodes requested')
    if seed < 0 or min(indices) < 0 or max(seed, max(indices)) >= 2 ** 63:  # SeedSequence([seed, k]); the log's int64
        raise ConfigError(f'simulate: the seed and the episode indices must be 0 to 2^63 - 1, got seed {seed}, '
                          f'episodes {min(indices)} to {max(indices)}')
    n_steps = config.scenario.steps if steps is None else int(steps)
    if n_steps <= 0:
        raise ConfigError(f'simulate: steps must be positive, got {n_steps}')
    state, drivers = spawn(config, seed, indices)
    shape = (len(indices), n_steps, config.scenario.max_vehicles)
    log = kernel.EpisodeArrays(**{name: np.zeros(shape, dtype=dtype) for name, dtype in (
        ('position', np.float64), ('speed', np.float64), ('lateral', np.float64), ('lane', np.int8),
        ('merge_state', np.int8), ('accel', np.float64), ('leader', np.int64), ('merger', np.int64),
        ('attention', np.bool_), ('merge_decision', np.bool_), ('collision', np.bool_))})
    traffic, road = traffic_of(state, drivers), kernel.Road.of(config)
    chunk = max(1, EPISODE_CHUNK // max(1, shape[2] * n_steps))  # episodes per kernel call
    starts = range(0, len(indices), chunk)
    if progress:
        from tqdm import tqdm
        starts = tqdm(starts, desc='simulating', unit='chunk', leave=False)
    for first in starts:
        rows = slice(first, first + chunk)
        # mypy cannot type the generators of mixed-dtype fields below
        kernel.run_episodes(kernel.Traffic(*(a[rows] for a in traffic)), road,  # type: ignore[arg-type]
                            kernel.EpisodeArrays(*(a[rows] for a in log)))  # type: ignore[arg-type]
    return EpisodeLog(seed=int(seed), episode_index=np.asarray(indices, dtype=np.int64), drivers=drivers,
                      **log._asdict())
