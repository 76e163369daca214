"""The compiled joint rollout is the generic one: NIDM's predictions and the simulator's drivers."""

import dataclasses

import numpy as np
import pytest
import torch

from nidm_ros.learning.checkpoint import load_checkpoint
from nidm_ros.learning.policy import DriverPolicy
from nidm_ros.prediction import fused
from nidm_ros.prediction.joint import joint_rollout
from nidm_ros.prediction.service import MergePlan, PredictorConfig, ScenePredictor
from nidm_ros.sim import SimConfig, spawn, step
from nidm_ros.sim.config import MAIN_LANE, with_overrides
from nidm_ros.sim.world import MERGING, NO_VEHICLE, find_neighbours
from tests.prediction.test_service import scene, traffic, vehicle

HORIZON = 40


@pytest.fixture(scope='module')
def nidm():
    policy, info = load_checkpoint('models/nidm.pt')
    return policy.eval(), info


def traffic_at(steps: int, episodes: int = 8, seed: int = 3):
    """A batch of simulated episodes after `steps` steps: state, drivers, previous accelerations."""
    config = with_overrides(SimConfig(), {'scenario.steps': steps + HORIZON + 1})
    state, drivers = spawn(config, seed, list(range(episodes)))
    prev = np.zeros(state.position.shape)
    for _ in range(steps):
        state, record = step(state, drivers, config)
        prev = record.accel
    return config, state, drivers, prev


@pytest.mark.parametrize('steps', [40, 90, 140])
def test_nidm_rollout_equals_the_generic_joint_rollout(nidm, steps):
    policy, info = nidm
    config, state, drivers, prev = traffic_at(steps)
    neighbours = find_neighbours(state, drivers, config)
    driven = (state.lane == MAIN_LANE) & drivers.exists & (neighbours.leader != NO_VEHICLE)
    history = np.random.default_rng(steps).normal(size=(int(driven.sum()), 30, 13))
    generic = joint_rollout(policy, info.scaler, state, drivers, prev, driven, history, 4, HORIZON, config,
                            generator_seed=5, safety=False)
    compiled = fused.fused_joint_rollout(policy, info.scaler, state, drivers, prev, driven, history, 4, HORIZON,
                                         config, generator_seed=5)
    # the same latent samples, float32 network and IDM in both (the kernel's IDM runs in float64)
    np.testing.assert_array_equal(compiled.idm_parameters, generic.idm_parameters)
    for name in ('position', 'speed', 'lateral'):
        np.testing.assert_allclose(getattr(compiled, name), getattr(generic, name), atol=1e-3, err_msg=name)
    np.testing.assert_allclose(compiled.accel, generic.accel, atol=1e-3)
    np.testing.assert_allclose(compiled.attention, generic.attention, atol=1e-4)
    assert (compiled.rows == generic.rows).all() and (compiled.cols == generic.cols).all()


def test_the_neighbour_search_is_the_simulators():
    config, state, drivers, _ = traffic_at(0, episodes=24, seed=9)
    compared = 0
    for _ in range(160):  # the whole approach, merge and pass of every episode
        expected = find_neighbours(state, drivers, config)
        got = fused.find_neighbours(state, drivers, config)
        for name, values in expected._asdict().items():  # of the vehicles that exist (the rest is padding)
            np.testing.assert_array_equal(getattr(got, name)[drivers.exists], values[drivers.exists], err_msg=name)
        compared += int((expected.merger != NO_VEHICLE).sum())
        state, _ = step(state, drivers, config)
    assert compared > 100  # mergers were found, not only empty results compared


def test_the_merges_and_yields_of_the_simulator_are_reproduced_exactly(nidm):
    # nothing driven by NIDM: the kernel must be the simulator's step, merges and attention included
    policy, info = nidm
    config, state, drivers, prev = traffic_at(60, episodes=16)
    nobody = np.zeros(state.position.shape, dtype=bool)
    compiled = fused.fused_joint_rollout(policy, info.scaler, state, drivers, prev, nobody, np.zeros((0, 30, 13)),
                                         1, 120, config)
    merges = 0
    for t in range(120):
        before = state.merge_state
        state, record = step(state, drivers, config)
        merges += int(((state.merge_state == MERGING) & (before != MERGING)).sum())
        for name in ('position', 'speed', 'lateral'):
            np.testing.assert_allclose(getattr(compiled, name)[:, t], getattr(state, name), rtol=0, atol=1e-9)
        np.testing.assert_allclose(compiled.accel[:, t], record.accel, rtol=0, atol=1e-9)
    assert merges > 0  # the window holds merge decisions


@pytest.mark.parametrize('lateral', [1.875, 3.5])
def test_the_predictor_gives_the_same_forecast_compiled_or_not(nidm, lateral):
    policy, info = nidm
    config = PredictorConfig(samples=3, horizon_steps=30)
    compiled = ScenePredictor(policy, info.scaler, info.sim_config, 30, config)
    generic = ScenePredictor(policy, info.scaler, info.sim_config, 30, dataclasses.replace(config, fused=False))
    for t in range(12):
        compiled.update(scene(t, traffic(t)))
        generic.update(scene(t, traffic(t)))
    # the merging car follows a plan; a rising lateral position (3.5 m) starts its merge at once
    plan = MergePlan(vehicle_id=7, stamp=1.1, time_from_start=np.array([0.0, 3.0]), position=np.array([240.0, 260.0]),
                     speed=np.array([0.0, 12.0]), lateral=np.array([1.875, lateral]))
    for with_plan in (None, plan):
        a, b = compiled.predict(with_plan), generic.predict(with_plan)
        for x, y in zip(a.vehicles, b.vehicles):
            assert (x.vehicle_id, x.method) == (y.vehicle_id, y.method)
            np.testing.assert_allclose(x.position, y.position, atol=1e-3)
            np.testing.assert_allclose(x.lateral, y.lateral, atol=1e-9)
            if x.attention is not None:
                np.testing.assert_allclose(x.attention, y.attention, atol=1e-4)


def test_a_scene_with_one_vehicle_per_lane_and_no_one_to_drive_is_predicted(nidm):
    policy, info = nidm
    p = ScenePredictor(policy, info.scaler, info.sim_config, 30, PredictorConfig(samples=2, horizon_steps=10))
    p.update(scene(0, [vehicle(1, 300.0), vehicle(7, 240.0, speed=0.0, lane=1, lateral=1.875)]))
    forecast = p.predict()
    assert len(forecast.vehicles) == 2 and all(np.isfinite(f.position).all() for f in forecast.vehicles)


def test_other_models_are_refused_with_a_clear_error(nidm):
    assert fused.supports(nidm[0]) and not fused.supports(DriverPolicy())
    with pytest.raises(TypeError, match='NIDM only'):
        fused.fused_joint_rollout(DriverPolicy(), {}, None, None, None, np.zeros((1, 1), bool), None, 1, 1, SimConfig())


def test_warm_up_leaves_the_predictor_as_it_was(nidm):
    policy, info = nidm
    p = ScenePredictor(policy, info.scaler, info.sim_config, 30, PredictorConfig(samples=2, horizon_steps=10))
    p.update(scene(0, traffic(0)))
    torch.manual_seed(0)
    first = p.predict()
    assert p.warm_up() >= 0.0
    again = p.predict()
    assert [f.vehicle_id for f in first.vehicles] == [f.vehicle_id for f in again.vehicles]
    for x, y in zip(first.vehicles, again.vehicles):
        np.testing.assert_array_equal(x.position, y.position)


def test_fifty_vehicles_are_predicted_jointly_without_collisions(nidm):
    policy, info = nidm
    p = ScenePredictor(policy, info.scaler, info.sim_config, 30, PredictorConfig(samples=4, horizon_steps=30))
    platoon = [vehicle(i, 1200.0 - 24.0 * i, speed=18.0) for i in range(50)]
    for t in range(3):
        p.update(scene(t, [dataclasses.replace(v, position=v.position + 1.8 * t) for v in platoon]))
    forecast = {f.vehicle_id: f for f in p.predict().vehicles}
    assert len(forecast) == 50
    for i in range(1, 50):  # each follower stays behind its predicted leader, sample by sample
        gap = forecast[i - 1].position - forecast[i].position - 5.0
        assert gap.min() > 0.0
