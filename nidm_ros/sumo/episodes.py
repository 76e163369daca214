"""
Whole SUMO episodes, logged as the built-in world logs them (`nidm_ros.sim.episodes.EpisodeLog`).

`simulate` has the built-in `simulate`'s signature and result, so features, the dataset,
training and `nidm analyze` take SUMO episodes unchanged. Episodes run in parallel processes,
one libsumo simulation each (libsumo holds one per process); episode k of seed s is the same
whichever process runs it and whatever else runs, because its spawn and SUMO's seed derive from
(s, k) only.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
import dataclasses
from multiprocessing import get_context
import os
from pathlib import Path
from typing import Iterable

import numpy as np
from numpy.typing import NDArray

from nidm_ros.sim.config import ConfigError, SimConfig
from nidm_ros.sim.drivers import Drivers
from nidm_ros.sim.episodes import EpisodeLog
from nidm_ros.sim.world import footprints_overlap, NO_VEHICLE, TrafficState
from nidm_ros.sumo.config import SumoConfig, SumoError, SumoScenario
from nidm_ros.sumo.net import RampNetwork
from nidm_ros.sumo.world import interaction_labels, merge_decisions, SumoEpisode

LOGGED_STATE = (('position', np.float64), ('speed', np.float64), ('lateral', np.float64), ('lane', np.int8),
                ('merge_state', np.int8))
"""State fields logged before each step, with the built-in log's dtypes."""
LOGGED_RECORD = (('accel', np.float64), ('leader', np.int64), ('merger', np.int64), ('attention', np.bool_),
                 ('merge_decision', np.bool_), ('collision', np.bool_))
"""Step-record fields logged at each step, with the built-in log's dtypes."""
MIN_EPISODES_PER_PROCESS = 8
"""Fewer episodes than this per worker run in this process: starting a worker costs about a second."""


def available_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def run_episode(config: SimConfig, seed: int, index: int, steps: int, sumo: SumoConfig = SumoConfig(),
                network: RampNetwork | None = None) -> tuple[dict[str, NDArray], Drivers]:
    """
    Run one episode in this process and log every step.

    :return: arrays (1, steps, vehicles) named as EpisodeLog's fields, and the drivers (1, vehicles).
    """
    with SumoEpisode(config, seed, index, sumo, network) as episode:
        return log_steps(episode, steps), episode.drivers


def log_steps(episode: SumoEpisode, steps: int) -> dict[str, NDArray]:
    """
    Let SUMO drive an open episode for `steps` steps from where it is, and log them.

    The labels (leader, merger, attention) and footprint collisions are computed once over all
    steps with the functions `SumoEpisode.step` applies per step, so the log equals a loop of
    `step` (a test holds them equal) at a fraction of the cost.

    :return: arrays (1, steps, vehicles) named as EpisodeLog's fields.
    """
    config, drivers = episode.config, episode.drivers
    states, blocked, crashed = [episode.state], [episode.blocked_left], []
    for _ in range(steps):
        state, crash = episode.advance()
        states.append(state)
        blocked.append(episode.blocked_left)
        crashed.append(crash)
    trace = {name: np.concatenate([getattr(s, name) for s in states]) for name, _ in LOGGED_STATE}  # (steps + 1, V)
    now = TrafficState(**{name: trace[name][:-1] for name, _ in LOGGED_STATE},  # type: ignore[arg-type]
                       attended=np.full((steps, drivers.exists.shape[1]), NO_VEHICLE, np.int64))
    leader, merger, attention, _ = interaction_labels(now, np.concatenate(blocked[:-1]), drivers, config)
    exists = np.broadcast_to(drivers.exists, now.position.shape)
    log = {name: trace[name][:-1] for name, _ in LOGGED_STATE}
    log.update(accel=np.where(exists, np.diff(trace['speed'], axis=0) / config.road.dt, 0.0), leader=leader,
               merger=merger, attention=attention,
               merge_decision=merge_decisions(trace['merge_state'][:-1], trace['merge_state'][1:]),
               collision=footprints_overlap(trace['position'][1:], trace['lateral'][1:], drivers.length, exists)
               | np.concatenate(crashed))
    return {name: log[name].astype(dtype)[None] for name, dtype in LOGGED_STATE + LOGGED_RECORD}


def join_logs(seed: int, indices: list[int], results: list[tuple[dict[str, NDArray], Drivers]]) -> EpisodeLog:
    """One EpisodeLog of episodes logged one by one (`run_episode`'s results, in the order of indices)."""
    arrays = {name: np.concatenate([r[0][name] for r in results]) for name, _ in LOGGED_STATE + LOGGED_RECORD}
    drivers = Drivers(**{name: np.concatenate([getattr(r[1], name) for r in results])
                         for name in Drivers.__dataclass_fields__})
    return EpisodeLog(seed=int(seed), episode_index=np.asarray(indices, dtype=np.int64), drivers=drivers, **arrays)


def _run_chunk(config: SimConfig, sumo: SumoConfig, network: tuple[str, SumoScenario], seed: int,
               indices: list[int], steps: int) -> list[tuple[dict[str, NDArray], Drivers]]:
    loaded = RampNetwork.load(Path(network[0]), network[1])
    return [run_episode(config, seed, k, steps, sumo, loaded) for k in indices]


def simulate(config: SimConfig, seed: int, episodes: int | Iterable[int], steps: int | None = None,
             progress: bool = False, sumo: SumoConfig = SumoConfig(), workers: int | None = None,
             scenario: SumoScenario = SumoScenario()) -> EpisodeLog:
    """
    Simulate SUMO episodes and log every step, like `nidm_ros.sim.episodes.simulate`.

    :param config: road, drivers and scenario (validated here; the road becomes the network's, RampNetwork.fit).
    :param seed: the seed; episode k spawns from SeedSequence([seed, k]) as in the built-in world.
    :param episodes: a count n (indices 0..n−1) or explicit episode indices.
    :param steps: steps per episode; config.scenario.steps by default.
    :param progress: show a progress bar.
    :param sumo: SUMO's models and their parameters.
    :param workers: processes to use (default: one per available core).
    :param scenario: the network and its mapping (the project's own by default).
    :return: the log, with the built-in log's arrays and dtypes.
    """
    config.validate()
    sumo.validate(config)
    indices = list(range(episodes)) if isinstance(episodes, int) else [int(k) for k in episodes]
    if not indices:
        raise ConfigError('simulate: no episodes requested')
    n_steps = config.scenario.steps if steps is None else int(steps)
    if n_steps <= 0:
        raise ConfigError(f'simulate: steps must be positive, got {n_steps}')
    network = RampNetwork.load(scenario=scenario)  # builds the cached network once, before any worker needs it
    config = dataclasses.replace(config, road=network.fit(config.road))
    workers = max(1, min(available_cores() if workers is None else int(workers),
                         len(indices) // MIN_EPISODES_PER_PROCESS))
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(indices), desc='simulating in SUMO', unit='episode', leave=False)
    results: list[tuple[dict[str, NDArray], Drivers]] = []
    try:
        if workers == 1:
            for k in indices:
                results.append(run_episode(config, seed, k, n_steps, sumo, network))
                if bar is not None:
                    bar.update(1)
        else:
            # small chunks keep both the progress bar and the load balanced
            size = max(1, min(25, len(indices) // (4 * workers)))
            chunks = [indices[i:i + size] for i in range(0, len(indices), size)]
            with ProcessPoolExecutor(workers, mp_context=get_context('spawn')) as pool:
                try:
                    where = (str(network.path), scenario)
                    for done in pool.map(_run_chunk, *zip(*[(config, sumo, where, seed, c, n_steps) for c in chunks])):
                        results.extend(done)
                        if bar is not None:
                            bar.update(len(done))
                except BrokenProcessPool:
                    raise SumoError('a SUMO worker process died; run with workers=1 to see why') from None
    finally:
        if bar is not None:
            bar.close()
    return join_logs(seed, indices, results)
