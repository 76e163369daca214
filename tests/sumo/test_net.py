"""The SUMO network is the built-in world's road, generated deterministically by netconvert."""

import re

import pytest
import sumolib

from nidm_ros.sim.config import ConfigError, RoadConfig
from nidm_ros.sumo.net import (
    ACCELERATION_LANE,
    build_network,
    MAIN_ROUTE,
    network_file,
    RAMP_ROUTE,
    RAMP_VCLASS,
    RampNetwork,
)


@pytest.fixture(scope='module')
def net():
    return sumolib.net.readNet(str(network_file()))


def _lane(net, lane_id):
    edge, index = lane_id.rsplit('_', 1)
    return net.getEdge(edge).getLane(int(index))


def test_lanes_have_the_roads_lengths_and_centre_lines(net):
    road = RoadConfig()
    expected = {'main_in_0': (0.0, road.ramp_start, road.main_center),
                'ramp_in_0': (0.0, road.ramp_start, road.ramp_center),
                'merge_0': (road.ramp_start, road.ramp_end, road.ramp_center),
                'merge_1': (road.ramp_start, road.ramp_end, road.main_center),
                'main_out_0': (road.ramp_end, road.main_length, road.main_center)}
    for lane_id, (start, end, y) in expected.items():
        lane = _lane(net, lane_id)
        (x0, y0), (x1, y1) = lane.getShape()[0], lane.getShape()[-1]
        assert (x0, x1) == pytest.approx((start, end), abs=1e-9), lane_id
        assert (y0, y1) == pytest.approx((y, y), abs=1e-9), lane_id
        assert lane.getLength() == pytest.approx(end - start, abs=1e-9), lane_id
        assert lane.getWidth() == pytest.approx(road.lane_width)


def test_acceleration_lane_ends_hard_at_the_ramp_end_and_only_ramp_cars_may_use_it(net):
    lane = _lane(net, ACCELERATION_LANE)
    assert lane.getShape()[-1][0] == pytest.approx(RoadConfig().ramp_end)
    assert lane.getOutgoing() == []  # no lane continues it: a ramp car must change lanes before x = 300 m
    assert lane.allows(RAMP_VCLASS) and not lane.allows('passenger')
    assert [c.getTo().getID() for c in _lane(net, 'merge_1').getOutgoing()] == ['main_out']


def test_routes_are_connected_and_the_tail_is_long(net):
    for route in (MAIN_ROUTE, RAMP_ROUTE):
        for a, b in zip(route, route[1:]):
            assert net.getEdge(b) in net.getEdge(a).getOutgoing(), (a, b)
    assert net.getEdge('tail').getLength() >= 5000.0  # far beyond 20 s at the highest desired speed


def test_network_checks_the_road_it_is_run_with():
    network = RampNetwork.load()
    network.check(RoadConfig())
    with pytest.raises(ConfigError, match='road.ramp_end'):
        network.check(RoadConfig(ramp_end=320.0))


def test_regenerated_network_is_identical_to_the_cached_one(tmp_path):
    def body(path):  # netconvert's header comment holds the date and the file paths
        return re.sub(r'<!--.*?-->', '', path.read_text(), count=1, flags=re.S)
    first = build_network(tmp_path / 'a' / 'ramp.net.xml')
    second = build_network(tmp_path / 'b' / 'ramp.net.xml')
    assert body(first) == body(second) == body(network_file())
    assert network_file(tmp_path / 'cache') == network_file(tmp_path / 'cache')  # built once, then reused


def test_vehicles_are_placed_on_the_edge_under_their_front_bumper():
    network = RampNetwork.load()
    assert network.placement(252.5, on_ramp=False) == (MAIN_ROUTE[1:], pytest.approx(52.5), 1)
    assert network.placement(180.0, on_ramp=True) == (RAMP_ROUTE, pytest.approx(180.0), 0)
    with pytest.raises(ConfigError, match='before the SUMO network'):
        network.placement(-1.0, on_ramp=False)
    with pytest.raises(ConfigError, match='past the end of the acceleration lane'):
        network.placement(305.0, on_ramp=True)
