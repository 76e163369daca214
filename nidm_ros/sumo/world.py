"""
The SUMO world, one episode at a time: spawn, read the traffic as a TrafficState, command, step.

`SumoEpisode` runs one episode in this process's libsumo simulation (libsumo holds one
simulation per process; episodes reuse it with `load`). Each `step` reads nothing but SUMO:

- position x: the front bumper SUMO reports, moved back by half the length (the road runs
  along +x, `RampNetwork.check`), speed v, lateral y: SUMO's own, which moves gradually during
  a lane change (`--lanechange.duration` = lane_width / scenario.lateral_speed, the built-in
  world's merge time);
- lane: RAMP_LANE on the ramp and the acceleration lane, MAIN_LANE elsewhere (SUMO moves the
  vehicle to the target lane when its centre crosses the lane line);
- merge state: KEEP_LANE until the lateral position leaves the ramp's centre, MERGING while it
  moves, MERGED at the main lane's centre;
- collisions: SUMO's own (contact, collisionMinGapFactor 0) or overlapping footprints
  (`nidm_ros.sim.world.footprints_overlap`).

Leader and merger follow the built-in world's definitions (`find_neighbours` on the state).
The attention label, used by the attention-recovery metric, is SUMO's interaction: a main-road
driver attends to its merger while it is the merger's target-lane follower (the main-lane
vehicle right behind it) and the merger engages it, that is, while LC2013 reports the merger's
left change blocked by that follower (LC2013 then asks the follower to slow down, by an amount
that grows with its lcCooperative) or while the merger moves into its lane (SUMO's car
following then treats the merger, which occupies both lanes, as a leader). It says that the
driver is asked to yield or must follow the merger, not that it chose to.

Vehicles named in a `step(accel)` command are driven by the caller: SUMO's speed mode is 0 for
them (no safe-speed, acceleration or deceleration checks), so the commanded acceleration is
applied exactly (x += vΔt + aΔt²/2, v += aΔt, stopping instead of reversing) and a model's crash
is a crash.
"""

from __future__ import annotations

import atexit
import dataclasses
from dataclasses import dataclass
import os
import shutil
import tempfile

import numpy as np
from numpy.typing import NDArray

from nidm_ros.sim.config import MAIN_LANE, RAMP_LANE, SimConfig
from nidm_ros.sim.drivers import Drivers
from nidm_ros.sim.episodes import spawn
from nidm_ros.sim.world import (
    find_neighbours,
    footprints_overlap,
    KEEP_LANE,
    MERGED,
    MERGING,
    Neighbours,
    NO_VEHICLE,
    StepRecord,
    TrafficState,
)
from nidm_ros.sumo.config import SumoConfig, SumoError
from nidm_ros.sumo.drivers import routes_xml, vehicle_id
from nidm_ros.sumo.net import RampNetwork, sumo_home

SUMO_SEED_STREAM = 1
"""Episode k of seed s seeds SUMO's generator from SeedSequence([s, k, SUMO_SEED_STREAM])."""
LATERAL_TOLERANCE = 1e-3
"""How far from a lane's centre a vehicle may be and still count as on it [m]."""
CONTROLLED_SPEED_MODE = 0
"""SUMO speed mode of a commanded vehicle: every check off."""
LCA_LEFT, LCA_BLOCKED_BY_LEFT_FOLLOWER = 2, 1024
"""Bits of SUMO's lane-change state (traci.constants): wants left; blocked by the left follower."""


def sumo_options(sim: SimConfig, sumo: SumoConfig, network: RampNetwork, routes: str, seed: int) -> list[str]:
    """
    Return the command line of one episode's SUMO run (without the program name).

    :param routes: the episode's route file.
    :param seed: SUMO's random seed.
    """
    return [
        '--net-file', str(network.path), '--route-files', routes,
        '--step-length', repr(float(sim.road.dt)),
        '--step-method.ballistic', 'true' if sumo.ballistic else 'false',
        '--lanechange.duration', repr(sim.road.lane_width / sim.scenario.lateral_speed),
        '--collision.action', 'warn',
        '--time-to-teleport', '-1', '--seed', str(seed),
        '--no-step-log', 'true', '--no-warnings', 'true', '--duration-log.disable', 'true',
        '--xml-validation', 'never', '--precision', '6',
    ]


def sumo_seed(seed: int, index: int) -> int:
    """Return SUMO's random seed for episode index of a seed (independent of the spawn's stream)."""
    return int(np.random.SeedSequence([int(seed), int(index), SUMO_SEED_STREAM]).generate_state(1)[0] >> 1)


class _Simulation:
    """This process's libsumo simulation: started once, loaded anew for every episode."""

    running = False
    busy = False
    folder: str | None = None

    @classmethod
    def load(cls, options: list[str]) -> None:
        import libsumo
        try:
            if cls.running:
                libsumo.load(options)
            else:
                libsumo.start([str(sumo_home() / 'bin' / 'sumo'), *options])
                cls.running = True
                atexit.register(cls.close)
        except (libsumo.TraCIException, libsumo.FatalTraCIError) as error:
            cls.failed()
            raise SumoError(f'SUMO refused the episode: {error}') from None

    @classmethod
    def step(cls, where: str) -> None:
        import libsumo
        try:
            libsumo.simulationStep()
        except (libsumo.TraCIException, libsumo.FatalTraCIError) as error:
            cls.failed()
            raise SumoError(f'SUMO failed {where}: {error}') from None

    @classmethod
    def failed(cls) -> None:
        """Forget a simulation that SUMO may have ended; the next episode starts a new one."""
        import libsumo
        if cls.running:
            try:
                libsumo.close()
            except Exception:  # it may be gone already
                pass
        cls.running = False

    @classmethod
    def route_file(cls) -> str:
        if cls.folder is None:
            cls.folder = tempfile.mkdtemp(prefix='nidm_ros-sumo-')
        return os.path.join(cls.folder, 'episode.rou.xml')

    @classmethod
    def close(cls) -> None:
        if cls.running:
            import libsumo
            libsumo.close()
            cls.running = False
        if cls.folder is not None:
            shutil.rmtree(cls.folder, ignore_errors=True)
            cls.folder = None


@dataclass
class _Reading:
    """What SUMO says about every vehicle now, arrays (1, vehicles)."""

    position: NDArray[np.float64]
    speed: NDArray[np.float64]
    lateral: NDArray[np.float64]
    lane: NDArray[np.int8]
    blocked_left: NDArray[np.bool_]


class SumoEpisode:
    """
    One episode of the SUMO world, stepped by the caller (a context manager).

    Arrays are shaped (1, vehicles) like a batch of one episode of the built-in world, with the
    same padding: `drivers` and `state` can go wherever the built-in world's do.
    """

    def __init__(self, config: SimConfig, seed: int, index: int, sumo: SumoConfig = SumoConfig(),
                 network: RampNetwork | None = None) -> None:
        """
        Spawn episode index of seed exactly as the built-in world does, and start it in SUMO.

        :param config: road, drivers and scenario (the road becomes the network's, RampNetwork.fit).
        :param seed: the dataset or experiment seed.
        :param index: the episode index; the spawn draws from SeedSequence([seed, index]).
        :param sumo: SUMO's models and their parameters.
        :param network: the network (RampNetwork.load(): the project's own, by default).
        """
        self._closed = True
        config.validate()
        sumo.validate(config)
        self.network = network if network is not None else RampNetwork.load()
        config = dataclasses.replace(config, road=self.network.fit(config.road))
        self.config, self.sumo = config, sumo
        if _Simulation.busy:
            raise SumoError('another SUMO episode is open in this process (libsumo runs one simulation '
                            'per process): close it first')
        initial, self.drivers = spawn(config, seed, [index])
        self.seed, self.index = int(seed), int(index)
        self._slots = [int(s) for s in np.nonzero(self.drivers.exists[0])[0]]
        self._ids = [vehicle_id(s) for s in self._slots]
        self._ramp = [bool(self.drivers.starts_on_ramp[0, s]) for s in self._slots]
        self._half_length = [0.5 * float(self.drivers.length[0, s]) for s in self._slots]
        self._controlled = np.zeros(self.drivers.exists.shape, dtype=bool)
        routes = _Simulation.route_file()
        with open(routes, 'w') as f:
            f.write(routes_xml(initial.position, initial.speed, self.drivers, 0, self.network, config, sumo))
        _Simulation.load(sumo_options(config, sumo, self.network, routes, sumo_seed(seed, index)))
        _Simulation.busy, self._closed = True, False
        try:
            self._insert(initial)
        except BaseException:
            self.close()
            raise

    def _insert(self, initial: TrafficState) -> None:
        import libsumo
        _Simulation.step(f'to insert episode {self.index}')  # every vehicle where it was spawned; none moves yet
        missing = sorted(set(self._ids) - set(libsumo.vehicle.getIDList()))
        if missing:
            raise SumoError(f'SUMO did not insert {", ".join(missing)} of episode {self.index}')
        for slot, vid in zip(self._slots, self._ids):
            libsumo.vehicle.setPreviousSpeed(vid, float(initial.speed[0, slot]))  # above v_des if spawned so
        self._default_speed_mode = libsumo.vehicle.getSpeedMode(self._ids[0])
        self._reading = self._read()
        keep = np.full(self.drivers.exists.shape, KEEP_LANE, np.int8)
        self.state = TrafficState(
            position=self._reading.position, speed=self._reading.speed, lateral=self._reading.lateral,
            lane=self._reading.lane, merge_state=self._merge_state(self._reading, keep),
            attended=np.full(self.drivers.exists.shape, NO_VEHICLE, np.int64))

    def _read(self) -> _Reading:
        import libsumo
        shape = self.drivers.exists.shape
        position, speed = np.zeros(shape), np.zeros(shape)
        lateral, lane = np.zeros(shape), np.full(shape, MAIN_LANE, np.int8)
        blocked_left = np.zeros(shape, bool)
        vehicle = libsumo.vehicle
        try:
            for slot, vid, ramp, half in zip(self._slots, self._ids, self._ramp, self._half_length):
                x, y = vehicle.getPosition(vid)
                position[0, slot], lateral[0, slot] = x - half, y
                speed[0, slot] = vehicle.getSpeed(vid)
                if ramp:
                    if vehicle.getLaneID(vid) in self.network.ramp_lanes:
                        lane[0, slot] = RAMP_LANE
                    bits = vehicle.getLaneChangeState(vid, 1)[0]
                    blocked_left[0, slot] = bool(bits & LCA_LEFT) and bool(bits & LCA_BLOCKED_BY_LEFT_FOLLOWER)
        except libsumo.TraCIException as error:
            raise SumoError(f'episode {self.index}: a vehicle left the SUMO network ({error})') from None
        return _Reading(position, speed, lateral, lane, blocked_left)

    def _merge_state(self, reading: _Reading, before: NDArray[np.int8]) -> NDArray[np.int8]:
        network = self.network
        ramp = self.drivers.starts_on_ramp & self.drivers.exists
        now = np.where(reading.lateral >= network.main_center - LATERAL_TOLERANCE, MERGED,
                       np.where(reading.lateral > network.ramp_center + LATERAL_TOLERANCE, MERGING, KEEP_LANE))
        return np.where(ramp, np.maximum(before, now), KEEP_LANE).astype(np.int8)  # a merge is never undone

    @property
    def blocked_left(self) -> NDArray[np.bool_]:
        """(1, vehicles) whether LC2013 reports each ramp vehicle's left change blocked by its left follower."""
        return self._reading.blocked_left

    def step(self, accel: NDArray[np.float64] | None = None,
             labels: tuple[NDArray, NDArray, NDArray, Neighbours] | None = None) -> tuple[TrafficState, StepRecord]:
        """
        Advance the episode by one step of road.dt.

        :param accel: (1, vehicles) commanded accelerations where not NaN (a model driving those
            vehicles, SUMO's checks off for them) [m/s²]; None or NaN: SUMO drives.
        :param labels: `interaction_labels` of the current state, where the caller has them already.
        :return: the traffic at t + dt, and what happened at t (as the built-in world's step).
        """
        state, exists = self.state, self.drivers.exists
        if labels is None:
            labels = interaction_labels(state, self.blocked_left, self.drivers, self.config)
        leader, merger, attention, _ = labels
        new, crashed = self.advance(accel)
        self.state = new = new.replace(attended=np.where(attention, merger, NO_VEHICLE))
        record = StepRecord(
            accel=np.where(exists, (new.speed - state.speed) / self.config.road.dt, 0.0), leader=leader,
            merger=merger, attention=attention, merge_decision=merge_decisions(state.merge_state, new.merge_state),
            collision=footprints_overlap(new.position, new.lateral, self.drivers.length, exists) | crashed)
        return new, record

    def advance(self, accel: NDArray[np.float64] | None = None) -> tuple[TrafficState, NDArray[np.bool_]]:
        """
        Advance by one step without computing labels (the fast path of a logged episode).

        :param accel: as for step.
        :return: the traffic at t + dt (attended left empty), and (1, vehicles) SUMO's own
            collision flags for the step (footprints are not checked here).
        """
        import libsumo
        if self._closed:
            raise SumoError('the SUMO episode is closed')
        state, exists, dt = self.state, self.drivers.exists, self.config.road.dt
        # 1. commands: speed mode 0 and the speed the acceleration reaches in one step
        if accel is None:
            controlled = np.zeros(exists.shape, dtype=bool)
        else:
            command = np.asarray(accel, dtype=np.float64).reshape(exists.shape)
            controlled = ~np.isnan(command) & exists
        for slot, vid in zip(self._slots, self._ids):
            if controlled[0, slot]:
                if not self._controlled[0, slot]:
                    libsumo.vehicle.setSpeedMode(vid, CONTROLLED_SPEED_MODE)
                libsumo.vehicle.setSpeed(vid, max(float(state.speed[0, slot] + command[0, slot] * dt), 0.0))
            elif self._controlled[0, slot]:  # handed back to SUMO
                libsumo.vehicle.setSpeed(vid, -1.0)
                libsumo.vehicle.setSpeedMode(vid, self._default_speed_mode)
        self._controlled = controlled
        # 2. SUMO's step, then read everything back
        _Simulation.step(f'at step {state.step} of episode {self.index}')
        crashed = np.zeros(exists.shape, dtype=bool)
        collisions = libsumo.simulation.getCollisions()
        if collisions:
            ids = {vid for c in collisions for vid in (c.collider, c.victim)}
            for slot, vid in zip(self._slots, self._ids):
                crashed[0, slot] = vid in ids
        self._reading = new = self._read()
        self.state = TrafficState(position=new.position, speed=new.speed, lateral=new.lateral, lane=new.lane,
                                  merge_state=self._merge_state(new, state.merge_state),
                                  attended=np.full(exists.shape, NO_VEHICLE, np.int64), step=state.step + 1)
        return self.state, crashed

    def close(self) -> None:
        """End the episode; the process's simulation stays loaded for the next one."""
        if not self._closed:
            self._closed = True
            _Simulation.busy = False

    def __enter__(self) -> 'SumoEpisode':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def interaction_labels(state: TrafficState, blocked_left: NDArray[np.bool_], drivers: Drivers,
                       config: SimConfig) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_], Neighbours]:
    """
    Leader, merger and the attention label of every vehicle (see the module docstring).

    Rows may be episodes or the steps of one episode: every array is (rows, vehicles).

    :param state: the traffic.
    :param blocked_left: whether LC2013 reports a vehicle's left change blocked by its left follower.
    :param drivers: the drivers, broadcastable to (rows, vehicles).
    :return: leader, merger, attention, and all the neighbours.
    """
    shape = state.position.shape
    if drivers.exists.shape != shape:
        drivers = Drivers(**{name: np.broadcast_to(a, shape) for name, a in drivers.as_arrays().items()})
    neighbours = find_neighbours(state, drivers, config)
    merger = neighbours.merger
    m = np.maximum(merger, 0)
    engaged = np.take_along_axis(blocked_left, m, 1) | (np.take_along_axis(state.merge_state, m, 1) == MERGING)
    behind_it = np.take_along_axis(neighbours.follower_main, m, 1) == np.arange(shape[1])[None, :]
    attention = (merger != NO_VEHICLE) & engaged & behind_it & drivers.exists
    return neighbours.leader, merger, attention, neighbours


def merge_decisions(before: NDArray[np.int8], after: NDArray[np.int8]) -> NDArray[np.bool_]:
    """Where a vehicle started to merge between two states (KEEP_LANE, then MERGING or MERGED)."""
    return (before == KEEP_LANE) & (after >= MERGING)


def close_simulation() -> None:
    """Close this process's libsumo simulation (it is also closed at exit)."""
    _Simulation.busy = False
    _Simulation.close()
