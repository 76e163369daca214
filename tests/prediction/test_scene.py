"""The predictor's input checks on their own, without a model: which vehicles and plans are usable, and why not."""

import numpy as np

from nidm_ros.prediction.scene import accepted_vehicles, InputReport, MergePlan, plan_problem
from nidm_ros.sim import SimConfig
from tests.prediction.helpers import scene, traffic, vehicle

RAMP_END = SimConfig().road.ramp_end


def test_duplicates_and_impossible_vehicles_are_refused_with_their_reasons_and_the_rest_kept_in_order():
    report = InputReport()
    cars = traffic(0) + [vehicle(5, 100.0, speed=-2.0), vehicle(6, 90.0), vehicle(6, 80.0)]
    kept = accepted_vehicles(tuple(cars), report, max_vehicles=64, ramp_end=RAMP_END)
    assert [v.id for v in kept] == [1, 2, 3, 7]
    assert report.rejected.keys() == {5, 6}
    assert report.rejected[6].kind == 'duplicate id' and report.rejected[5].kind == 'speed below its limit'


def test_beyond_the_limit_the_vehicles_farthest_from_the_ramps_end_are_refused():
    report = InputReport()
    cars = tuple(vehicle(i, RAMP_END + 15.0 * (i - 5)) for i in range(10))  # 75 m before to 60 m after the end
    kept = accepted_vehicles(cars, report, max_vehicles=4, ramp_end=RAMP_END)
    distances = sorted(abs(v.position - RAMP_END) for v in cars)
    assert sorted(abs(v.position - RAMP_END) for v in kept) == distances[:4]
    assert len(report.rejected) == 6 and all(r.kind == 'too many vehicles' for r in report.rejected.values())


def test_a_plan_is_usable_only_for_a_vehicle_of_the_scene_and_a_time_that_overlaps_it():
    now = scene(0, traffic(0), stamp=100.0)
    plan = MergePlan(vehicle_id=7, stamp=100.0, time_from_start=np.array([0.0, 2.0]),
                     position=np.array([240.0, 250.0]), speed=np.array([0.0, 10.0]), lateral=np.array([1.875, 1.875]))
    ids = {1, 2, 3, 7}
    assert plan_problem(plan, now, ids) == ''
    assert plan_problem(plan, None, ids).kind == 'no scene'
    assert plan_problem(plan, now, {1, 2, 3}).kind == 'unknown vehicle'
    assert plan_problem(MergePlan(**{**plan.__dict__, 'stamp': 90.0}), now, ids).kind == 'stale plan'
    assert plan_problem(MergePlan(**{**plan.__dict__, 'stamp': 105.0}), now, ids).kind == 'plan too early'
