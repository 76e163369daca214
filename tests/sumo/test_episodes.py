"""SUMO episodes: the built-in log's arrays, deterministic by seed, physically consistent."""

from dataclasses import fields

import numpy as np
import pytest

from nidm_ros.sim import MAIN_LANE, MERGED, MERGING, NO_VEHICLE, RAMP_LANE, SimConfig
from nidm_ros.sim.episodes import EpisodeLog
from nidm_ros.sim.episodes import simulate as simulate_builtin
from nidm_ros.sumo import simulate, SumoEpisode
from nidm_ros.sumo.episodes import LOGGED_RECORD, LOGGED_STATE

CONFIG = SimConfig()
SEED = 11
EPISODES = 16


@pytest.fixture(scope='module')
def log():
    return simulate(CONFIG, SEED, EPISODES, workers=1)


def _equal(a: EpisodeLog, b: EpisodeLog, rows_a=slice(None), rows_b=slice(None)):
    for name, _ in LOGGED_STATE + LOGGED_RECORD:
        np.testing.assert_array_equal(getattr(a, name)[rows_a], getattr(b, name)[rows_b], err_msg=name)


def test_log_has_the_builtin_logs_arrays_dtypes_and_drivers(log):
    builtin = simulate_builtin(CONFIG, SEED, EPISODES)
    for f in fields(EpisodeLog):
        if f.name in ('seed', 'drivers'):
            continue
        mine, theirs = getattr(log, f.name), getattr(builtin, f.name)
        assert mine.dtype == theirs.dtype and mine.shape == theirs.shape, f.name
    for name, values in builtin.drivers.as_arrays().items():  # the same draws: ψ is the same
        np.testing.assert_array_equal(getattr(log.drivers, name), values, err_msg=name)
    np.testing.assert_allclose(log.position[:, 0], builtin.position[:, 0], atol=1e-9)  # the same spawn
    np.testing.assert_allclose(log.speed[:, 0], builtin.speed[:, 0], atol=1e-9)


def test_episodes_are_deterministic_by_seed_in_any_batch_and_process(log):
    _equal(log, simulate(CONFIG, SEED, [9, 2], workers=1), [9, 2])
    _equal(log, simulate(CONFIG, SEED, EPISODES, workers=2))  # two libsumo processes
    other = simulate(CONFIG, SEED + 1, [2], workers=1)
    assert not np.array_equal(other.position, log.position[[2]])


def test_logging_equals_stepping_the_episode(log):
    rows = {name: [] for name, _ in LOGGED_STATE + LOGGED_RECORD}
    with SumoEpisode(CONFIG, SEED, 3) as episode:
        for _ in range(log.n_steps):
            for name, _ in LOGGED_STATE:
                rows[name].append(getattr(episode.state, name))
            _, record = episode.step()
            for name, _ in LOGGED_RECORD:
                rows[name].append(getattr(record, name))
    for name, values in rows.items():
        np.testing.assert_array_equal(np.stack(values, axis=1), getattr(log, name)[[3]], err_msg=name)


def test_no_ramp_car_passes_the_acceleration_lane_end_unmerged(log):
    length = np.broadcast_to(log.drivers.length[:, None], log.position.shape)
    in_ramp = (log.lane == RAMP_LANE) & log.drivers.exists[:, None]
    assert in_ramp.any()
    assert (log.position + 0.5 * length)[in_ramp].max() <= CONFIG.road.ramp_end + 1e-6


def test_merges_move_gradually_at_the_builtin_lateral_speed(log):
    ramp = log.drivers.starts_on_ramp & log.drivers.exists
    step = np.diff(log.lateral, axis=1)[np.broadcast_to(ramp[:, None], log.lateral[:, 1:].shape)]
    assert step.max() <= CONFIG.scenario.lateral_speed * CONFIG.road.dt + 1e-6
    assert step.min() >= 0.0  # no merge is aborted
    merged = (log.merge_state[:, -1] == MERGED) & ramp
    assert merged.sum() >= EPISODES // 2
    np.testing.assert_allclose(log.lateral[:, -1][merged], CONFIG.road.main_center, atol=1e-6)
    main = ~log.drivers.starts_on_ramp & log.drivers.exists
    np.testing.assert_allclose(log.lateral[np.broadcast_to(main[:, None], log.lateral.shape)], CONFIG.road.main_center)
    # the lane flips where the centre crosses the lane line, and a merge is decided once
    crossing = (log.lane == MAIN_LANE) & np.broadcast_to(ramp[:, None], log.lane.shape)
    assert (log.lateral[crossing] >= CONFIG.road.lane_boundary - 0.1).all()
    assert (log.merge_decision.sum(axis=1)[ramp] <= 1).all()


def test_positions_follow_the_ballistic_update_of_the_paper(log):
    dt = CONFIG.road.dt
    x, v, a = log.position, log.speed, log.accel
    predicted = x[:, :-1] + v[:, :-1] * dt + 0.5 * a[:, :-1] * dt * dt
    moving = (v[:, 1:] > 0.0) & log.drivers.exists[:, None]
    np.testing.assert_allclose(x[:, 1:][moving], predicted[moving], atol=1e-6)
    np.testing.assert_allclose(v[:, 1:], np.maximum(v[:, :-1] + a[:, :-1] * dt, 0.0), atol=1e-9)
    assert (v >= 0.0).all()


def test_attention_is_on_a_merger_right_ahead_of_the_driver(log):
    e, t, i = np.nonzero(log.attention)
    assert len(e) > 0
    m = log.merger[e, t, i]
    assert (m != NO_VEHICLE).all() and not log.drivers.starts_on_ramp[e, i].any()
    assert (log.position[e, t, m] > log.position[e, t, i]).all()
    # ... and it is SUMO's interaction: the merger is moving over, or asking this driver for a gap
    ahead_in_main = (log.lane[e, t] == MAIN_LANE) & (log.position[e, t] > log.position[e, t, i][:, None]) & (
        log.position[e, t] < log.position[e, t, m][:, None])
    assert not ahead_in_main.any()  # nobody in the main lane between driver and merger
    assert (log.merge_state[e, t, m] <= MERGING).all()


def test_sumo_episodes_have_no_collisions_on_their_own(log):
    assert not log.collision.any()
