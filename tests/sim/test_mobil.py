"""MOBIL merge decisions of on-ramp vehicles."""

import numpy as np

from nidm_ros.sim import MERGING, mobil_decision, SimConfig, step
from tests.sim.helpers import make_world


def test_mobil_refuses_when_new_follower_would_brake_harder_than_safe_braking():
    # big incentive for the merger, but the new follower would need −5 m/s² < b_safe = −4
    go = mobil_decision(merger_accel=-2.0, merger_accel_after=1.0, new_follower_accel=0.0,
                        new_follower_accel_after=-5.0, old_follower_accel=0.0, old_follower_accel_after=0.0,
                        politeness=0.0, safe_braking=-4.0, accel_threshold=0.1)
    assert not go


def test_mobil_merges_when_safe_and_worth_it():
    go = mobil_decision(merger_accel=-2.0, merger_accel_after=1.0, new_follower_accel=0.0,
                        new_follower_accel_after=-1.0, old_follower_accel=0.0, old_follower_accel_after=0.0,
                        politeness=0.5, safe_braking=-4.0, accel_threshold=0.1)
    assert go  # 3 + 0.5 * (−1) = 2.5 > 0.1


def test_politeness_weighs_the_followers_loss():
    kwargs = {'merger_accel': 0.0, 'merger_accel_after': 0.5, 'new_follower_accel': 0.0,
              'new_follower_accel_after': -1.0, 'old_follower_accel': 0.0, 'old_follower_accel_after': 0.0,
              'safe_braking': -4.0, 'accel_threshold': 0.1}
    assert mobil_decision(politeness=0.0, **kwargs)
    assert not mobil_decision(politeness=1.0, **kwargs)


def _first_decision(main_x, main_v):
    # vehicle 0: main road; vehicle 1: on the ramp inside the merge section
    state, drivers = make_world([main_x, 250.0], [main_v, 12.0], on_ramp=[False, True],
                                politeness=0.0, accel_threshold=0.0)
    _, record = step(state, drivers, SimConfig())
    return bool(record.merge_decision[0, 1])


def test_merger_refuses_a_gap_right_in_front_of_a_fast_main_road_car():
    assert not _first_decision(main_x=243.0, main_v=20.0)


def test_merger_takes_a_free_gap():
    assert _first_decision(main_x=120.0, main_v=15.0)


def test_merge_is_a_lateral_movement_that_flips_lane_halfway():
    state, drivers = make_world([250.0], [12.0], on_ramp=[True], accel_threshold=0.0)
    config = SimConfig()
    lateral, lanes = [], []
    for _ in range(80):
        state, _ = step(state, drivers, config)
        lateral.append(state.lateral[0, 0])
        lanes.append(state.lane[0, 0])
    lateral = np.array(lateral)
    assert np.all(np.diff(lateral) >= 0) and np.max(np.diff(lateral)) <= 0.75 * 0.1 + 1e-12
    steps_to_full = int(np.argmax(lateral >= config.road.main_center))
    assert steps_to_full == 49  # 3.75 m at 0.75 m/s = 5 s, decided in the first step
    flip = int(np.argmax(np.array(lanes) == 0))
    assert lateral[flip] >= config.road.lane_boundary > lateral[flip - 1]


def test_ramp_vehicle_waits_at_the_ramp_end_when_the_main_road_is_full():
    # a dense slow platoon beside the ramp: no safe gap, so the ramp car stops before x = 300
    config = SimConfig()
    n_main = 16
    positions = [380.0 - 12.0 * k for k in range(n_main)] + [240.0]
    speeds = [3.0] * n_main + [10.0]
    state, drivers = make_world(positions, speeds, on_ramp=[False] * n_main + [True],
                                desired_speed=[3.0] * n_main + [20.0], min_gap=[5.0] * n_main + [2.0],
                                safe_braking=-3.0)
    front = []
    for _ in range(300):
        state, record = step(state, drivers, config)
        if state.merge_state[0, -1] == 0:
            front.append(state.position[0, -1] + 2.5)
    assert len(front) > 50
    assert max(front) <= config.road.ramp_end


def test_merging_state_is_committed():
    state, drivers = make_world([250.0], [12.0], on_ramp=[True], accel_threshold=0.0)
    states = []
    for _ in range(60):
        state, _ = step(state, drivers, SimConfig())
        states.append(int(state.merge_state[0, 0]))
    first = states.index(MERGING)
    assert all(s >= MERGING for s in states[first:])
