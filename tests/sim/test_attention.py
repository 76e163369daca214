"""C-IDM attention: who yields to a merging on-ramp vehicle."""

from nidm_ros.sim import MERGING, NO_VEHICLE, SimConfig, step
from tests.sim.helpers import make_world


def _world(politeness, main_x=200.0):
    # vehicle 0: lead far ahead; vehicle 1: the main-road driver; vehicle 2: a merging ramp car
    state, drivers = make_world([400.0, main_x, 240.0], [15.0, 15.0, 12.0], on_ramp=[False, False, True],
                                politeness=[0.5, politeness, 0.0], accel_threshold=0.0)
    state = state.replace(merge_state=state.merge_state.copy())
    state.merge_state[0, 2] = MERGING
    return state, drivers


def test_cooperative_driver_yields_to_a_merging_car():
    state, drivers = _world(politeness=1.0)
    _, record = step(state, drivers, SimConfig())
    assert record.merger[0, 1] == 2
    assert record.attention[0, 1]


def test_aggressive_driver_passes_a_merging_car_it_can_pass():
    state, drivers = _world(politeness=0.0)
    _, record = step(state, drivers, SimConfig())
    assert record.merger[0, 1] == 2
    assert not record.attention[0, 1]


def test_aggressive_driver_yields_in_an_emergency():
    # the merger is so close ahead that following it needs braking beyond b_safe
    state, drivers = _world(politeness=0.0, main_x=232.0)
    _, record = step(state, drivers, SimConfig())
    assert record.attention[0, 1]


def test_no_attention_without_an_on_ramp_vehicle():
    state, drivers = make_world([400.0, 200.0], [15.0, 15.0], politeness=1.0)
    _, record = step(state, drivers, SimConfig())
    assert record.merger[0, 1] == NO_VEHICLE and not record.attention.any()


def test_attention_is_sticky_once_engaged():
    state, drivers = _world(politeness=1.0)
    config = SimConfig()
    state, record = step(state, drivers, config)
    assert record.attention[0, 1]
    # make the driver aggressive: the sticky rule keeps it yielding to the same merger
    drivers = drivers.__class__(**{**drivers.as_arrays(), 'politeness': drivers.politeness * 0.0})
    state, record = step(state, drivers, config)
    assert record.attention[0, 1]


def test_yielding_driver_follows_the_merger_not_its_leader():
    state, drivers = _world(politeness=1.0)
    _, record = step(state, drivers, SimConfig())
    assert record.accel[0, 1] < 0.0  # brakes for the merger 40 m ahead, though its leader is 200 m ahead
