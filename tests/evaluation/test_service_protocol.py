"""The service protocol: who is scored, and when."""

import numpy as np

from nidm_ros.evaluation.service_protocol import run_service_protocol, ServiceProtocolConfig
from nidm_ros.learning.checkpoint import load_checkpoint
from nidm_ros.sim import MERGED, SimConfig
from nidm_ros.worlds import simulate


def test_the_merged_car_is_scored_only_once_it_has_merged_and_is_marked_as_the_on_ramp_car():
    policy, info = load_checkpoint('models/nidm.pt')
    protocol = ServiceProtocolConfig(seed=5, episodes=4, stride=20, samples=2)
    rollouts = run_service_protocol(policy, info.scaler, info.sim_config, 30, SimConfig(), protocol)
    truth = simulate('builtin', SimConfig(), protocol.seed, protocol.episodes,
                     steps=protocol.last_prediction + protocol.horizon_steps + 1)
    e = np.searchsorted(truth.episode_index, rollouts.episode)  # (P,)
    np.testing.assert_array_equal(rollouts.from_ramp, truth.drivers.starts_on_ramp[e, rollouts.vehicle])
    assert rollouts.from_ramp.any() and not rollouts.from_ramp.all()
    merged = truth.merge_state[e, rollouts.step, rollouts.vehicle] == MERGED
    assert merged[rollouts.from_ramp].all() and not rollouts.merge_pending[rollouts.from_ramp].any()
