"""The vectorised step makes the same decisions as the plain per-vehicle reference."""

import numpy as np

from nidm_ros.sim import SimConfig, spawn, step
from nidm_ros.sim.reference import reference_step, vehicles_of


def test_vectorised_step_equals_per_vehicle_reference_over_whole_episodes():
    config = SimConfig()
    state, drivers = spawn(config, seed=9, episodes=range(8))
    references = [vehicles_of(state, drivers, e) for e in range(8)]
    decisions = 0
    for _ in range(config.scenario.steps):
        state, record = step(state, drivers, config)
        for e in range(8):
            references[e], rec = reference_step(references[e], config)
            n = len(references[e])
            np.testing.assert_allclose(state.position[e, :n], [v['position'] for v in references[e]], atol=1e-9)
            np.testing.assert_array_equal(record.merger[e, :n], [r['merger'] for r in rec])
            np.testing.assert_array_equal(record.attention[e, :n], [r['attention'] for r in rec])
            np.testing.assert_array_equal(record.merge_decision[e, :n], [r['merge_decision'] for r in rec])
            np.testing.assert_allclose(record.accel[e, :n], [r['accel'] for r in rec], atol=1e-9)
            decisions += int(record.merge_decision[e, :n].sum()) + int(record.attention[e, :n].sum())
    assert decisions > 10  # the episodes exercised merging and yielding
