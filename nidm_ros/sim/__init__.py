"""
The ramp-merge ground-truth world: IDM drivers, MOBIL merges, C-IDM attention (numpy only).

The public surface: configuration dataclasses, the IDM, desired gap and MOBIL functions, the
pure `step` and the batched `simulate`.
"""

from nidm_ros.sim.config import (DRIVER_PARAMETERS, IDM_PARAMETERS, MAIN_LANE, RAMP_LANE, ConfigError,
                                 DriverConfig, ParameterRange, RoadConfig, ScenarioConfig, SimConfig,
                                 with_overrides)
from nidm_ros.sim.drivers import Drivers, sample_driver_parameters, spawn_episode
from nidm_ros.sim.episodes import EpisodeLog, simulate, spawn
from nidm_ros.sim.idm import desired_gap, equilibrium_gap, idm_acceleration
from nidm_ros.sim.mobil import mobil_decision, mobil_incentive
from nidm_ros.sim.world import (KEEP_LANE, MERGED, MERGING, NO_VEHICLE, Neighbours, StepRecord, TrafficState,
                                find_neighbours, footprints_overlap, initial_state, step, yields_to_merger)

__all__ = [
    'ConfigError', 'DRIVER_PARAMETERS', 'DriverConfig', 'Drivers', 'EpisodeLog', 'IDM_PARAMETERS',
    'KEEP_LANE', 'MAIN_LANE', 'MERGED', 'MERGING', 'NO_VEHICLE', 'ParameterRange', 'RAMP_LANE',
    'RoadConfig', 'ScenarioConfig', 'SimConfig', 'StepRecord', 'TrafficState', 'desired_gap',
    'equilibrium_gap', 'find_neighbours', 'footprints_overlap', 'Neighbours', 'yields_to_merger', 'idm_acceleration', 'initial_state', 'mobil_decision',
    'mobil_incentive', 'sample_driver_parameters', 'simulate', 'spawn', 'spawn_episode', 'step',
    'with_overrides',
]
