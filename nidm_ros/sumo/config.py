"""
Configuration of the SUMO world: its drivers' car-following and lane-change models, and its network.

The road, the drivers' ψ-drawn parameters and the scenario stay those of `nidm_ros.sim.config`
(one SimConfig describes both worlds); SumoConfig holds only what SUMO adds: which of its models
drive, and their imperfections. SumoScenario says which network the world runs on (the
project's own, or a user's .sumocfg) and which of its edges and lanes are the main road and the
ramp. Every default lives here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
from typing import Any, Mapping

from nidm_ros.configuration import Validated
from nidm_ros.sim.config import ConfigError, ParameterRange, SimConfig

CAR_FOLLOWING_MODELS = ('EIDM', 'Krauss', 'IDM')
"""SUMO car-following models this world can use; EIDM is the default (see SumoConfig)."""
LANE_CHANGE_MODELS = ('LC2013',)
"""SUMO lane-change models this world can use (SL2015 needs the sublane model, not wired here)."""


MAIN_ROUTE = ('main_in', 'merge', 'main_out', 'tail')
"""Edges a main-road vehicle drives in the project's network, in order."""
RAMP_ROUTE = ('ramp_in', 'merge', 'main_out', 'tail')
"""Edges an on-ramp vehicle drives in the project's network, in order."""
ACCELERATION_LANE = 'merge_0'
"""The lane of the project's network that ends hard at the ramp's end."""
MAIN_ROAD_END_EDGE = 'main_out'
"""The edge of the project's network whose end is the end of the simulated main road (main_length)."""


class SumoError(ConfigError):
    """SUMO could not build or run the world; the message says why."""


@dataclass(frozen=True)
class SumoScenario(Validated):
    """
    The network the SUMO world runs on, and which of its edges and lanes are the main road and the ramp.

    The defaults are the project's own network (nidm_ros/sumo/network/, built by netconvert). A
    user's network comes as a .sumocfg whose net-file SUMO runs (its routes are not used: the
    vehicles are the episodes' drivers, drawn from ψ) with the edges its main-road and on-ramp
    vehicles drive. What the network must look like is in docs/sumo.md ("Your own SUMO scenario").
    """

    config: str = ''
    """A .sumocfg file whose net-file is the network ('': the project's own ramp network)."""
    main_edges: tuple[str, ...] = MAIN_ROUTE
    """Edges a main-road vehicle drives, in order, from the start of the road to beyond its end."""
    ramp_edges: tuple[str, ...] = RAMP_ROUTE
    """Edges an on-ramp vehicle drives, in order, through the acceleration lane onto the main road."""
    acceleration_lane: str = ACCELERATION_LANE
    """The lane (edge_index) beside the main road that ramp vehicles merge from; it must end hard."""
    main_end_edge: str = MAIN_ROAD_END_EDGE
    """The main-road edge whose end is the end of the simulated main road (road.main_length)."""

    @property
    def own_network(self) -> bool:
        """Whether this is the project's own network (no .sumocfg given)."""
        return not self.config

    def validate(self) -> 'SumoScenario':
        """Raise ConfigError for a mapping that cannot describe a ramp merge; return self."""
        for name in ('main_edges', 'ramp_edges'):
            edges = getattr(self, name)
            if not edges or not all(isinstance(e, str) and e for e in edges) or len(set(edges)) != len(edges):
                raise ConfigError(f'sumo_{name}: must be distinct edge ids, in driving order, got {list(edges)}')
        edge, _, index = self.acceleration_lane.rpartition('_')
        if not edge or not index.isdigit():
            raise ConfigError(f'sumo_acceleration_lane: must be a lane id <edge>_<index>, '
                              f'got {self.acceleration_lane!r}')
        if edge not in self.ramp_edges:
            raise ConfigError(f'sumo_acceleration_lane: its edge {edge!r} is not one of ramp_edges '
                              f'{list(self.ramp_edges)}')
        if self.main_end_edge not in self.main_edges or self.main_end_edge not in self.ramp_edges:
            raise ConfigError(f'sumo_main_end_edge: {self.main_end_edge!r} must be one of main_edges and '
                              'of ramp_edges (the main road after the merge)')
        if self.config and not self.config.endswith('.sumocfg'):
            raise ConfigError(f'sumo_config: {self.config!r} is not a .sumocfg file')
        return self

    def to_dict(self) -> dict[str, Any]:
        """Plain data, for metadata."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class SumoConfig:
    """
    How SUMO's drivers drive.

    The default car-following model is SUMO's Extended IDM (EIDM, Salles et al. 2020): the
    Improved IDM with a reaction time, Wiener-process errors in the estimated gap and leader
    speed and in the driver's own acceleration, the constant-acceleration heuristic
    (coolness) and a jerk limit. Its parameters keep the meaning of the paper's θ_IDM, so a
    model's estimates can be compared with the truth, while its dynamics are not the paper's
    IDM. Lane changes are SUMO's LC2013 (strategic and cooperative merging), not MOBIL.
    """

    car_following_model: str = 'EIDM'
    """carFollowModel of every vType: EIDM, Krauss or IDM (SUMO's IDM, as a control)."""
    reaction_time: float = 0.5
    """EIDM treaction: time between a driver's action points [s]."""
    look_ahead_time: float = 4.0
    """EIDM tpreview: how far ahead the driver anticipates its leader [s]."""
    driving_error_persistence: float = 3.0
    """EIDM tPersDrive: correlation time of the driver's acceleration error [s]."""
    estimation_error_persistence: float = 10.0
    """EIDM tPersEstimate: correlation time of the gap and speed estimation errors [s]."""
    coolness: float = 0.99
    """EIDM ccoolness: weight of the constant-acceleration heuristic, 0..1 [-]."""
    leader_speed_error: float = 0.02
    """EIDM sigmaleader: relative error of the estimated leader speed [-]."""
    gap_error: float = 0.1
    """EIDM sigmagap: relative error of the estimated gap [-]."""
    driving_error: float = 0.04
    """EIDM sigmaerror: magnitude of the driver's acceleration error [-]."""
    max_jerk: float = 3.0
    """EIDM jerkmax: largest change of acceleration per second [m/s³]."""
    acceleration_exponent: float = 4.0
    """δ of EIDM and IDM (the paper's 4) [-]."""
    dawdling: float = 0.5
    """Krauss sigma: driver imperfection 0..1, used only with the Krauss model [-]."""
    emergency_decel: float = 9.0
    """emergencyDecel: the hardest braking SUMO allows a driver when safety needs it [m/s²]."""
    vehicle_max_speed: float = 50.0
    """maxSpeed, the vehicle's top speed; the driver's own limit is desiredMaxSpeed = v_des [m/s]."""
    lane_change_model: str = 'LC2013'
    """laneChangeModel of every vType."""
    assertiveness: ParameterRange = ParameterRange(aggressive=2.0, timid=1.0)
    """lcAssertive (the accepted gap is divided by it) at the politeness draw's extremes [-]."""
    ballistic: bool = True
    """--step-method.ballistic: x += (v + v')Δt/2, the paper's x += vΔt + aΔt²/2."""

    def validate(self, sim: SimConfig | None = None) -> 'SumoConfig':
        """Raise ConfigError for a model SUMO lacks or a value it would reject; return self."""
        if self.car_following_model not in CAR_FOLLOWING_MODELS:
            raise ConfigError(f'sumo.car_following_model: {self.car_following_model!r} is not one of '
                              f'{", ".join(CAR_FOLLOWING_MODELS)}')
        if self.lane_change_model not in LANE_CHANGE_MODELS:
            raise ConfigError(f'sumo.lane_change_model: {self.lane_change_model!r} is not one of '
                              f'{", ".join(LANE_CHANGE_MODELS)}')
        for name in ('look_ahead_time', 'driving_error_persistence', 'estimation_error_persistence',
                     'max_jerk', 'emergency_decel', 'vehicle_max_speed', 'acceleration_exponent'):
            _check(self, name, low=0.0, strict=True)
        for name in ('reaction_time', 'leader_speed_error', 'gap_error', 'driving_error'):
            _check(self, name, low=0.0)
        for name in ('coolness', 'dawdling'):
            _check(self, name, low=0.0, high=1.0)
        if not (self.assertiveness.low > 0.0 and math.isfinite(self.assertiveness.high)):
            raise ConfigError('sumo.assertiveness: lcAssertive must be positive and finite')
        if sim is not None:
            if self.vehicle_max_speed < sim.drivers.desired_speed.high:
                raise ConfigError('sumo.vehicle_max_speed: must be at least the highest desired speed '
                                  f'({sim.drivers.desired_speed.high} m/s)')
            if self.emergency_decel < sim.drivers.max_decel.high:
                raise ConfigError('sumo.emergency_decel: must be at least the highest b_max '
                                  f'({sim.drivers.max_decel.high} m/s²)')
        return self

    def to_dict(self) -> dict[str, Any]:
        """Nested plain-data form, for metadata."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> 'SumoConfig':
        """Build a config from plain data (as to_dict writes it); unknown keys raise ConfigError."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f'unknown SUMO configuration key(s) {", ".join(map(repr, unknown))}; '
                              f'known: {", ".join(sorted(known))}')
        values = dict(data)
        if isinstance(values.get('assertiveness'), Mapping):
            values['assertiveness'] = ParameterRange(**values['assertiveness'])
        return cls(**values).validate()


def _check(config: SumoConfig, name: str, low: float, high: float = math.inf, strict: bool = False) -> None:
    value = getattr(config, name)
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
          and (value > low if strict else value >= low) and value <= high)
    if not ok:
        bound = f'{">" if strict else ">="} {low}' + (f' and <= {high}' if math.isfinite(high) else '')
        raise ConfigError(f'sumo.{name}: must be a number {bound}, got {value!r}')
