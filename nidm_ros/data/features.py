"""
The driver's view of the scene: per-step raw channels and the paper's 13 model features.

A *track* follows one main-road driver (the ego) through an episode and holds, at every step,
the raw state of the ego, of its leader and of its merger (the on-ramp vehicle that concerns it)
in TRACK_CHANNELS. `scene_features` turns those channels into the model features; it is written
once for numpy and torch alike (pass the module as `xp`), so the dataset, the training rollout,
the closed-loop evaluation and the predictor node compute the very same numbers.
"""

from __future__ import annotations

from typing import Any, TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from nidm_ros.sim.config import SimConfig
from nidm_ros.sim.drivers import Drivers
from nidm_ros.sim.episodes import EpisodeLog
from nidm_ros.sim.world import gather, MERGED, MERGING, Neighbours, NO_VEHICLE, TrafficState

if TYPE_CHECKING:  # the dataset module imports this one
    from nidm_ros.data.dataset import Scaler

TRACK_CHANNELS = (
    'ego_position', 'ego_speed', 'ego_accel', 'ego_prev_accel', 'ego_lateral', 'ego_length',
    'leader_exists', 'leader_position', 'leader_speed', 'leader_accel', 'leader_prev_accel', 'leader_length',
    'merger_exists', 'merger_position', 'merger_speed', 'merger_accel', 'merger_prev_accel',
    'merger_lateral', 'merger_length', 'merger_merging', 'attention',
)
"""Raw per-step channels of a track, SI units; a missing vehicle's channels are 0 with exists 0."""
CH = {name: i for i, name in enumerate(TRACK_CHANNELS)}

FEATURES = (
    ('ego_prev_accel', 'm/s^2', 'ego acceleration at the previous step a_e^{t-1}'),
    ('leader_prev_accel', 'm/s^2', 'leader acceleration at the previous step a_l^{t-1}'),
    ('ego_speed', 'm/s', 'ego speed v_e'),
    ('leader_speed', 'm/s', 'leader speed v_l'),
    ('leader_approach_rate', 'm/s', 'v_e - v_l'),
    ('leader_gap', 'm', 'bumper-to-bumper gap to the leader'),
    ('merger_approach_rate', 'm/s', 'v_e - v_m'),
    ('merger_gap', 'm', 'x_m - x_e - (l_e + l_m)/2, negative when the merger is behind'),
    ('merger_prev_accel', 'm/s^2', 'merger acceleration at the previous step a_m^{t-1}'),
    ('merger_speed', 'm/s', 'merger speed v_m'),
    ('merger_lateral_offset', 'm', '|y_m - y_e|'),
    ('merger_distance_to_ramp_end', 'm', 'ramp_end - x_m, the merger distance to the merge point'),
    ('merger_exists', '-', '1 if there is an on-ramp vehicle, else 0'),
)
"""The 13 model features (name, unit, meaning), in the order of the feature axis."""
FEATURE_NAMES = tuple(f[0] for f in FEATURES)
N_FEATURES = len(FEATURES)
LEADER_FEATURES = (1, 3, 4, 5)
"""Feature indices that are undefined without a leader (filled with their training mean)."""
MERGER_FEATURES = (6, 7, 8, 9, 10, 11)
"""Feature indices that are undefined without a merger (filled with their training mean)."""
SCALED_FEATURES = 12
"""The first 12 features are standardized; merger_exists stays 0/1."""


def scene_features(channels: Any, fill: Any, ramp_end: float, xp: Any = np) -> Any:
    """
    Compute the 13 model features from raw channels; missing vehicles get the fill values.

    :param channels: (..., len(TRACK_CHANNELS)) raw channels (numpy array or torch tensor).
    :param fill: (13,) value of each feature when its vehicle is missing (training means).
    :param ramp_end: the ramp's end x [m].
    :param xp: the array module, numpy or torch.
    :return: (..., 13) features, unscaled.
    """
    columns = list(xp.moveaxis(channels, -1, 0))  # C arrays (...,): one view op (and one backward) for all

    def ch(name):
        return columns[CH[name]]

    ego_v, lead_v, m_v = ch('ego_speed'), ch('leader_speed'), ch('merger_speed')
    has_leader, has_merger = ch('leader_exists') > 0.5, ch('merger_exists') > 0.5
    leader_gap = ch('leader_position') - ch('ego_position') - 0.5 * (ch('ego_length') + ch('leader_length'))
    merger_gap = ch('merger_position') - ch('ego_position') - 0.5 * (ch('ego_length') + ch('merger_length'))
    raw = [
        ch('ego_prev_accel'), ch('leader_prev_accel'), ego_v, lead_v, ego_v - lead_v, leader_gap,
        ego_v - m_v, merger_gap, ch('merger_prev_accel'), m_v,
        xp.abs(ch('merger_lateral') - ch('ego_lateral')), ramp_end - ch('merger_position'),
        has_merger * 1.0,
    ]
    out = []
    for i, value in enumerate(raw):
        if i in LEADER_FEATURES:
            value = xp.where(has_leader, value, fill[i])
        elif i in MERGER_FEATURES:
            value = xp.where(has_merger, value, fill[i])
        out.append(value)
    return xp.stack(out, -1)


def episode_tracks(log: EpisodeLog, config: SimConfig,
                   ramp_cars: bool = False) -> tuple[NDArray[np.float32], dict[str, NDArray]]:
    """
    Cut a simulated batch into one track per main-road driver (and per on-ramp car).

    :param log: the simulated episodes.
    :param config: their configuration.
    :param ramp_cars: also follow every vehicle that starts on the ramp, its tracks after all the
        main-road drivers' (so those keep their indices); its rows on the ramp hold what a scene
        shows there (no main-road leader, no merger).
    :return: tracks (n_tracks, steps, len(TRACK_CHANNELS)) float32, and per-track info: episode,
        vehicle, has_leader (n_tracks, steps), from_ramp (n_tracks,), merged (n_tracks, steps: an
        on-ramp car has finished its merge; True throughout for a main-road driver) and the driver's
        true parameters and ψ.
    """
    drivers = log.drivers
    main_road = drivers.exists & ~drivers.starts_on_ramp  # (E, V)
    episode, vehicle = np.nonzero(main_road)  # (n_tracks,)
    if ramp_cars:
        ramp_episode, ramp_vehicle = np.nonzero(drivers.exists & drivers.starts_on_ramp)
        episode, vehicle = np.concatenate([episode, ramp_episode]), np.concatenate([vehicle, ramp_vehicle])
    steps = log.position.shape[1]
    rows, times = episode[:, None], np.arange(steps)[None, :]  # broadcast to (n_tracks, T)

    def own(values):  # (E, T, V) -> the ego's (n_tracks, T)
        return values[episode, :, vehicle]

    prev_accel = np.concatenate([np.zeros_like(log.accel[:, :1]), log.accel[:, :-1]], axis=1)
    length = np.broadcast_to(drivers.length[:, None, :], log.position.shape)
    # written channel by channel into contiguous blocks, then laid out as (n_tracks, T, C) in one copy
    channels = np.empty((len(TRACK_CHANNELS), len(episode), steps), dtype=np.float32)  # (C, n_tracks, T)

    written = set()

    def put(name, values):
        channels[CH[name]] = values
        written.add(name)

    for role, index in (('leader', own(log.leader)), ('merger', own(log.merger))):
        exists = index != NO_VEHICLE
        safe = np.maximum(index, 0)
        put(f'{role}_exists', exists)
        for name, values in (('position', log.position), ('speed', log.speed), ('accel', log.accel),
                             ('prev_accel', prev_accel), ('length', length), ('lateral', log.lateral)):
            if f'{role}_{name}' in CH:
                put(f'{role}_{name}', np.where(exists, values[rows, times, safe], 0.0))
        if role == 'merger':
            put('merger_merging', exists & (log.merge_state[rows, times, safe] == MERGING))
    for name, values in (('ego_position', log.position), ('ego_speed', log.speed), ('ego_accel', log.accel),
                         ('ego_prev_accel', prev_accel), ('ego_lateral', log.lateral), ('ego_length', length),
                         ('attention', log.attention)):
        put(name, own(values))
    if written != set(TRACK_CHANNELS):  # np.empty: every channel must have been written
        raise RuntimeError(f'episode_tracks wrote no {sorted(set(TRACK_CHANNELS) - written)}')
    tracks = np.ascontiguousarray(channels.transpose(1, 2, 0))  # (n_tracks, T, C)
    from_ramp = drivers.starts_on_ramp[episode, vehicle]  # (n_tracks,)
    info = {'episode': log.episode_index[episode], 'vehicle': vehicle,
            'has_leader': (log.leader[episode, :, vehicle] != NO_VEHICLE), 'from_ramp': from_ramp,
            'merged': ~from_ramp[:, None] | (own(log.merge_state) == MERGED)}
    for name, values in drivers.as_arrays().items():
        if values.dtype.kind == 'f' and name != 'length':
            info[name] = values[episode, vehicle]
    return tracks, info


def state_channels(state: TrafficState, drivers: Drivers, neighbours: Neighbours,
                   prev_accel: NDArray[np.float64]) -> NDArray[np.float64]:
    """
    Compute every vehicle's raw channels from a live traffic state, as a track would hold them.

    Used wherever the scene is not a logged episode: the closed-loop evaluation and the
    predictor node. Channels that are not known before acting (ego_accel, leader_accel,
    merger_accel, attention) are 0.

    :param state: the traffic now, arrays (episodes, vehicles).
    :param neighbours: leader and merger of every vehicle (`find_neighbours`).
    :param prev_accel: (episodes, vehicles) the acceleration every vehicle applied at the previous step.
    :return: (episodes, vehicles, len(TRACK_CHANNELS)).
    """
    out = np.zeros(state.position.shape + (len(TRACK_CHANNELS),))
    out[..., CH['ego_position']] = state.position
    out[..., CH['ego_speed']] = state.speed
    out[..., CH['ego_prev_accel']] = prev_accel
    out[..., CH['ego_lateral']] = state.lateral
    out[..., CH['ego_length']] = drivers.length
    for role, index in (('leader', neighbours.leader), ('merger', neighbours.merger)):
        exists = index != NO_VEHICLE
        safe = np.maximum(index, 0)

        def at(values, exists=exists, safe=safe):  # bound now: called in this iteration only
            return np.where(exists, gather(values, safe), 0.0)

        out[..., CH[f'{role}_exists']] = exists
        out[..., CH[f'{role}_position']] = at(state.position)
        out[..., CH[f'{role}_speed']] = at(state.speed)
        out[..., CH[f'{role}_prev_accel']] = at(prev_accel)
        out[..., CH[f'{role}_length']] = at(drivers.length)
    merger = np.maximum(neighbours.merger, 0)
    out[..., CH['merger_lateral']] = np.where(neighbours.merger != NO_VEHICLE, gather(state.lateral, merger), 0.0)
    out[..., CH['merger_merging']] = np.where(neighbours.merger != NO_VEHICLE,
                                              gather(state.merge_state, merger) == MERGING, 0.0)
    return out


def standardize(features: Any, scaler: Scaler, xp: Any = np) -> Any:
    """
    Standardize features with a scaler's statistics (the first 12; merger_exists stays 0/1).

    :param features: (..., 13) unscaled features.
    :param scaler: the dataset's statistics (feature_mean, feature_std).
    """
    mean, std = scaler.feature_mean, scaler.feature_std
    if xp is np:
        return (features - np.asarray(mean)) / np.asarray(std)
    return (features - xp.as_tensor(mean, dtype=features.dtype)) / xp.as_tensor(std, dtype=features.dtype)
