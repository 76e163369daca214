"""
The ramp-merge ground-truth world: IDM drivers, MOBIL merges, C-IDM attention, one compiled step.

The public surface: configuration dataclasses, the IDM, desired gap, MOBIL and C-IDM functions
(numpy ufuncs compiled from the kernel's scalar formulas), the pure `step` with explicit
`Command`s for externally controlled vehicles, and the batched `simulate`. The physics is
written once, in `nidm_ros.sim.kernel` and the formula modules it calls (idm, mobil, attention).
"""

from nidm_ros.sim.attention import yields_to_merger
from nidm_ros.sim.config import (
                                 ConfigError,
                                 DRIVER_PARAMETERS,
                                 DriverConfig,
                                 IDM_PARAMETERS,
                                 MAIN_LANE,
                                 ParameterRange,
                                 RAMP_LANE,
                                 RoadConfig,
                                 ScenarioConfig,
                                 SimConfig,
                                 VehicleConfig,
                                 with_overrides,
)
from nidm_ros.sim.drivers import Drivers, sample_driver_parameters, spawn_episode
from nidm_ros.sim.episodes import EpisodeLog, simulate, spawn
from nidm_ros.sim.idm import desired_gap, equilibrium_gap, idm_acceleration
from nidm_ros.sim.mobil import mobil_decision, mobil_incentive
from nidm_ros.sim.world import (
                                 Command,
                                 find_neighbours,
                                 footprints_overlap,
                                 initial_state,
                                 KEEP_LANE,
                                 MERGED,
                                 MERGING,
                                 Neighbours,
                                 NO_VEHICLE,
                                 NonFiniteCommandError,
                                 step,
                                 StepRecord,
                                 TrafficState,
)

__all__ = [
    'Command', 'ConfigError', 'DRIVER_PARAMETERS', 'DriverConfig', 'Drivers', 'EpisodeLog', 'IDM_PARAMETERS',
    'KEEP_LANE', 'MAIN_LANE', 'MERGED', 'MERGING', 'NO_VEHICLE', 'Neighbours', 'NonFiniteCommandError',
    'ParameterRange', 'RAMP_LANE', 'RoadConfig', 'ScenarioConfig', 'SimConfig', 'StepRecord', 'TrafficState',
    'VehicleConfig', 'desired_gap', 'equilibrium_gap', 'find_neighbours', 'footprints_overlap', 'idm_acceleration',
    'initial_state', 'mobil_decision', 'mobil_incentive', 'sample_driver_parameters', 'simulate', 'spawn',
    'spawn_episode', 'step', 'with_overrides', 'yields_to_merger',
]
