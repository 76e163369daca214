"""The training dataset: windows, split, scaler and file format."""

import json

import numpy as np
import pytest

from nidm_ros.data.dataset import build_dataset, Dataset, DatasetConfig, DatasetError, fit_scaler
from nidm_ros.data.features import CH, FEATURE_NAMES, scene_features


@pytest.fixture(scope='module')
def small():
    return build_dataset(DatasetConfig(episodes=20, seed=3))


def test_every_main_road_window_has_a_leader_throughout_and_fits_in_its_episode(small):
    h, f = small.history_steps, small.future_steps
    main_road = small.windows[~small.track_info['from_ramp'][small.windows[:, 0]]]
    for track, t in main_road[::50]:
        rows = small.tracks[track, t - h + 1:t + f + 1]
        assert len(rows) == h + f and (rows[:, CH['leader_exists']] == 1).all()


def test_an_on_ramp_cars_windows_start_on_the_main_road_once_merged_with_a_leader_throughout_the_future(small):
    from nidm_ros.sim import SimConfig
    h, f = small.history_steps, small.future_steps
    main_center = SimConfig().road.main_center
    from_ramp = small.track_info['from_ramp']
    ramp_windows = small.windows[from_ramp[small.windows[:, 0]]]
    assert len(ramp_windows) > 0
    for track, t in ramp_windows:
        assert small.tracks[track, t, CH['ego_lateral']] >= main_center - 1e-6  # merged: in the main lane's centre
        assert (small.tracks[track, t:t + f + 1, CH['leader_exists']] == 1).all()
    first = {}
    for track, t in ramp_windows:
        first[track] = min(first.get(track, t), t)
    on_ramp_history = [track for track, t in first.items()
                       if small.tracks[track, t - h + 1, CH['ego_lateral']] < main_center - 1e-6]
    assert on_ramp_history  # the first windows after a merge look back onto the ramp, as the predictor does


def test_windows_are_exactly_the_starts_whose_rows_pass_every_rule():
    """find_windows (prefix sums) keeps the (track, t) that a row-by-row reading of its rules keeps, and no other."""
    from nidm_ros.data.dataset import find_windows
    from nidm_ros.data.features import episode_tracks
    from nidm_ros.sim import SimConfig, simulate
    config, sim_config = DatasetConfig(episodes=12, seed=5), SimConfig()
    tracks, info = episode_tracks(simulate(sim_config, config.seed, config.episodes), sim_config, ramp_cars=True)
    leader, merged, from_ramp = info['has_leader'], info['merged'], info['from_ramp']
    windows = find_windows(tracks, leader, config, from_ramp, merged)
    h, f = config.history_steps, config.future_steps
    expected = set()
    for track in range(len(tracks)):
        active = np.abs(tracks[track, :, CH['ego_accel']]) > config.min_activity
        for t in range(h, tracks.shape[1] - f):
            if from_ramp[track]:
                leader_ok = merged[track, t] and leader[track, t:t + f + 1].all()
            else:
                leader_ok = leader[track, t - h + 1:t + f + 1].all()
            if leader_ok and active[t - h + 1:t + 1].any() and active[t:t + f].any():
                expected.add((track, t))
    assert from_ramp[windows[:, 0]].any() and (~from_ramp[windows[:, 0]]).any()
    assert {(int(a), int(b)) for a, b in windows} == expected


def test_merged_cars_add_windows_without_changing_the_main_road_drivers_or_the_scaler(small):
    from dataclasses import replace
    authors = build_dataset(replace(small.config, merged_cars=False))
    main_road = ~small.track_info['from_ramp']
    assert not authors.track_info['from_ramp'].any() and main_road.sum() == len(authors.tracks)
    np.testing.assert_array_equal(small.tracks[:len(authors.tracks)], authors.tracks)
    np.testing.assert_array_equal(small.windows[main_road[small.windows[:, 0]]], authors.windows)
    assert small.scaler == authors.scaler and len(small.windows) > len(authors.windows)


def test_split_is_by_episode(small):
    episode = small.track_info['episode'][small.windows[:, 0]]
    train, val = set(episode[small.split]), set(episode[~small.split])
    assert train and val and not train & val
    assert len(train) == 14  # 70 % of 20 episodes


def test_scaler_comes_from_the_main_road_drivers_of_the_training_split_only(small):
    main_road = ~small.track_info['from_ramp'][small.windows[:, 0]]
    train_only = fit_scaler(small.tracks, small.windows[small.split & main_road], 300.0, small.config)
    everything = fit_scaler(small.tracks, small.windows[main_road], 300.0, small.config)
    assert small.scaler.feature_mean == train_only.feature_mean
    assert small.scaler.feature_mean != everything.feature_mean


def test_missing_merger_features_are_filled_with_training_means(small):
    features = small.features()
    no_merger = small.tracks[..., CH['merger_exists']] == 0
    gap = FEATURE_NAMES.index('merger_gap')
    assert np.allclose(features[no_merger][:, gap], small.scaler.fill[gap])
    assert not np.isnan(features).any()


def test_features_are_the_same_in_numpy_and_torch(small):
    torch = pytest.importorskip('torch')
    rows = small.tracks[:3, 40:60].astype(np.float64)
    a = scene_features(rows, np.asarray(small.scaler.fill), 300.0)
    b = scene_features(torch.from_numpy(rows), torch.tensor(small.scaler.fill, dtype=torch.float64), 300.0,
                       xp=torch).numpy()
    np.testing.assert_array_equal(a, b)


def test_leader_gap_is_bumper_to_bumper(small):
    track, t = small.windows[0]
    rows = small.tracks[track, t:t + 2].astype(np.float64)
    gap = scene_features(rows, np.zeros(13), 300.0)[:, FEATURE_NAMES.index('leader_gap')]
    expected = rows[:, CH['leader_position']] - rows[:, CH['ego_position']] - 5.0
    np.testing.assert_allclose(gap, expected)


def test_round_trip_keeps_windows_scaler_and_metadata(small, tmp_path):
    path = small.save(tmp_path / 'd.npz')
    back = Dataset.load(path)
    np.testing.assert_array_equal(back.windows, small.windows)
    np.testing.assert_array_equal(back.tracks, small.tracks)
    assert back.scaler == small.scaler and back.config == small.config
    assert back.sim_config == small.sim_config and back.meta['seed'] == 3


def test_a_file_written_before_the_merged_cars_reads_as_main_road_drivers_only(small, tmp_path):
    import zipfile
    path = small.save(tmp_path / 'd.npz')
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays['meta']))
    del meta['config']['merged_cars']
    arrays['meta'] = np.array(json.dumps(meta))
    del arrays['info_from_ramp']
    old = tmp_path / 'old.npz'
    np.savez(old, **arrays)
    back = Dataset.load(old)
    assert zipfile.is_zipfile(old) and back.config.merged_cars is False
    assert back.track_info['from_ramp'].shape == (len(back.tracks),) and not back.track_info['from_ramp'].any()


def test_loading_refuses_other_formats(small, tmp_path):
    bad = tmp_path / 'other.npz'
    np.savez(bad, meta=np.array(json.dumps({'format': 'something/9'})))
    with pytest.raises(DatasetError, match='format'):
        Dataset.load(bad)
    junk = tmp_path / 'junk.npz'
    junk.write_bytes(b'not a zip file')
    with pytest.raises(DatasetError, match='not a readable'):
        Dataset.load(junk)
    with pytest.raises(DatasetError, match='no such dataset'):
        Dataset.load(tmp_path / 'missing.npz')


def test_live_state_channels_equal_the_logged_track_channels():
    from nidm_ros.data.features import episode_tracks, state_channels
    from nidm_ros.sim import find_neighbours, SimConfig, simulate, spawn, step
    config = SimConfig()
    log = simulate(config, seed=4, episodes=3, steps=60)
    tracks, info = episode_tracks(log, config, ramp_cars=True)  # the on-ramp cars' rows too: a merged car's history
    assert info['from_ramp'].sum() == 3
    state, drivers = spawn(config, seed=4, episodes=range(3))
    prev = np.zeros(state.position.shape)
    for t in range(59):
        live = state_channels(state, drivers, find_neighbours(state, drivers, config), prev)
        for k, (e, v) in enumerate(zip(info['episode'], info['vehicle'])):
            for name in ('ego_position', 'ego_prev_accel', 'leader_exists', 'leader_position', 'leader_prev_accel',
                         'merger_exists', 'merger_position', 'merger_lateral', 'merger_merging', 'merger_speed'):
                assert live[e, v, CH[name]] == pytest.approx(tracks[k, t, CH[name]], abs=1e-4), (name, t)
        state, record = step(state, drivers, config)
        prev = record.accel
