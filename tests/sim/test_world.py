"""Whole-world properties: safety of the ground truth, determinism, batching."""

import numpy as np
import pytest

from nidm_ros.sim import RAMP_LANE, SimConfig, simulate


@pytest.fixture(scope='module')
def default_log():
    return simulate(SimConfig(), seed=2021, episodes=500)


def test_ground_truth_world_has_no_collisions_over_the_default_500_episodes(default_log):
    assert not default_log.collision.any()


def test_no_ramp_vehicle_passes_the_ramp_end(default_log):
    log, road = default_log, SimConfig().road
    in_ramp = (log.lane == RAMP_LANE) & log.drivers.exists[:, None, :]
    front = log.position + 0.5 * log.drivers.length[:, None, :]
    assert front[in_ramp].max() <= road.ramp_end


def test_every_episode_has_between_four_and_seven_vehicles_and_one_on_the_ramp(default_log):
    counts = default_log.drivers.exists.sum(axis=1)
    assert set(np.unique(counts)) == {4, 5, 6, 7}
    assert (default_log.drivers.starts_on_ramp.sum(axis=1) == 1).all()


def test_driver_parameters_lie_in_the_paper_ranges_and_follow_aggressiveness(default_log):
    d, cfg = default_log.drivers, SimConfig().drivers
    ex = d.exists
    for name in ('desired_speed', 'time_headway', 'min_gap', 'max_accel', 'max_decel', 'politeness',
                 'safe_braking', 'accel_threshold'):
        values, rng = getattr(d, name)[ex], getattr(cfg, name)
        assert rng.low <= values.min() and values.max() <= rng.high
        towards_aggressive = np.sign(rng.aggressive - rng.timid)
        assert towards_aggressive * np.corrcoef(d.aggressiveness[ex], values)[0, 1] > 0.8


def test_same_seed_same_episodes():
    a = simulate(SimConfig(), seed=11, episodes=20)
    b = simulate(SimConfig(), seed=11, episodes=20)
    c = simulate(SimConfig(), seed=12, episodes=20)
    np.testing.assert_array_equal(a.position, b.position)
    assert not np.array_equal(a.position, c.position)


def test_batched_equals_one_at_a_time():
    batch = simulate(SimConfig(), seed=5, episodes=12)
    for k in (0, 7, 11):
        alone = simulate(SimConfig(), seed=5, episodes=[k])
        one = batch.episode(k)
        n = alone.drivers.exists.sum()
        for name in ('position', 'speed', 'accel', 'lateral', 'leader', 'merger', 'attention'):
            np.testing.assert_array_equal(getattr(alone, name)[..., :n], getattr(one, name)[..., :n])


def test_several_ramp_vehicles_by_configuration():
    from nidm_ros.sim import with_overrides
    config = with_overrides(SimConfig(), {'scenario.ramp_vehicles': 2, 'scenario.vehicle_counts': [6, 7]})
    log = simulate(config, seed=1, episodes=100)
    assert (log.drivers.starts_on_ramp.sum(axis=1) == 2).all()
    assert log.merge_decision.sum() > 100
    assert not log.collision.any()  # a driver minds the ramp car cutting in ahead, not the one behind


def test_with_two_ramp_cars_the_one_moving_over_ahead_is_the_merger():
    # vehicle 0 leads far ahead, 1 is the main-road driver, 2 is merging 30 m ahead of it, 3 waits 5 m ahead
    from nidm_ros.sim import find_neighbours, MERGING
    from tests.sim.helpers import make_world
    state, drivers = make_world([400.0, 200.0, 230.0, 205.0], [20.0, 20.0, 8.0, 8.0],
                                on_ramp=[False, False, True, True])
    merge_state = state.merge_state.copy()
    merge_state[0, 2] = MERGING
    neighbours = find_neighbours(state.replace(merge_state=merge_state), drivers, SimConfig())
    assert neighbours.merger[0, 1] == 2
    assert find_neighbours(state, drivers, SimConfig()).merger[0, 1] == 3  # nobody moving over: the nearest ahead


def test_overlapping_footprints_are_collisions_and_side_by_side_lanes_are_not():
    from nidm_ros.sim import footprints_overlap
    position = np.array([[100.0, 104.0, 100.0, 300.0], [100.0, 106.0, 50.0, 0.0]])
    lateral = np.array([[5.625, 5.625, 1.875, 5.625], [5.625, 5.625, 5.625, 0.0]])
    exists = np.array([[True, True, True, True], [True, True, True, False]])
    hit = footprints_overlap(position, lateral, np.full((2, 4), 5.0), exists)
    # row 0: 0 and 1 overlap (4 m apart, 5 m long); 2 is beside 0 on the ramp; 3 is alone
    assert hit.tolist() == [[True, True, False, False], [False, False, False, False]]
    merging = footprints_overlap(np.array([[100.0, 102.0]]), np.array([[5.625, 3.9]]), np.full((1, 2), 5.0),
                                 np.ones((1, 2), bool))
    assert merging.all()  # a merging car half across the line overlaps the car beside it
