"""A user's SUMO scenario: a .sumocfg and the mapping of its edges, checked, run, refused with one line."""

from pathlib import Path
import re
import shutil

import numpy as np
import pytest

from nidm_ros.sim import SimConfig
from nidm_ros.sim.config import ConfigError, RAMP_LANE, RoadConfig
from nidm_ros.sim.world import MERGED
from nidm_ros.sumo import RampNetwork, SumoError, SumoScenario
from nidm_ros.sumo.net import NETWORK_DIR, write_network
from nidm_ros.worlds import open_world, simulate

LONG_RAMP = NETWORK_DIR / 'long_ramp'
SCENARIO = SumoScenario(config=str(LONG_RAMP / 'long_ramp.sumocfg'),
                        main_edges=('highway', 'weave', 'highway_after', 'beyond'),
                        ramp_edges=('onramp', 'weave', 'highway_after', 'beyond'),
                        acceleration_lane='weave_0', main_end_edge='highway_after')


def test_the_mapping_file_is_the_scenario_the_tests_run():
    import yaml

    parameters = yaml.safe_load((LONG_RAMP / 'long_ramp.yaml').read_text())['/**']['ros__parameters']
    assert parameters['world'] == 'sumo'
    names = ('main_edges', 'ramp_edges', 'acceleration_lane', 'main_end_edge')
    mapped = {name: parameters[f'sumo_{name}'] for name in names}
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in mapped.items()}
    assert SumoScenario(config=SCENARIO.config, **fields) == SCENARIO


def test_the_kept_network_is_netconverts_output_of_its_plain_xml(tmp_path):
    plain = tmp_path / 'plain'
    shutil.copytree(LONG_RAMP, plain)
    regenerated = write_network(plain, plain / 'again.net.xml').read_text()
    assert regenerated == (LONG_RAMP / 'long_ramp.net.xml').read_text()
    assert '<!--' not in regenerated  # no date, no paths of the machine that built it


def test_the_network_is_the_road_with_a_150_m_acceleration_lane():
    network = RampNetwork.load(scenario=SCENARIO)
    assert (network.ramp_start, network.ramp_end, network.main_length) == (200.0, 350.0, 500.0)
    assert network.ramp_lanes == {'onramp_0', 'weave_0'}
    road = network.fit(RoadConfig())  # the unset geometry is the network's
    assert (road.ramp_end, road.ramp_start, road.dt) == (350.0, 200.0, 0.1)
    assert network.fit(RoadConfig(ramp_end=350.0, dt=0.05)).dt == 0.05
    with pytest.raises(ConfigError, match=r'road.ramp_end = 320 m, but the SUMO network .* has 350 m'):
        network.fit(RoadConfig(ramp_end=320.0))
    assert network.placement(320.0, on_ramp=True) == (SCENARIO.ramp_edges[1:], pytest.approx(120.0), 0)


def test_ramp_cars_use_the_longer_lane_and_never_pass_its_end():
    log = simulate('sumo', SimConfig(), 2021, 40, sumo_scenario=SCENARIO)
    ramp = (log.drivers.starts_on_ramp & log.drivers.exists)[:, None, :]
    on_ramp = (log.lane == RAMP_LANE) & ramp
    front = log.position + 0.5 * log.drivers.length[:, None, :]
    assert front[on_ramp].max() <= 350.0 + 1e-6  # the acceleration lane ends hard at 350 m
    assert (log.position[on_ramp] > 300.0).any()  # beyond the project's own ramp end: the network is this one
    merged = log.merge_state[:, -1][ramp[:, 0]] == MERGED
    assert merged.mean() > 0.9
    assert not log.collision.any()


def test_the_world_opens_on_the_scenario_and_steps_like_the_log():
    world = open_world('sumo', SimConfig(), SCENARIO)
    assert world.config.road.ramp_end == 350.0 and world.describe()['sumo_scenario']['config'] == SCENARIO.config
    log = simulate('sumo', SimConfig(), 3, [2], steps=30, sumo_scenario=SCENARIO)
    episode = world.episode(3, 2)
    try:
        positions = [episode.state.position]
        for _ in range(29):
            positions.append(episode.step()[0].position)
    finally:
        episode.close()
    np.testing.assert_allclose(np.concatenate(positions), log.position[0], atol=1e-9)


def _write(path: Path, text: str) -> str:
    path.write_text(text)
    return str(path)


def _config(folder: Path, net: str) -> str:
    return _write(folder / 'x.sumocfg', f'<configuration><input><net-file value="{net}"/></input></configuration>')


@pytest.mark.parametrize(('make', 'words'), [
    (lambda d: SumoScenario(config=str(d / 'missing.sumocfg')), 'no such file'),
    (lambda d: SumoScenario(config=_write(d / 'bad.sumocfg', '<configuration><input>')), 'no readable SUMO'),
    (lambda d: SumoScenario(config=_write(d / 'empty.sumocfg', '<configuration/>')), 'must name one network'),
    (lambda d: SumoScenario(config=_config(d, 'nowhere.net.xml')), 'net-file of'),
    (lambda d: SumoScenario(config=_config(d, _write(d / 'junk.net.xml', 'no xml'))), 'SUMO cannot read'),
    (lambda d: SumoScenario(config=SCENARIO.config), "has no edge 'main_in'"),  # the default mapping
    (lambda d: SumoScenario(**{**SCENARIO.to_dict(), 'ramp_edges': ('onramp', 'highway_after', 'beyond'),
                               'acceleration_lane': 'onramp_0'}), "'onramp' does not lead to 'highway_after'"),
    (lambda d: SumoScenario(acceleration_lane='merge_1'), 'must end hard'),
    (lambda d: SumoScenario(acceleration_lane='ramp_in_0'), 'no lane beside the main road'),
])
def test_bad_files_and_mappings_are_refused_with_one_line(tmp_path, make, words):
    with pytest.raises(SumoError, match=re.escape(words)) as caught:
        RampNetwork.load(scenario=make(tmp_path))
    assert '\n' not in str(caught.value)


@pytest.mark.parametrize(('changes', 'words'), [
    ({'config': 'scenario.xml'}, 'is not a .sumocfg file'),
    ({'main_edges': ()}, 'sumo_main_edges: must be distinct'),
    ({'acceleration_lane': 'merge'}, 'sumo_acceleration_lane: must be a lane id'),
    ({'acceleration_lane': 'main_in_0'}, 'is not one of ramp_edges'),
    ({'main_end_edge': 'ramp_in'}, 'sumo_main_end_edge'),
])
def test_a_mapping_that_describes_no_ramp_merge_is_refused_on_construction(changes, words):
    with pytest.raises(ConfigError, match=re.escape(words)):
        SumoScenario(**changes)


def test_a_sumo_network_needs_the_sumo_world():
    with pytest.raises(ConfigError, match='needs the SUMO world'):
        open_world('builtin', SimConfig(), SCENARIO)
    assert open_world('builtin', SimConfig(), SumoScenario()).config == SimConfig()
