"""Hand-built worlds for simulator tests: one episode, vehicles placed explicitly."""

from __future__ import annotations

import numpy as np

from nidm_ros.sim import Drivers, initial_state, SimConfig

DEFAULT_DRIVER = {'aggressiveness': 0.5, 'desired_speed': 20.0, 'time_headway': 1.5, 'min_gap': 2.0,
                  'max_accel': 2.0, 'max_decel': 3.0, 'politeness': 0.5, 'safe_braking': -4.0, 'accel_threshold': 0.1}


def make_world(positions, speeds, on_ramp=None, config=SimConfig(), **params):
    """One episode with vehicles at the given positions [m] and speeds [m/s]; params override per vehicle."""
    n = len(positions)
    on_ramp = np.zeros(n, bool) if on_ramp is None else np.asarray(on_ramp, bool)
    fields = {}
    for name, default in DEFAULT_DRIVER.items():
        fields[name] = np.broadcast_to(np.asarray(params.get(name, default), float), (n,)).copy()[None]
    drivers = Drivers(exists=np.ones((1, n), bool), starts_on_ramp=on_ramp[None],
                      length=np.full((1, n), config.scenario.vehicle_length), **fields)
    state = initial_state(np.asarray(positions, float)[None], np.asarray(speeds, float)[None], drivers, config)
    return state, drivers
