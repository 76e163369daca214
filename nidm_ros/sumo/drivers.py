"""
Drivers in SUMO: one vType per driver, from the parameters the built-in world draws from ψ.

The draws are the built-in world's own (`nidm_ros.sim.episodes.spawn`, which calls
`spawn_episode` and `sample_driver_parameters`); this module only translates them:

| built-in driver (Drivers) | SUMO vType attribute |
|---|---|
| v_des, desired_speed | desiredMaxSpeed (speedFactor 1, speedDev 0; maxSpeed is the car's top speed) |
| T, time_headway | tau |
| d_min, min_gap | minGap (bumper to bumper, as in the built-in world) |
| a_max, max_accel | accel |
| b_max, max_decel | decel (and apparentDecel) |
| C, politeness | lcCooperative = C; lcAssertive from the same draw's ψ̃ over SumoConfig.assertiveness |
| length | length (width: the built-in footprint width) |

b_safe and a_th are MOBIL's and have no LC2013 counterpart: they stay in the log's drivers (ψ is
recorded) but do not act in SUMO. The rest of each vType (the car-following model and its
imperfections) is common to all drivers and comes from SumoConfig.
"""

from __future__ import annotations

from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np
from numpy.typing import NDArray

from nidm_ros.sim.config import DriverConfig, SimConfig
from nidm_ros.sim.drivers import Drivers
from nidm_ros.sim.world import VEHICLE_WIDTH
from nidm_ros.sumo.config import SumoConfig
from nidm_ros.sumo.net import MAIN_VCLASS, RAMP_VCLASS, RampNetwork

COLLISION_MIN_GAP_FACTOR = 0.0
"""SUMO reports a collision below this share of minGap: 0 makes it bumper contact, as the footprints."""


def vehicle_id(slot: int) -> str:
    """SUMO id of the vehicle in a slot of the episode's arrays."""
    return f'v{slot}'


def type_id(slot: int) -> str:
    """SUMO id of the vType of the driver in a slot."""
    return f'driver{slot}'


def politeness_share(politeness: NDArray[np.float64], config: DriverConfig) -> NDArray[np.float64]:
    """
    ψ̃ of the politeness draw: 0 at the timid end of its range, 1 at the aggressive end.

    :param politeness: C per driver [-].
    :param config: the ranges the built-in world draws from.
    """
    span = config.politeness.aggressive - config.politeness.timid
    if span == 0.0:
        return np.zeros_like(np.asarray(politeness, dtype=np.float64))
    return np.clip((np.asarray(politeness, dtype=np.float64) - config.politeness.timid) / span, 0.0, 1.0)


def vehicle_type(drivers: Drivers, row: int, slot: int, sim: SimConfig, sumo: SumoConfig) -> dict[str, Any]:
    """
    Return the vType attributes of one driver.

    :param drivers: the drawn drivers, arrays (episodes, vehicles).
    :param row: the episode's row in drivers.
    :param slot: the vehicle's slot.
    :return: attribute name -> value.
    """
    def p(name: str) -> float:
        return float(getattr(drivers, name)[row, slot])

    share = float(politeness_share(np.asarray(p('politeness')), sim.drivers))
    attributes: dict[str, Any] = {
        'id': type_id(slot),
        'vClass': RAMP_VCLASS if drivers.starts_on_ramp[row, slot] else MAIN_VCLASS,
        'carFollowModel': sumo.car_following_model,
        'laneChangeModel': sumo.lane_change_model,
        'length': p('length'), 'width': VEHICLE_WIDTH,
        'desiredMaxSpeed': p('desired_speed'), 'maxSpeed': sumo.vehicle_max_speed,
        'speedFactor': 1.0, 'speedDev': 0.0,
        'tau': p('time_headway'), 'minGap': p('min_gap'),
        'accel': p('max_accel'), 'decel': p('max_decel'), 'apparentDecel': p('max_decel'),
        'emergencyDecel': sumo.emergency_decel,
        'collisionMinGapFactor': COLLISION_MIN_GAP_FACTOR,
        'lcCooperative': p('politeness'),
        'lcAssertive': sumo.assertiveness.timid + share * (sumo.assertiveness.aggressive - sumo.assertiveness.timid),
    }
    if sumo.car_following_model == 'EIDM':
        attributes.update(
            treaction=sumo.reaction_time, tpreview=sumo.look_ahead_time, tPersDrive=sumo.driving_error_persistence,
            tPersEstimate=sumo.estimation_error_persistence, ccoolness=sumo.coolness,
            sigmaleader=sumo.leader_speed_error, sigmagap=sumo.gap_error, sigmaerror=sumo.driving_error,
            jerkmax=sumo.max_jerk, delta=sumo.acceleration_exponent)
    elif sumo.car_following_model == 'Krauss':
        attributes.update(sigma=sumo.dawdling)
    else:  # SUMO's IDM, deterministic
        attributes.update(delta=sumo.acceleration_exponent, sigma=0.0)
    return attributes


def routes_xml(position: NDArray[np.float64], speed: NDArray[np.float64], drivers: Drivers, row: int,
               network: RampNetwork, sim: SimConfig, sumo: SumoConfig) -> str:
    """
    Return the route file of one episode: a vType and a vehicle per driver, all departing at t = 0.

    A vehicle departs where the built-in world spawned it (SUMO's position is the front bumper)
    with insertion checks off, so that SUMO places it exactly there. Its departSpeed is capped at
    its desired speed, which SUMO requires; the world restores the spawned speed right after
    insertion.

    :param position: (episodes, vehicles) spawned centres [m].
    :param speed: (episodes, vehicles) spawned speeds [m/s].
    """
    lines = ['<routes>']
    for found in np.nonzero(drivers.exists[row])[0]:
        slot = int(found)
        lines.append('    <vType ' + _attributes(vehicle_type(drivers, row, slot, sim, sumo)) + '/>')
        on_ramp = bool(drivers.starts_on_ramp[row, slot])
        front = float(position[row, slot] + 0.5 * drivers.length[row, slot])
        route, depart_pos, depart_lane = network.placement(front, on_ramp)
        depart_speed = min(float(speed[row, slot]), float(drivers.desired_speed[row, slot]))
        vehicle = {'id': vehicle_id(slot), 'type': type_id(slot), 'depart': 0.0, 'departPos': depart_pos,
                   'departLane': depart_lane, 'departSpeed': depart_speed, 'insertionChecks': 'none'}
        lines.append(f'    <vehicle {_attributes(vehicle)}><route edges="{" ".join(route)}"/></vehicle>')
    lines.append('</routes>')
    return '\n'.join(lines) + '\n'


def _attributes(values: dict[str, Any]) -> str:
    # repr keeps every digit of a float, so the vType holds the drawn value exactly
    return ' '.join(f'{k}={quoteattr(repr(v) if isinstance(v, float) else str(v))}' for k, v in values.items())
