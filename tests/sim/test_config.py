"""Bad configurations fail with a clear error, in the library and on the command line."""

import pytest

from nidm_ros.cli import main
from nidm_ros.sim import ConfigError, SimConfig, simulate, with_overrides


@pytest.mark.parametrize('key, value, words', [
    ('scenario.vehicle_length', -4.0, 'vehicle_length'),
    ('scenario.vehicle_counts', [0], 'positive integer'),
    ('scenario.vehicle_counts', [], 'at least one'),
    ('scenario.vehicle_counts', [1], 'exceed ramp_vehicles'),
    ('road.lane_width', 0.0, 'lane_width'),
    ('road.ramp_end', 100.0, 'ramp_start < ramp_end'),
    ('drivers.precision', -1.0, 'precision'),
    ('scenario.steps', 2.5, 'integer'),
    ('scenario.ramp_spawn_high', 'far', 'number'),
])
def test_bad_values_raise_config_error(key, value, words):
    with pytest.raises(ConfigError, match=words):
        with_overrides(SimConfig(), {key: value})


def test_unknown_keys_are_named_with_the_known_ones():
    with pytest.raises(ConfigError, match="unknown configuration key 'scenario.lenght'.*vehicle_length"):
        with_overrides(SimConfig(), {'scenario.lenght': 5.0})
    with pytest.raises(ConfigError, match="'road.speed'"):
        SimConfig.from_dict({'road': {'speed': 3}})


def test_zero_episodes_is_an_error():
    with pytest.raises(ConfigError):
        simulate(SimConfig(), seed=0, episodes=0)


def test_a_seed_or_episode_index_outside_0_to_2_63_is_an_error():
    for seed, episodes in ((-1, 1), (0, [-2]), (0, [2 ** 63]), (2 ** 64, 1)):
        with pytest.raises(ConfigError, match='must be 0 to 2'):
            simulate(SimConfig(), seed=seed, episodes=episodes)


@pytest.mark.parametrize('argv', [
    ['simulate', '--set', 'scenario.vehicle_length=-1'],
    ['simulate', '--set', 'scenario.vehicle_counts=[0]'],
    ['simulate', '--set', 'nope=1'],
    ['simulate', '--episodes', '0'],
    ['simulate', '--config', '/nonexistent.json'],
    ['plot-episode', '--seed', '-1', '--out', '/nonexistent/episode.png'],
    ['plot-episode', '--out', '/'],  # a folder: matplotlib would write /.png and say it wrote /
    ['plot-episode', '--out', '/nonexistent/episode.txt'],  # no format matplotlib writes
    ['dataset', '--seed', '-1', '--out', '/nonexistent/dataset.npz'],
    ['dataset', '--split-seed', '-1', '--out', '/nonexistent/dataset.npz'],
])
def test_cli_reports_bad_configuration_with_exit_code_2(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f'nidm {argv[0]}: error:') and 'Traceback' not in err
