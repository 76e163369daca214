"""Both worlds behind one simulate; the dataset builds from either and records which."""

import numpy as np
import pytest

from nidm_ros.data.dataset import build_dataset, Dataset, DatasetConfig
from nidm_ros.data.features import CH
from nidm_ros.sim import SimConfig
from nidm_ros.sim.config import ConfigError
from nidm_ros.worlds import describe, simulate, WORLDS


@pytest.mark.parametrize('world', WORLDS)
def test_each_world_spawns_the_same_drivers(world):
    log = simulate(world, SimConfig(), 4, [0, 1], steps=5)
    reference = simulate('builtin', SimConfig(), 4, [0, 1], steps=5)
    np.testing.assert_array_equal(log.drivers.aggressiveness, reference.drivers.aggressiveness)
    assert log.position.shape == (2, 5, SimConfig().scenario.max_vehicles)


def test_unknown_world_is_a_config_error():
    with pytest.raises(ConfigError, match="unknown world 'mars'"):
        simulate('mars', SimConfig(), 0, 1)
    with pytest.raises(ConfigError, match='unknown world'):
        DatasetConfig(world='mars').validate()


def test_dataset_builds_from_sumo_episodes_and_records_its_world(tmp_path):
    dataset = build_dataset(DatasetConfig(episodes=12, seed=3, world='sumo'))
    assert len(dataset.windows) > 100 and dataset.split.any() and not dataset.split.all()
    assert dataset.tracks[..., CH['attention']].any()  # SUMO's attention label reaches the tracks
    assert np.isfinite(dataset.features()).all()
    loaded = Dataset.load(dataset.save(tmp_path / 'sumo.npz'))
    assert loaded.config.world == 'sumo'
    assert loaded.meta['sumo_config'] == describe('sumo')['sumo_config']
    assert loaded.meta['sumo_version'] == describe('sumo')['sumo_version']


@pytest.mark.parametrize('world', WORLDS)
def test_an_opened_episode_steps_as_the_worlds_log(world):
    from nidm_ros.worlds import open_episode

    log = simulate(world, SimConfig(), 6, [3], steps=25)
    episode = open_episode(world, SimConfig(), 6, 3)
    try:
        np.testing.assert_array_equal(episode.drivers.desired_speed, log.drivers.desired_speed)
        for t in range(25):
            np.testing.assert_allclose(episode.state.position[0], log.position[0, t], atol=1e-9)
            state, record = episode.step()
            np.testing.assert_allclose(record.accel[0], log.accel[0, t], atol=1e-9)
            np.testing.assert_array_equal(record.leader[0], log.leader[0, t])
    finally:
        episode.close()


def test_an_unknown_world_cannot_be_opened():
    from nidm_ros.worlds import open_world

    with pytest.raises(ConfigError, match="unknown world 'mars'; known: builtin, sumo"):
        open_world('mars', SimConfig())
