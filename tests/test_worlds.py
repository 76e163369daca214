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
