"""
The predictor's input: a scene of observed vehicles and the planner's merge plan (no rclpy).

Also the physical limits of both, and the checks that refuse what lies outside them, each with a
`Reason`.

`ScenePredictor.update` (nidm_ros.prediction.service) keeps the vehicles `accepted_vehicles`
accepts; the predictor node checks each plan with `check_plan` and the predictor with
`plan_problem` against the scene it predicts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np
from numpy.typing import NDArray

from nidm_ros.sim.config import MAIN_LANE, RAMP_LANE
from nidm_ros.sim.world import KEEP_LANE, MERGED, MERGING, VEHICLE_WIDTH

# Physically possible input, in the road frame (x along the main road, y across it). Anything
# outside is refused with a reason: such values are sensor or unit errors, and beyond them the
# float32 fields of a prediction could not even hold the result.
MAX_SPEED = 100.0
"""Highest longitudinal speed of a vehicle or a plan [m/s] (360 km/h)."""
MAX_ABS_ACCEL = 50.0
"""Largest |acceleration| of a vehicle [m/s²] (about 5 g)."""
MAX_ABS_POSITION = 1.0e5
"""Largest |x| of a vehicle or plan point [m]: 100 km from the road frame's origin."""
MAX_ABS_LATERAL = 100.0
"""Largest |y| of a vehicle or plan point [m]: the road is two 3.75 m lanes wide."""
MAX_ABS_LATERAL_SPEED = 20.0
"""Largest |lateral speed| of a vehicle [m/s]."""
MAX_LENGTH = 30.0
"""Longest vehicle [m] (a truck with trailer is about 25 m)."""
MAX_WIDTH = 5.0
"""Widest vehicle [m]."""
MAX_PLAN_DURATION = 600.0
"""Longest time_from_start of a plan point [s]."""
MAX_PLAN_LEAD = 1.0
"""A plan may start at most this long after the scene it is used for [s] (clock offsets); a plan
whose last point is before the scene has ended and is not used."""


class Reason(str):
    """
    Why an input was refused (or histories were reset).

    The text, and its kind (the text without its numbers, e.g. 'speed above its limit'), which
    /diagnostics counts by.
    """

    kind: str

    def __new__(cls, kind: str, text: str) -> 'Reason':
        reason = super().__new__(cls, text)
        reason.kind = kind
        return reason


@dataclass(frozen=True)
class VehicleObservation:
    """One vehicle of a scene, SI units (the fields of nidm_msgs/VehicleState)."""

    id: int  # noqa: A003 - named as nidm_msgs/VehicleState's field (ruff allows a dataclass field)
    """>= 0, never reused for another vehicle."""
    lane: int
    position: float
    """x [m]."""
    lateral: float
    """y [m]."""
    speed: float
    """Longitudinal speed [m/s]."""
    accel: float
    """Acceleration applied over the last step [m/s²]."""
    length: float
    """[m]."""
    merge_state: int
    lateral_speed: float = 0.0
    """[m/s], positive towards the main lane."""
    width: float = VEHICLE_WIDTH
    """[m]."""


@dataclass(frozen=True)
class Scene:
    """A snapshot of the traffic (nidm_msgs/TrafficScene)."""

    stamp: float
    """Time of the snapshot [s]."""
    episode: int
    """A change resets the histories (messages carry none: 0)."""
    step: int
    """Scene count, seeds the prediction (from a message: stamp / step_duration)."""
    step_duration: float
    """Time between scenes [s]."""
    vehicles: tuple[VehicleObservation, ...]


@dataclass(frozen=True)
class MergePlan:
    """The planner's candidate trajectory of the merging vehicle (nidm_msgs/MergePlan)."""

    vehicle_id: int
    stamp: float
    time_from_start: NDArray[np.float64]
    position: NDArray[np.float64]
    speed: NDArray[np.float64]
    lateral: NDArray[np.float64]


@dataclass
class InputReport:
    """What `update` did with a scene."""

    accepted: int = 0
    rejected: dict[int, str] = field(default_factory=dict)
    """Vehicle id -> reason, for every vehicle left out."""
    reset: str = ''
    """Why the histories were reset ('' if they were not)."""


VEHICLE_LIMITS = (('position', -MAX_ABS_POSITION, MAX_ABS_POSITION, 'm'),
                  ('lateral', -MAX_ABS_LATERAL, MAX_ABS_LATERAL, 'm'),
                  ('speed', 0.0, MAX_SPEED, 'm/s'),
                  ('lateral_speed', -MAX_ABS_LATERAL_SPEED, MAX_ABS_LATERAL_SPEED, 'm/s'),
                  ('accel', -MAX_ABS_ACCEL, MAX_ABS_ACCEL, 'm/s²'),
                  ('length', 0.0, MAX_LENGTH, 'm'),
                  ('width', 0.0, MAX_WIDTH, 'm'))
"""(field, lowest, highest, unit) of every number of a VehicleObservation; length and width must
also be above 0."""


def vehicle_problem(v: VehicleObservation) -> str:
    """'' if a vehicle observation is usable, else why not (the first problem found)."""
    if v.id < 0:
        return Reason('negative id', f'negative id {v.id} (ids are >= 0; -1 means no vehicle)')
    values = [(name, getattr(v, name), low, high, unit) for name, low, high, unit in VEHICLE_LIMITS]
    for name, value, _, _, _ in values:
        if not math.isfinite(value):
            return Reason(f'non-finite {name}', f'non-finite {name}')
    for name, value, low, high, unit in values:
        if name in ('length', 'width') and value <= 0.0:
            return Reason(f'non-positive {name}', f'non-positive {name} {value:.3g} {unit}')
        if value < low:
            return Reason(f'{name} below its limit', f'negative {name} {value:.3g} {unit}' if low == 0.0 else
                          f'{name} {value:.3g} {unit} below {low:g} {unit}')
        if value > high:
            return Reason(f'{name} above its limit', f'{name} {value:.3g} {unit} above {high:g} {unit}')
    if v.lane not in (MAIN_LANE, RAMP_LANE):
        return Reason('unknown lane', f'unknown lane {v.lane}')
    if v.merge_state not in (KEEP_LANE, MERGING, MERGED):
        return Reason('unknown merge state', f'unknown merge state {v.merge_state}')
    return ''


def check_plan(plan: MergePlan) -> str:
    """
    Return '' if a plan is usable in itself, else why not.

    Why not: lengths differ, times not increasing or out of 0..MAX_PLAN_DURATION, values non-finite
    or outside the limits of a vehicle. (ScenePredictor.plan_problem also checks it against the scene.)
    """
    n = len(plan.time_from_start)
    if n == 0:
        return Reason('empty plan', 'empty plan')
    if plan.vehicle_id < 0:
        return Reason('negative id', f'plan for negative id {plan.vehicle_id}')
    if len(plan.position) != n or len(plan.speed) != n or (len(plan.lateral) not in (0, n)):
        return Reason('array lengths', 'plan arrays differ in length')
    if not (math.isfinite(plan.stamp) and np.all(np.isfinite(plan.time_from_start))
            and np.all(np.isfinite(plan.position)) and np.all(np.isfinite(plan.speed))
            and np.all(np.isfinite(plan.lateral))):
        return Reason('non-finite plan', 'plan has non-finite values')
    if np.any(np.diff(plan.time_from_start) <= 0.0):
        return Reason('times not increasing', 'plan times are not strictly increasing')
    if plan.time_from_start[0] < 0.0 or plan.time_from_start[-1] > MAX_PLAN_DURATION:
        return Reason('times out of range', f'plan times outside 0 to {MAX_PLAN_DURATION:g} s')
    if np.any(plan.speed < 0.0):
        return Reason('negative speeds', 'plan has negative speeds')
    for name, values, top, unit in (('speeds', plan.speed, MAX_SPEED, 'm/s'),
                                    ('positions', np.abs(plan.position), MAX_ABS_POSITION, 'm'),
                                    ('lateral positions', np.abs(plan.lateral), MAX_ABS_LATERAL, 'm')):
        if values.size and float(np.max(values)) > top:
            return Reason(f'plan {name} beyond its limit', f'plan {name} beyond {top:g} {unit}')
    return ''


def accepted_vehicles(vehicles: tuple[VehicleObservation, ...], report: InputReport, max_vehicles: int,
                      ramp_end: float) -> list[VehicleObservation]:
    """
    Return the vehicles of a scene that can be used.

    Each refused one goes into `report.rejected` with its reason (a duplicate id,
    `vehicle_problem`), and beyond `max_vehicles` those farthest from the ramp's end x `ramp_end`
    [m] are refused.
    """
    counts: dict[int, int] = {}
    for v in vehicles:
        counts[v.id] = counts.get(v.id, 0) + 1
    valid = []
    for v in vehicles:
        reason = Reason('duplicate id', 'duplicate id') if counts[v.id] > 1 else vehicle_problem(v)
        if reason:
            report.rejected[v.id] = reason
        else:
            valid.append(v)
    if len(valid) > max_vehicles:
        valid.sort(key=lambda v: abs(v.position - ramp_end))
        for v in valid[max_vehicles:]:
            report.rejected[v.id] = Reason('too many vehicles', f'more than {max_vehicles} vehicles in the scene')
        valid = valid[:max_vehicles]
    return valid


def plan_problem(plan: MergePlan, scene: Scene | None, vehicle_ids: set[int]) -> str:
    """
    Return '' if a plan (already passing check_plan) can condition the prediction of a scene.

    The scene (None: no scene yet) has accepted vehicles with `vehicle_ids`. Else say why not: its
    vehicle is not among them, it ended before the scene (stale), or it starts more than
    MAX_PLAN_LEAD after it.
    """
    if scene is None:
        return Reason('no scene', 'no scene yet')
    if plan.vehicle_id not in vehicle_ids:
        return Reason('unknown vehicle', f'plan for vehicle {plan.vehicle_id}, which is not in the scene')
    end = plan.stamp + float(plan.time_from_start[-1])
    if end < scene.stamp:
        return Reason('stale plan', f'stale plan: it ended {scene.stamp - end:.1f} s before the scene')
    if plan.stamp + float(plan.time_from_start[0]) > scene.stamp + MAX_PLAN_LEAD:
        return Reason('plan too early',
                      f'plan starts {plan.stamp + float(plan.time_from_start[0]) - scene.stamp:.1f} s after the scene')
    return ''


__all__ = ['InputReport', 'MAX_ABS_ACCEL', 'MAX_ABS_LATERAL', 'MAX_ABS_LATERAL_SPEED', 'MAX_ABS_POSITION', 'MAX_LENGTH',
           'MAX_PLAN_DURATION', 'MAX_PLAN_LEAD', 'MAX_SPEED', 'MAX_WIDTH', 'MergePlan', 'Reason', 'Scene',
           'VEHICLE_LIMITS', 'VehicleObservation', 'accepted_vehicles', 'check_plan', 'plan_problem',
           'vehicle_problem']
