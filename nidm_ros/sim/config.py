"""
Configuration of the ramp-merge world: road, drivers and scenario, as frozen dataclasses.

Every default lives here. The CLI (`nidm simulate --set road.ramp_end=320`) and the ROS
parameters of the simulator node are derived from these fields, so no second list of names
exists anywhere. Each section validates itself on construction (nidm_ros.configuration).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import math
from typing import Any, Mapping

from nidm_ros.configuration import ConfigError, from_mapping, parse_override, Validated, with_overrides

MAIN_LANE = 0
"""Lane index of the main road."""
RAMP_LANE = 1
"""Lane index of the on-ramp."""


@dataclass(frozen=True)
class RoadConfig(Validated):
    """Geometry of the ramp-merge road and the simulation clock."""

    main_length: float = 500.0
    """Length of the simulated main road [m]; vehicles keep driving past its end."""
    ramp_start: float = 200.0
    """Longitudinal position where the on-ramp's merge section starts [m]."""
    ramp_end: float = 300.0
    """Hard end of the on-ramp [m]; a ramp vehicle that has not merged stops before it."""
    lane_width: float = 3.75
    """Width of each lane [m]."""
    dt: float = 0.1
    """Simulation step Δt [s] (10 Hz)."""

    @property
    def ramp_center(self) -> float:
        """Lateral position of the on-ramp's centre line [m]."""
        return 0.5 * self.lane_width

    @property
    def main_center(self) -> float:
        """Lateral position of the main lane's centre line [m]."""
        return 1.5 * self.lane_width

    @property
    def lane_boundary(self) -> float:
        """Lateral position of the line between ramp and main lane [m]."""
        return self.lane_width

    def validate(self) -> 'RoadConfig':
        """Raise ConfigError if the road is not physically meaningful."""
        _positive(self, 'main_length', 'lane_width', 'dt')
        if not 0.0 <= self.ramp_start < self.ramp_end <= self.main_length:
            raise ConfigError(
                'road: need 0 <= ramp_start < ramp_end <= main_length, got '
                f'{self.ramp_start}, {self.ramp_end}, {self.main_length}')
        return self


@dataclass(frozen=True)
class ParameterRange:
    """The values of one driver parameter for the most aggressive and the most timid driver."""

    aggressive: float
    """λ_agg: value at aggressiveness ψ̃ = 1."""
    timid: float
    """λ_tim: value at aggressiveness ψ̃ = 0."""

    @property
    def low(self) -> float:
        """Smaller end of the range."""
        return min(self.aggressive, self.timid)

    @property
    def high(self) -> float:
        """Larger end of the range."""
        return max(self.aggressive, self.timid)


@dataclass(frozen=True)
class DriverConfig(Validated):
    """How driver parameters follow from aggressiveness ψ (the paper's Table I)."""

    precision: float = 15.0
    """Beta precision φ: each parameter's ψ̃ ~ Beta(φψ, φ(1−ψ))."""
    aggressiveness_low: float = 0.0
    """Lower end of ψ ~ U(low, high)."""
    aggressiveness_high: float = 1.0
    """Upper end of ψ ~ U(low, high)."""
    desired_speed: ParameterRange = ParameterRange(25.0, 15.0)
    """v_des [m/s]."""
    time_headway: ParameterRange = ParameterRange(0.5, 2.0)
    """T_des [s]."""
    min_gap: ParameterRange = ParameterRange(1.0, 5.0)
    """d_min, bumper to bumper [m]."""
    max_accel: ParameterRange = ParameterRange(4.0, 2.0)
    """a_max [m/s²]."""
    max_decel: ParameterRange = ParameterRange(4.0, 2.0)
    """b_max, the comfortable deceleration (positive) [m/s²]."""
    safe_braking: ParameterRange = ParameterRange(-5.0, -3.0)
    """b_safe, MOBIL's safety limit and the emergency-yield threshold (negative) [m/s²]."""
    accel_threshold: ParameterRange = ParameterRange(0.0, 0.2)
    """a_th, MOBIL's incentive threshold [m/s²]."""
    politeness: ParameterRange = ParameterRange(0.0, 1.0)
    """C, MOBIL's politeness and C-IDM's cooperation factor [-]."""

    def validate(self) -> 'DriverConfig':
        """Raise ConfigError for a precision or ψ range that cannot be sampled."""
        _positive(self, 'precision')
        if not 0.0 <= self.aggressiveness_low <= self.aggressiveness_high <= 1.0:
            raise ConfigError('drivers: need 0 <= aggressiveness_low <= aggressiveness_high <= 1')
        for name in DRIVER_PARAMETERS:
            rng = getattr(self, name)
            if not (math.isfinite(rng.aggressive) and math.isfinite(rng.timid)):
                raise ConfigError(f'drivers.{name}: range must be finite')
        for name in ('desired_speed', 'time_headway', 'max_accel', 'max_decel'):
            if getattr(self, name).low <= 0.0:
                raise ConfigError(f'drivers.{name}: range must be positive')
        if self.min_gap.low < 0.0:
            raise ConfigError('drivers.min_gap: range must be non-negative')
        if self.safe_braking.high >= 0.0:
            raise ConfigError('drivers.safe_braking: range must be negative')
        return self


DRIVER_PARAMETERS = ('desired_speed', 'time_headway', 'min_gap', 'max_accel', 'max_decel',
                     'politeness', 'safe_braking', 'accel_threshold')
"""Driver parameters in the order they are drawn; the first five are θ_IDM."""
IDM_PARAMETERS = DRIVER_PARAMETERS[:5]
"""θ_IDM = (v_des, T_des, d_min, a_max, b_max), the parameters NIDM estimates."""


@dataclass(frozen=True)
class ScenarioConfig(Validated):
    """Who is on the road at the start of an episode, and for how long it runs."""

    vehicle_counts: tuple[int, ...] = (4, 5, 6, 7)
    """N, the total number of vehicles, drawn uniformly from these values per episode."""
    ramp_vehicles: int = 1
    """Number of vehicles that start on the on-ramp (the rest start on the main road)."""
    vehicle_length: float = 5.0
    """Length of every vehicle [m]; IDM gaps are bumper to bumper."""
    lead_position: float = 250.0
    """Start position of the first main-road vehicle (the lead, never predicted) [m]."""
    initial_speed_low: float = 10.0
    """Initial speed ~ U(low, low + span·ψ) [m/s]."""
    initial_speed_span: float = 15.0
    """See initial_speed_low [m/s]."""
    spawn_pushback: float = 10.0
    """A vehicle spawned too close to its leader is moved back by this much, repeatedly [m]."""
    ramp_spawn_low: float = 150.0
    """Ramp vehicles start at x ~ U(low, high) on the ramp's approach [m]."""
    ramp_spawn_high: float = 200.0
    """See ramp_spawn_low [m]."""
    ramp_spacing: float = 25.0
    """Distance between consecutive ramp vehicles when there are several [m]."""
    lateral_speed: float = 0.75
    """Lateral speed of a merging vehicle [m/s]; a full merge takes lane_width / lateral_speed."""
    steps: int = 200
    """Number of 0.1 s steps per episode."""

    @property
    def max_vehicles(self) -> int:
        """Largest N: the vehicle axis of every batched array has this length."""
        return max(self.vehicle_counts)

    def validate(self) -> 'ScenarioConfig':
        """Raise ConfigError for counts or lengths that make no episode."""
        if not self.vehicle_counts:
            raise ConfigError('scenario.vehicle_counts: must name at least one count')
        for n in self.vehicle_counts:
            if not isinstance(n, int) or isinstance(n, bool) or n <= 0:
                raise ConfigError(f'scenario.vehicle_counts: N must be a positive integer, got {n!r}')
        if not isinstance(self.ramp_vehicles, int) or self.ramp_vehicles < 0:
            raise ConfigError('scenario.ramp_vehicles: must be a non-negative integer')
        if min(self.vehicle_counts) <= self.ramp_vehicles:
            raise ConfigError('scenario: every N in vehicle_counts must exceed ramp_vehicles '
                              '(at least one vehicle on the main road)')
        _positive(self, 'vehicle_length', 'lateral_speed', 'initial_speed_span', 'spawn_pushback')
        if self.initial_speed_low < 0.0:
            raise ConfigError('scenario.initial_speed_low: must be non-negative')
        if not isinstance(self.steps, int) or self.steps <= 0:
            raise ConfigError('scenario.steps: must be a positive integer')
        if self.ramp_spawn_low > self.ramp_spawn_high:
            raise ConfigError('scenario: ramp_spawn_low must not exceed ramp_spawn_high')
        if self.ramp_spacing < self.vehicle_length:
            raise ConfigError('scenario.ramp_spacing: must be at least vehicle_length')
        return self


@dataclass(frozen=True)
class VehicleConfig(Validated):
    """Physical limits that every vehicle obeys, whoever drives it (the simulator, a model or a script)."""

    braking_limit: float = 9.0
    """Largest deceleration a vehicle can apply, positive [m/s²] (SUMO's emergencyDecel). A demand
    beyond it is clipped, so a car that cannot stop in time collides."""
    width: float = 2.0
    """Footprint width of every vehicle, for the collision check [m]."""

    def validate(self) -> 'VehicleConfig':
        """Raise ConfigError for limits that are not physical."""
        _positive(self, 'braking_limit', 'width')
        return self


@dataclass(frozen=True)
class SimConfig(Validated):
    """The whole world: road, drivers, scenario and the vehicles' physical limits."""

    road: RoadConfig = field(default_factory=RoadConfig)
    drivers: DriverConfig = field(default_factory=DriverConfig)
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    vehicles: VehicleConfig = field(default_factory=VehicleConfig)

    def validate(self) -> 'SimConfig':
        """Check what involves several sections (each section checked itself); return self so calls chain."""
        sc, road = self.scenario, self.road
        if sc.ramp_vehicles and sc.ramp_spawn_high + sc.vehicle_length / 2 >= road.ramp_end:
            raise ConfigError('scenario.ramp_spawn_high: ramp vehicles must start before road.ramp_end')
        if sc.lead_position <= 0.0:
            raise ConfigError('scenario.lead_position: must be positive')
        return self

    def to_dict(self) -> dict[str, Any]:
        """Nested plain-data form, for metadata and JSON."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> 'SimConfig':
        """Build a config from nested plain data; unknown keys raise ConfigError."""
        return from_mapping(cls, data)


def _positive(obj: Any, *names: str) -> None:
    sections = {f.type if isinstance(f.type, str) else f.type.__name__: f.name for f in dataclasses.fields(SimConfig)}
    section = sections.get(type(obj).__name__, type(obj).__name__)
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ConfigError(f'{section}.{name}: must be a positive number, got {value!r}')


__all__ = ['ConfigError', 'DRIVER_PARAMETERS', 'DriverConfig', 'IDM_PARAMETERS', 'MAIN_LANE', 'ParameterRange',
           'RAMP_LANE', 'RoadConfig', 'ScenarioConfig', 'SimConfig', 'VehicleConfig', 'parse_override',
           'with_overrides']
