"""SumoConfig: defaults in one place, bad values refused, every listed model runs."""

import dataclasses

import pytest

from nidm_ros.sim import SimConfig
from nidm_ros.sim.config import ConfigError
from nidm_ros.sumo import CAR_FOLLOWING_MODELS, simulate, SumoConfig


@pytest.mark.parametrize('changes, words', [
    ({'car_following_model': 'Wiedemann'}, 'car_following_model'),
    ({'lane_change_model': 'SL2015'}, 'lane_change_model'),
    ({'coolness': 1.5}, 'coolness'),
    ({'reaction_time': -0.1}, 'reaction_time'),
    ({'max_jerk': 0.0}, 'max_jerk'),
    ({'gap_error': float('nan')}, 'gap_error'),
    ({'vehicle_max_speed': 20.0}, 'highest desired speed'),
    ({'emergency_decel': 3.0}, 'highest b_max'),
])
def test_bad_values_are_refused_with_their_name(changes, words):
    with pytest.raises(ConfigError, match=words):
        dataclasses.replace(SumoConfig(), **changes).validate(SimConfig())


def test_round_trip_through_plain_data():
    config = dataclasses.replace(SumoConfig(), reaction_time=0.8)
    assert SumoConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ConfigError, match='unknown SUMO configuration key'):
        SumoConfig.from_dict({'reaction': 1.0})


@pytest.mark.parametrize('model', CAR_FOLLOWING_MODELS)
def test_every_car_following_model_drives_a_whole_episode(model):
    log = simulate(SimConfig(), 7, [1], sumo=dataclasses.replace(SumoConfig(), car_following_model=model),
                   workers=1)
    assert log.speed.max() > 0.0 and (log.speed >= 0.0).all()
    assert log.merge_decision.any()
