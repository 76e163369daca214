"""The world's prior map, written once: the Beta shapes of ψ̃ given ψ and a parameter's value given ψ̃."""

import numpy as np

from nidm_ros.sim import SimConfig
from nidm_ros.sim.drivers import (
    beta_shape_arrays,
    BETA_SHAPE_FLOOR,
    beta_shapes,
    parameter_value,
    parameter_values,
    sample_driver_parameters,
)

PRECISION = SimConfig().drivers.precision


def test_beta_shapes_put_the_mean_of_psi_tilde_at_psi_and_stay_valid_at_the_ends():
    for psi in (0.1, 0.5, 0.83):
        a, b = beta_shapes(psi, PRECISION)
        assert np.isclose(a / (a + b), psi) and np.isclose(a + b, PRECISION)  # mean ψ, concentration φ
    for psi in (0.0, 1.0):
        assert min(beta_shapes(psi, PRECISION)) == BETA_SHAPE_FLOOR  # still a Beta distribution


def test_the_array_versions_are_the_scalar_functions_element_by_element():
    psi = np.concatenate([[0.0, 1.0, 1e-9], np.random.default_rng(0).uniform(0, 1, 50)])
    a, b = beta_shape_arrays(psi, PRECISION)
    assert a.shape == b.shape == psi.shape
    assert [tuple(pair) for pair in zip(a, b)] == [beta_shapes(p, PRECISION) for p in psi]
    psi_tilde = np.random.default_rng(1).uniform(0, 1, 50)
    assert list(parameter_values(psi_tilde, 2.0, 0.5)) == [parameter_value(t, 2.0, 0.5) for t in psi_tilde]


def test_a_parameter_runs_from_its_timid_to_its_aggressive_value():
    assert parameter_value(0.0, 2.0, 0.5) == 2.0 and parameter_value(1.0, 2.0, 0.5) == 0.5
    values = parameter_values(np.linspace(0, 1, 11), 2.0, 0.5)
    assert np.all(np.diff(values) < 0)  # monotone in ψ̃


def test_the_sampler_draws_within_every_range_and_more_aggressive_drivers_draw_more_aggressive_values():
    config = SimConfig().drivers
    rng = np.random.default_rng(3)
    psi = np.repeat([0.1, 0.9], 2000)
    drawn = sample_driver_parameters(rng, psi, config)
    for name, values in drawn.items():
        bounds = getattr(config, name)
        low, high = sorted((bounds.timid, bounds.aggressive))
        assert np.all((values >= low) & (values <= high)), name
        if bounds.timid != bounds.aggressive:
            timid_mean, aggressive_mean = values[:2000].mean(), values[2000:].mean()
            assert abs(aggressive_mean - bounds.aggressive) < abs(timid_mean - bounds.aggressive), name
