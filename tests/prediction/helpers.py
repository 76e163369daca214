"""Hand-made scenes for the prediction tests: vehicles placed explicitly, and a simple traffic."""

from __future__ import annotations

from nidm_ros.prediction.scene import Scene, VehicleObservation


def vehicle(vehicle_id, position, speed=15.0, lane=0, lateral=5.625, accel=0.0, merge_state=0, length=5.0):
    """One observed vehicle, on the main road unless told otherwise."""
    return VehicleObservation(id=vehicle_id, lane=lane, position=position, lateral=lateral, speed=speed, accel=accel,
                              length=length, merge_state=merge_state)


def scene(step, vehicles, episode=0, stamp=None):
    """Return a scene at 10 Hz."""
    return Scene(stamp=0.1 * step if stamp is None else stamp, episode=episode, step=step, step_duration=0.1,
                 vehicles=tuple(vehicles))


def traffic(step):
    """Three main-road cars at 15 m/s and a standing on-ramp car (id 7), `step` steps in."""
    return [vehicle(1, 300.0 + 1.5 * step), vehicle(2, 260.0 + 1.5 * step), vehicle(3, 220.0 + 1.5 * step),
            vehicle(7, 240.0, speed=0.0, lane=1, lateral=1.875)]


def simulated_scenes(vehicles, count, seed=0):
    """`count` scenes of one simulated episode of `vehicles` vehicles (the last one on the ramp), at 10 Hz."""
    import numpy as np

    from nidm_ros.sim import SimConfig, spawn
    from nidm_ros.sim import step as world_step
    from nidm_ros.sim.config import with_overrides

    config = with_overrides(SimConfig(), {'scenario.vehicle_counts': [vehicles], 'scenario.steps': 200})
    state, drivers = spawn(config, seed, [0])
    previous, scenes = np.zeros_like(state.position), []
    for t in range(count):
        cars = [VehicleObservation(id=i + 1, lane=int(state.lane[0, i]), position=float(state.position[0, i]),
                                   lateral=float(state.lateral[0, i]), speed=float(state.speed[0, i]),
                                   accel=float(previous[0, i]), length=float(drivers.length[0, i]),
                                   merge_state=int(state.merge_state[0, i])) for i in range(vehicles)]
        scenes.append(scene(t, cars))
        state, record = world_step(state, drivers, config)
        previous = record.accel
    return scenes
