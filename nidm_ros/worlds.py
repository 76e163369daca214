"""
The worlds that episodes come from: the built-in simulator and SUMO, behind one interface.

Both give the same `nidm_ros.sim.episodes.EpisodeLog` (`simulate`), so everything downstream
(features, dataset, training, analysis) is the same for either, and both step one episode
the same way (`open_world(...).episode(seed, index)`, an `EpisodeRunner` with `state`,
`drivers` and `step()` -> (state, record)), which is all the simulator node calls. SUMO is
imported only when asked for.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Iterable, Protocol

from nidm_ros.sim.config import ConfigError, SimConfig
from nidm_ros.sim.drivers import Drivers
from nidm_ros.sim.episodes import EpisodeLog
from nidm_ros.sim.world import StepRecord, TrafficState

WORLDS = ('builtin', 'sumo')
"""World names, as `--world` takes them: the project's own simulator (nidm_ros.sim) and SUMO (nidm_ros.sumo)."""


def check_world(world: str) -> str:
    """Return world if it is known, else raise ConfigError naming the known ones."""
    if world not in WORLDS:
        raise ConfigError(f'unknown world {world!r}; known: {", ".join(WORLDS)}')
    return world


class EpisodeRunner(Protocol):
    """One episode of a world, stepped by the caller (the built-in `BuiltinEpisode`, SUMO's `SumoEpisode`)."""

    config: SimConfig
    """The world's configuration (for SUMO, with the network's road)."""
    state: TrafficState
    """The traffic now, arrays (1, vehicles)."""
    drivers: Drivers
    """The episode's drivers, arrays (1, vehicles): the ground truth."""

    def step(self) -> tuple[TrafficState, StepRecord]:
        """Advance by road.dt: the traffic at t + dt, and what happened at t."""

    def close(self) -> None:
        """End the episode (frees the world's resources; SUMO's simulation stays loaded)."""


class BuiltinEpisode:
    """One episode of the built-in world: spawn(config, seed, [index]), then sim.world.step."""

    def __init__(self, config: SimConfig, seed: int, index: int) -> None:
        from nidm_ros.sim.episodes import spawn

        self.config = config
        self.state, self.drivers = spawn(config, seed, [index])

    def step(self) -> tuple[TrafficState, StepRecord]:
        from nidm_ros.sim.world import step

        self.state, record = step(self.state, self.drivers, self.config)
        return self.state, record

    def close(self) -> None:
        """Nothing to free."""


@dataclass(frozen=True)
class World:
    """A world opened once (its configuration and network checked), whose episodes follow each other."""

    name: str
    """One of WORLDS."""
    config: SimConfig
    """The configuration its episodes run with (for SUMO, with the network's road: RampNetwork.fit)."""
    sumo_scenario: Any = None
    """For SUMO, the network and its mapping (nidm_ros.sumo.SumoScenario)."""
    network: Any = field(default=None, repr=False)
    """For SUMO, the checked network (nidm_ros.sumo.RampNetwork)."""

    def episode(self, seed: int, index: int) -> EpisodeRunner:
        """Start episode index of seed (episode k spawns from SeedSequence([seed, k]) in either world)."""
        if self.name == 'sumo':
            from nidm_ros.sumo.world import SumoEpisode
            return SumoEpisode(self.config, seed, index, network=self.network)
        return BuiltinEpisode(self.config, seed, index)

    def describe(self) -> dict[str, Any]:
        """Return the world in plain data, for metadata: its name, what it adds to SimConfig, SUMO's network file."""
        described = {'world': self.name, **describe(self.name, self.sumo_scenario)}
        if self.network is not None:
            described['sumo_network'] = str(self.network.path)
        return described


def open_world(world: str, config: SimConfig, sumo_scenario: Any = None) -> World:
    """
    Open a world: check its name, configuration and (for SUMO) its network, before any episode.

    :param world: one of WORLDS.
    :param sumo_scenario: for SUMO, a nidm_ros.sumo.SumoScenario (default: the project's own
        network); for the built-in world it must be None or the default.
    :raises ConfigError: for an unknown world, a bad configuration, or a network that cannot run.
    """
    config.validate()
    if check_world(world) == 'sumo':
        from nidm_ros.sumo.config import SumoConfig, SumoScenario
        from nidm_ros.sumo.net import RampNetwork

        scenario = sumo_scenario if sumo_scenario is not None else SumoScenario()
        SumoConfig().validate(config)
        network = RampNetwork.load(scenario=scenario)
        return World(world, dataclasses.replace(config, road=network.fit(config.road)), scenario, network)
    if sumo_scenario is not None:
        from nidm_ros.sumo.config import SumoScenario
        if sumo_scenario != SumoScenario():
            raise ConfigError('a SUMO network or mapping (sumo_config, sumo_main_edges, ...) needs the SUMO world '
                              '(world sumo)')
    return World(world, config)


def open_episode(world: str, config: SimConfig, seed: int, index: int, sumo_scenario: Any = None) -> EpisodeRunner:
    """One episode of a world (open_world(world, config, sumo_scenario).episode(seed, index))."""
    return open_world(world, config, sumo_scenario).episode(seed, index)


def simulate(world: str, config: SimConfig, seed: int, episodes: int | Iterable[int], steps: int | None = None,
             progress: bool = False, sumo_scenario: Any = None) -> EpisodeLog:
    """
    Simulate episodes in a world and log every step.

    :param world: one of WORLDS.
    :param sumo_scenario: for SUMO, the network (nidm_ros.sumo.SumoScenario; the project's own by default).
    :return: the log (see nidm_ros.sim.episodes.simulate, whose arguments the others take).
    """
    if check_world(world) == 'sumo':
        from nidm_ros.sumo.config import SumoScenario
        from nidm_ros.sumo.episodes import simulate as simulate_sumo
        return simulate_sumo(config, seed, episodes, steps=steps, progress=progress,
                             scenario=sumo_scenario if sumo_scenario is not None else SumoScenario())
    from nidm_ros.sim.episodes import simulate as simulate_builtin
    return simulate_builtin(config, seed, episodes, steps=steps, progress=progress)


def describe(world: str, sumo_scenario: Any = None) -> dict[str, Any]:
    """Return what a world adds to SimConfig, for metadata: nothing for the built-in one."""
    if check_world(world) == 'sumo':
        from nidm_ros.sumo.config import SumoConfig
        from nidm_ros.sumo.net import sumo_version
        described = {'sumo_version': sumo_version(), 'sumo_config': SumoConfig().to_dict()}
        if sumo_scenario is not None and not sumo_scenario.own_network:
            described['sumo_scenario'] = sumo_scenario.to_dict()
        return described
    return {}
