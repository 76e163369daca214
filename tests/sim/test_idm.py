"""The IDM and desired gap against closed forms and their limits."""

import numpy as np
import pytest

from nidm_ros.sim import desired_gap, equilibrium_gap, idm_acceleration, SimConfig, simulate, step
from tests.sim.helpers import make_world

PARAMS = {'desired_speed': 20.0, 'time_headway': 1.5, 'min_gap': 2.0, 'max_accel': 2.0, 'max_decel': 3.0}


def test_desired_gap_matches_hand_computed_value():
    # d_min + T v + v dv / (2 sqrt(a b)) = 2 + 1.5*10 + 10*2/(2*sqrt(6))
    assert desired_gap(10.0, 2.0, 1.5, 2.0, 2.0, 3.0) == pytest.approx(2 + 15 + 20 / (2 * np.sqrt(6)))


def test_desired_gap_never_below_min_gap_when_leader_pulls_away():
    # a fast-opening gap makes T v + v dv / 2 sqrt(ab) negative; the ReLU keeps d_des = d_min
    assert desired_gap(10.0, -30.0, 1.5, 2.0, 2.0, 3.0) == pytest.approx(2.0)


@pytest.mark.parametrize('speed, gap, approach, expected', [
    # a (1 - (v/v0)^4 - (s*/s)^2), s* = 2 + 1.5 v + v dv / (2 sqrt 6)
    (10.0, 50.0, 0.0, 2.0 * (1 - 0.5 ** 4 - (17.0 / 50.0) ** 2)),
    (0.0, 10.0, 0.0, 2.0 * (1 - 0.0 - (2.0 / 10.0) ** 2)),
    (20.0, np.inf, 0.0, 0.0),
    (15.0, 30.0, 5.0, 2.0 * (1 - 0.75 ** 4 - ((2 + 22.5 + 75 / (2 * np.sqrt(6))) / 30.0) ** 2)),
])
def test_idm_matches_closed_form(speed, gap, approach, expected):
    assert idm_acceleration(speed, gap, approach, **PARAMS) == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_idm_is_finite_for_touching_bumpers():
    a = idm_acceleration(10.0, 0.0, 5.0, **PARAMS)
    assert np.isfinite(a) and a < -1000.0


def test_free_road_converges_to_desired_speed():
    state, drivers = make_world([0.0], [5.0], desired_speed=18.0)
    for _ in range(600):
        state, _ = step(state, drivers, SimConfig())
    assert state.speed[0, 0] == pytest.approx(18.0, abs=0.05)


def test_platoon_settles_at_the_equilibrium_gap():
    # a leader at constant 12 m/s (v_des = 12 makes it cruise); the follower settles at s_e(12)
    lead_speed = 12.0
    state, drivers = make_world([200.0, 150.0], [lead_speed, lead_speed],
                                desired_speed=[lead_speed, 20.0])
    for _ in range(1500):
        state, _ = step(state, drivers, SimConfig())
    gap = state.position[0, 0] - state.position[0, 1] - 5.0
    expected = equilibrium_gap(lead_speed, 20.0, 1.5, 2.0)
    assert state.speed[0, 1] == pytest.approx(lead_speed, abs=0.01)
    assert gap == pytest.approx(expected, rel=1e-3)


def test_follower_never_closer_than_min_gap_behind_a_braking_leader():
    # the leader brakes to a stop from 15 m/s; the follower stops behind it without touching
    state, drivers = make_world([100.0, 60.0], [15.0, 15.0], desired_speed=[0.5, 20.0])
    gaps = []
    for _ in range(400):
        state, _ = step(state, drivers, SimConfig())
        gaps.append(state.position[0, 0] - state.position[0, 1] - 5.0)
    assert state.speed[0].max() < 0.6
    assert min(gaps) > 2.0 * 0.9


def test_speeds_never_negative():
    log = simulate(SimConfig(), seed=3, episodes=50)
    assert log.speed[np.broadcast_to(log.drivers.exists[:, None], log.speed.shape)].min() >= 0.0


def test_integration_follows_the_paper_kinematics():
    log = simulate(SimConfig(), seed=4, episodes=5)
    dt = 0.1
    x, v, a = log.position, log.speed, log.accel
    np.testing.assert_allclose(x[:, 1:], x[:, :-1] + v[:, :-1] * dt + 0.5 * a[:, :-1] * dt ** 2, atol=1e-9)
    np.testing.assert_allclose(v[:, 1:], v[:, :-1] + a[:, :-1] * dt, atol=1e-9)
