"""The scenario suite: each named world is what it says, and the protocol finds exactly m drivers in it."""

import numpy as np
import pytest

from nidm_ros.evaluation.closed_loop import predicted_mask, ProtocolConfig, select_episodes
from nidm_ros.evaluation.scenarios import scenario_config, SCENARIOS
from nidm_ros.sim import SimConfig, simulate
from nidm_ros.sim.config import ConfigError

PROTOCOL_STEPS = ProtocolConfig().history_steps + ProtocolConfig().horizon_steps + 1


@pytest.mark.parametrize('name', list(SCENARIOS))
@pytest.mark.parametrize('trajectories', [210, 37])
def test_episode_selection_gives_exactly_m_predicted_drivers(name, trajectories):
    config = scenario_config(name)
    protocol = ProtocolConfig(trajectories=trajectories)
    episodes = select_episodes(config, protocol)
    assert episodes == sorted(set(episodes)) and episodes[0] >= protocol.first_episode
    log = simulate(config, protocol.seed, episodes, steps=1)
    assert predicted_mask(log.drivers).sum() == trajectories


def test_an_impossible_driver_count_is_a_clear_error_at_once():
    # dense episodes have 8, 9 or 10 predicted drivers: no set of them sums to 5
    with pytest.raises(ConfigError, match='no sum of episodes of 8, 9, 10'):
        select_episodes(scenario_config('dense'), ProtocolConfig(trajectories=5))


def test_scenarios_shift_the_drivers_and_the_traffic_they_name():
    def spawned(name):
        log = simulate(scenario_config(name), 7, range(200), steps=1)
        return log.drivers
    psi = {name: spawned(name).aggressiveness[spawned(name).exists] for name in ('aggressive', 'timid')}
    assert psi['aggressive'].min() >= 0.8 and psi['timid'].max() <= 0.2
    dense, two = spawned('dense'), spawned('two_ramp_cars')
    assert set(dense.exists.sum(axis=1)) == {10, 11, 12}
    assert np.all((dense.exists & dense.starts_on_ramp).sum(axis=1) == 1)
    assert np.all((two.exists & two.starts_on_ramp).sum(axis=1) == 2)
    assert scenario_config('default') == SimConfig()


def test_further_overrides_go_on_top_of_the_scenario():
    config = scenario_config('dense', overrides=['scenario.vehicle_counts=[9]', 'road.ramp_end=320'])
    assert config.scenario.vehicle_counts == (9,) and config.road.ramp_end == 320.0
    assert scenario_config('timid', overrides={'drivers.precision': 30.0}).drivers.aggressiveness_high == 0.2


def test_unknown_scenarios_and_keys_are_one_line_errors_naming_the_known_ones():
    with pytest.raises(ConfigError, match='unknown scenario .*known: default, dense'):
        scenario_config('rush_hour')
    with pytest.raises(ConfigError, match='unknown configuration key'):
        scenario_config('dense', overrides=['scenario.vehicles=3'])


@pytest.mark.parametrize('name', SCENARIOS)
def test_the_ground_truth_of_every_scenario_is_collision_free_over_the_protocol(name):
    config = scenario_config(name)
    for seed in (7, 11, 23):
        episodes = select_episodes(config, ProtocolConfig(seed=seed))
        log = simulate(config, seed, episodes, steps=PROTOCOL_STEPS)
        assert not log.collision.any(), f'seed {seed}: episodes {np.array(episodes)[log.collision.any(axis=(1, 2))]}'
