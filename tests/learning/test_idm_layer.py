"""The torch IDM layer is the simulator's IDM, and the bounded parameters stay in the simulator's ranges."""

import numpy as np
import pytest
import torch

from nidm_ros.learning.idm_layer import ACCEL_CLIP, bounded_parameters, idm_acceleration, parameter_bounds
from nidm_ros.sim import idm as sim_idm
from nidm_ros.sim.config import DriverConfig, IDM_PARAMETERS, ParameterRange


def random_scene(n, seed):
    rng = np.random.default_rng(seed)
    return {
        'speed': rng.uniform(0.0, 30.0, n),
        'gap': np.concatenate([rng.uniform(-5.0, 150.0, n - 8), [np.inf] * 4, [0.0, 1e-4, 0.01, 0.02]]),
        'approach_rate': rng.uniform(-10.0, 10.0, n),
        'desired_speed': rng.uniform(15.0, 25.0, n),
        'time_headway': rng.uniform(0.5, 2.0, n),
        'min_gap': rng.uniform(1.0, 5.0, n),
        'max_accel': rng.uniform(2.0, 4.0, n),
        'max_decel': rng.uniform(2.0, 4.0, n),
    }


def test_idm_layer_equals_the_simulator_in_float64_up_to_the_six_metre_per_second_squared_clip():
    scene = random_scene(4000, seed=1)
    expected = sim_idm.idm_acceleration(**scene)
    got = idm_acceleration(**{k: torch.tensor(v, dtype=torch.float64) for k, v in scene.items()}).numpy()
    np.testing.assert_allclose(got, np.clip(expected, -ACCEL_CLIP, ACCEL_CLIP), rtol=1e-13, atol=1e-13)
    inside = np.abs(expected) < ACCEL_CLIP
    assert inside.mean() > 0.3 and (~inside).mean() > 0.05  # both regimes are exercised
    np.testing.assert_allclose(got[inside], expected[inside], rtol=1e-13, atol=1e-13)


def test_idm_layer_without_clip_is_the_simulator_to_float64_rounding():
    scene = random_scene(500, seed=2)
    got = idm_acceleration(**{k: torch.tensor(v, dtype=torch.float64) for k, v in scene.items()}, clip=np.inf)
    np.testing.assert_allclose(got.numpy(), sim_idm.idm_acceleration(**scene), rtol=1e-13, atol=1e-13)


def test_free_road_at_desired_speed_means_no_acceleration():
    v = torch.tensor([20.0], dtype=torch.float64)
    a = idm_acceleration(v, torch.tensor([np.inf], dtype=torch.float64), torch.zeros(1, dtype=torch.float64),
                         v, *(torch.tensor([x], dtype=torch.float64) for x in (1.5, 2.0, 3.0, 2.0)))
    assert a.item() == 0.0


def test_touching_bumpers_give_the_full_braking_clip_never_nan():
    a = idm_acceleration(*(torch.tensor([x], dtype=torch.float64) for x in (10.0, -3.0, 5.0, 20.0, 1.5, 2.0, 2.0, 3.0)))
    assert a.item() == -ACCEL_CLIP


def test_idm_layer_passes_gradcheck():
    # away from the kinks (ReLU at 0, the gap floor and the output clip), in float64
    rng = np.random.default_rng(3)
    n = 12
    inputs = [rng.uniform(8, 20, n), rng.uniform(25, 80, n), rng.uniform(-1, 2, n), rng.uniform(16, 25, n),
              rng.uniform(0.6, 1.8, n), rng.uniform(1.5, 4.5, n), rng.uniform(2.2, 3.8, n), rng.uniform(2.2, 3.8, n)]
    tensors = tuple(torch.tensor(x, dtype=torch.float64, requires_grad=True) for x in inputs)
    values = idm_acceleration(*tensors)
    assert (values.abs() < ACCEL_CLIP).all()
    assert torch.autograd.gradcheck(idm_acceleration, tensors, eps=1e-6, atol=1e-6)


@pytest.mark.parametrize('logit', [-1e6, -1e3, -30.0, -1.0, 0.0, 1.0, 30.0, 1e3, 1e6, -np.inf, np.inf])
def test_bounded_parameters_stay_within_the_simulator_ranges_for_any_logit(logit):
    bounds = parameter_bounds()
    for dtype in (torch.float32, torch.float64):
        values = bounded_parameters(torch.full((3, 5), logit, dtype=dtype), bounds)
        low = torch.tensor([min(b) for b in bounds], dtype=dtype)
        high = torch.tensor([max(b) for b in bounds], dtype=dtype)
        assert torch.isfinite(values).all()
        assert ((values >= low) & (values <= high)).all()


def test_bounded_parameters_rise_from_the_low_to_the_high_end_with_unit_slope_at_zero():
    # δ = 4 / (λ_agg − λ_tim) makes every parameter increase with x, whichever end is aggressive,
    # and dλ/dx at 0 is (λ_agg − λ_tim)·δ/4 = 1
    bounds = parameter_bounds()
    low = bounded_parameters(torch.full((1, 5), -1e6, dtype=torch.float64), bounds)[0]
    high = bounded_parameters(torch.full((1, 5), 1e6, dtype=torch.float64), bounds)[0]
    assert low.tolist() == [min(b) for b in bounds]
    assert high.tolist() == [max(b) for b in bounds]
    middle = bounded_parameters(torch.zeros(1, 5, dtype=torch.float64), bounds)[0]
    np.testing.assert_allclose(middle.numpy(), [(a + b) / 2 for a, b in bounds])
    x = torch.zeros(1, 5, dtype=torch.float64, requires_grad=True)
    bounded_parameters(x, bounds).sum().backward()
    np.testing.assert_allclose(x.grad.numpy(), 1.0)


def test_parameter_bounds_are_read_from_the_driver_config():
    assert parameter_bounds() == tuple((getattr(DriverConfig(), n).aggressive, getattr(DriverConfig(), n).timid)
                                       for n in IDM_PARAMETERS)
    custom = DriverConfig(desired_speed=ParameterRange(33.0, 11.0))
    assert parameter_bounds(custom)[0] == (33.0, 11.0)
