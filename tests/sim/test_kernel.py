"""The kernel's neighbour search and overlap test equal the plain reference's, small worlds and large, ties included."""

import math

import numpy as np
import pytest

from nidm_ros.sim import kernel, MAIN_LANE, RAMP_LANE
from nidm_ros.sim.kernel import KEEP_LANE, MERGED, MERGING, NEIGHBOUR_ROLES, SWEEP_FROM
from nidm_ros.sim.reference import _merger, _nearest

RAMP_END = 300.0
WIDTH = 2.0


def random_world(rng: np.random.Generator, slots: int) -> dict:
    """Draw a world of `slots` slots: positions on a 2.5 m grid (many ties), both lanes, merging cars, gaps, a NaN."""
    x = rng.integers(0, max(4, slots // 2), slots) * 2.5 + rng.choice([0.0, 250.0], slots)
    lane = np.where(rng.random(slots) < 0.3, RAMP_LANE, MAIN_LANE).astype(np.int8)
    merge_state = np.full(slots, KEEP_LANE, np.int8)
    moving = rng.random(slots) < 0.25
    merge_state[moving] = MERGING
    merge_state[(lane == MAIN_LANE) & (rng.random(slots) < 0.2)] = MERGED
    exists = rng.random(slots) < 0.9
    if slots > 3:
        x[rng.integers(slots)] = math.nan  # an existing vehicle of unknown position is nobody's neighbour
    return {'x': x, 'lane': lane, 'merge_state': merge_state, 'exists': exists,
            'y': np.where(lane == RAMP_LANE, 1.875, 5.625) + rng.uniform(-1.5, 1.5, slots),
            'length': rng.choice([4.0, 5.0, 12.0], slots)}


def reference_neighbours(world: dict) -> np.ndarray:
    """(V, 6) NEIGHBOUR_ROLES from the reference's per-vehicle search over the existing vehicles."""
    slots = np.nonzero(world['exists'])[0]
    vehicles = [{'position': world['x'][s], 'lane': int(world['lane'][s]), 'merge_state': int(world['merge_state'][s])}
                for s in slots]
    out = np.full((len(world['x']), len(NEIGHBOUR_ROLES)), kernel.NO_VEHICLE)

    def slot(k: int) -> int:
        return int(slots[k]) if k >= 0 else kernel.NO_VEHICLE

    for k, s in enumerate(slots):
        if not math.isfinite(world['x'][s]):
            continue
        roles = {'leader_main': _nearest(vehicles, k, MAIN_LANE, True),
                 'leader_ramp': _nearest(vehicles, k, RAMP_LANE, True),
                 'follower_main': _nearest(vehicles, k, MAIN_LANE, False),
                 'follower_ramp': _nearest(vehicles, k, RAMP_LANE, False), 'leader': -1, 'merger': -1}
        if vehicles[k]['lane'] == MAIN_LANE:
            roles['leader'] = roles['leader_main']
            x_leader = vehicles[roles['leader_main']]['position'] if roles['leader_main'] >= 0 else math.inf
            roles['merger'] = _merger(vehicles, k, roles['leader_main'], x_leader, RAMP_END)
        elif vehicles[k]['lane'] == RAMP_LANE:
            roles['leader'] = roles['leader_ramp']
        out[s] = [slot(roles[name]) for name in NEIGHBOUR_ROLES]
    return out


@pytest.mark.parametrize('slots', [2, 7, SWEEP_FROM - 1, SWEEP_FROM, 40, 150])
def test_neighbours_are_the_references_nearest_ones_with_ties_to_the_lower_index(slots):
    rng = np.random.default_rng(slots)
    for _ in range(40):
        world = random_world(rng, slots)
        out = np.empty((slots, len(NEIGHBOUR_ROLES)), np.int64)
        kernel.find_neighbours_of(world['x'], world['lane'], world['merge_state'], world['exists'], RAMP_END, out)
        np.testing.assert_array_equal(out, reference_neighbours(world))


@pytest.mark.parametrize('slots', [7, SWEEP_FROM, 150])
def test_every_overlapping_pair_is_marked_and_no_other(slots):
    rng = np.random.default_rng(100 + slots)
    marked = 0
    for _ in range(40):
        w = random_world(rng, slots)
        out = np.zeros(slots, bool)
        kernel.mark_overlaps(w['x'], w['y'], w['length'], w['exists'], WIDTH, out)
        expected = np.zeros(slots, bool)
        for i in range(slots):
            for j in range(slots):
                expected[i] |= bool(i != j and w['exists'][i] and w['exists'][j]
                                    and abs(w['x'][j] - w['x'][i]) < 0.5 * (w['length'][i] + w['length'][j])
                                    and abs(w['y'][j] - w['y'][i]) < WIDTH)
        np.testing.assert_array_equal(out, expected)
        marked += int(expected.sum())
    assert marked > 0  # the worlds were crowded enough to test the marks
