"""Drivers in SUMO: each vType holds exactly the parameters the built-in world drew for that driver."""

import libsumo
import numpy as np
import pytest

from nidm_ros.sim import SimConfig
from nidm_ros.sim.episodes import spawn
from nidm_ros.sumo import SumoConfig, SumoEpisode
from nidm_ros.sumo.drivers import politeness_share, type_id, vehicle_id


@pytest.mark.parametrize('index', [0, 5])
def test_a_drivers_vtype_equals_its_drawn_parameters(index):
    config, sumo = SimConfig(), SumoConfig()
    state, drivers = spawn(config, 2021, [index])
    with SumoEpisode(config, 2021, index, sumo) as episode:
        np.testing.assert_array_equal(episode.drivers.as_arrays()['aggressiveness'], drivers.aggressiveness)
        for slot in np.nonzero(drivers.exists[0])[0]:
            t, v = type_id(slot), vehicle_id(slot)

            def drawn(name, slot=slot):
                return float(getattr(drivers, name)[0, slot])
            assert libsumo.vehicletype.getTau(t) == drawn('time_headway')
            assert libsumo.vehicletype.getMinGap(t) == drawn('min_gap')
            assert libsumo.vehicletype.getAccel(t) == drawn('max_accel')
            assert libsumo.vehicletype.getDecel(t) == drawn('max_decel')
            assert libsumo.vehicletype.getLength(t) == drawn('length')
            assert libsumo.vehicle.getAllowedSpeed(v) == pytest.approx(drawn('desired_speed'), abs=1e-9)
            assert libsumo.vehicletype.getSpeedDeviation(t) == 0.0
            cooperative = float(libsumo.vehicle.getParameter(v, 'laneChangeModel.lcCooperative'))
            assertive = float(libsumo.vehicle.getParameter(v, 'laneChangeModel.lcAssertive'))
            assert cooperative == pytest.approx(drawn('politeness'), abs=1e-6)
            share = politeness_share(np.asarray(drawn('politeness')), config.drivers)
            expected = sumo.assertiveness.timid + share * (sumo.assertiveness.aggressive - sumo.assertiveness.timid)
            assert assertive == pytest.approx(expected, abs=1e-6)
        # and every vehicle starts where and as fast as the built-in world spawned it
        live = drivers.exists
        np.testing.assert_allclose(episode.state.position[live], state.position[live], atol=1e-9)
        np.testing.assert_allclose(episode.state.speed[live], state.speed[live], atol=1e-9)
        np.testing.assert_array_equal(episode.state.lane, state.lane)
        np.testing.assert_allclose(episode.state.lateral[live], state.lateral[live], atol=1e-9)


def test_politeness_share_runs_from_the_timid_to_the_aggressive_end():
    config = SimConfig().drivers  # politeness: 1 timid, 0 aggressive
    np.testing.assert_allclose(politeness_share(np.array([1.0, 0.5, 0.0]), config), [0.0, 0.5, 1.0])


def test_aggressive_drivers_are_more_assertive_and_less_cooperative():
    config = SimConfig()
    _, drivers = spawn(config, 2021, range(40))
    share = politeness_share(drivers.politeness[drivers.exists], config.drivers)
    psi = drivers.aggressiveness[drivers.exists]
    assert np.corrcoef(psi, share)[0, 1] > 0.8  # ψ drives lcAssertive up and lcCooperative down
