"""The nidm_msgs interface package: built into the venv, fields as documented, CDR round trip."""

from pathlib import Path
import re

import pytest
from rclpy.serialization import deserialize_message, serialize_message

import nidm_msgs.msg as msgs

MSG_DIR = Path(__file__).resolve().parents[2] / 'msg_defs' / 'msg'
FIELD = re.compile(r'^\s*([A-Za-z0-9_/]+(?:\[[^\]]*\])?)\s+([a-z][a-z0-9_]*)\s*(?:#\s*(.*))?$')

EXPECTED_FIELDS = {
    'VehicleState': {'id': 'int64', 'lane': 'uint8', 'position': 'double', 'lateral': 'double',
                     'speed': 'double', 'lateral_speed': 'double', 'accel': 'double', 'length': 'float',
                     'width': 'float', 'merge_state': 'uint8'},
    # nothing simulation-specific: episode and step are the ground truth's
    'TrafficScene': {'header': 'std_msgs/Header', 'step_duration': 'builtin_interfaces/Duration',
                     'vehicles': 'sequence<nidm_msgs/VehicleState>'},
    'ParameterSummary': {'mean': 'float', 'std': 'float'},
    'VehiclePrediction': {
        'vehicle_id': 'int64', 'method': 'uint8', 'leader_id': 'int64', 'merger_id': 'int64',
        'length': 'float', 'width': 'float', 'samples': 'uint32', 'steps': 'uint32',
        'time_step': 'builtin_interfaces/Duration', 'weights': 'sequence<float>',
        'position': 'sequence<double>', 'lateral': 'sequence<double>',  # float32 turned 1e12 m into 999999995904
        **dict.fromkeys(('speed', 'accel', 'attention_leader', 'attention_merger', 'desired_speed', 'time_headway',
                         'min_gap', 'max_accel', 'max_decel'), 'sequence<float>'),
        **{f'{name}_summary': 'nidm_msgs/ParameterSummary' for name in (
            'desired_speed', 'time_headway', 'min_gap', 'max_accel', 'max_decel')}},
    'PredictionArray': {'header': 'std_msgs/Header', 'scene_stamp': 'builtin_interfaces/Time',
                        'model_name': 'string', 'model_version': 'string',
                        'compute_time': 'builtin_interfaces/Duration',
                        'predictions': 'sequence<nidm_msgs/VehiclePrediction>'},
    'DriverTruth': {'vehicle_id': 'int64', 'aggressiveness': 'float',
                    **dict.fromkeys(('desired_speed', 'time_headway', 'min_gap', 'max_accel', 'max_decel',
                                     'politeness', 'safe_braking', 'accel_threshold'), 'float'),
                    'leader_id': 'int64', 'merger_id': 'int64', 'attention_leader': 'float',
                    'attention_merger': 'float'},
    'GroundTruth': {'header': 'std_msgs/Header', 'episode': 'uint32', 'step': 'uint32',
                    'drivers': 'sequence<nidm_msgs/DriverTruth>'},
    'MergePlan': {'header': 'std_msgs/Header', 'vehicle_id': 'int64',
                  'time_from_start': 'sequence<builtin_interfaces/Duration>',
                  'position': 'sequence<double>', 'speed': 'sequence<double>', 'lateral': 'sequence<double>'},
}


@pytest.mark.parametrize('name', sorted(EXPECTED_FIELDS))
def test_fields(name):
    assert getattr(msgs, name).get_fields_and_field_types() == EXPECTED_FIELDS[name]


def test_constants_match_the_simulator():
    from nidm_ros.prediction.service import METHOD_CONSTANT_SPEED, METHOD_MODEL, METHOD_PLAN, METHOD_SIMULATOR
    from nidm_ros.sim.config import MAIN_LANE, RAMP_LANE
    from nidm_ros.sim.world import KEEP_LANE, MERGED, MERGING, NO_VEHICLE

    state = msgs.VehicleState
    assert (state.MAIN_LANE, state.RAMP_LANE) == (MAIN_LANE, RAMP_LANE)
    assert (state.KEEP_LANE, state.MERGING, state.MERGED) == (KEEP_LANE, MERGING, MERGED)
    assert msgs.VehiclePrediction.NO_VEHICLE == msgs.DriverTruth.NO_VEHICLE == NO_VEHICLE
    prediction = msgs.VehiclePrediction
    assert (prediction.METHOD_MODEL, prediction.METHOD_PLAN, prediction.METHOD_CONSTANT_SPEED,
            prediction.METHOD_SIMULATOR) == (METHOD_MODEL, METHOD_PLAN, METHOD_CONSTANT_SPEED, METHOD_SIMULATOR)
    assert not hasattr(prediction, 'METHOD_CONSTANT_ACCEL'), 'a method nothing produces'


@pytest.mark.parametrize('path', sorted(MSG_DIR.glob('*.msg')), ids=lambda p: p.stem)
def test_every_field_documents_its_unit(path):
    """Each field line ends in a comment with its unit in brackets ([m], [m/s], [-] ...)."""
    for line in path.read_text().splitlines():
        if not line.strip() or line.lstrip().startswith('#') or '=' in line.split('#')[0]:
            continue
        match = FIELD.match(line)
        assert match, f'{path.name}: cannot read {line!r}'
        field_type, name, comment = match.groups()
        if field_type.split('[')[0] in ('std_msgs/Header', 'builtin_interfaces/Time', 'builtin_interfaces/Duration',
                                        'VehicleState', 'VehiclePrediction', 'DriverTruth',
                                        'string'):  # no unit of their own
            assert comment, f'{path.name}: {name} has no comment'
            continue
        assert comment and re.search(r'\[[^\]]+\]', comment), f'{path.name}: {name} does not state its unit'


def test_cdr_round_trip_of_a_full_prediction():
    from builtin_interfaces.msg import Duration

    message = msgs.PredictionArray(model_name='nidm', model_version='1', compute_time=Duration(nanosec=10_000_000))
    message.header.frame_id = 'map'
    samples, steps = 20, 50
    vehicle = msgs.VehiclePrediction(vehicle_id=4, samples=samples, steps=steps, time_step=Duration(nanosec=10 ** 8),
                                     leader_id=3, merger_id=msgs.VehiclePrediction.NO_VEHICLE)
    points = samples * (steps + 1)
    vehicle.position = [1.0e12 + 0.5 * i for i in range(points)]
    vehicle.attention_merger = [0.25] * (samples * steps)
    vehicle.desired_speed = [30.0] * samples
    vehicle.desired_speed_summary = msgs.ParameterSummary(mean=30.0, std=0.5)
    message.predictions = [vehicle] * 6
    data = serialize_message(message)
    assert 6 * points * (8 + 4) < len(data) < 6 * points * (8 + 4) * 1.1
    back = deserialize_message(data, msgs.PredictionArray)
    assert back == message
    assert back.predictions[5].position[points - 1] == 1.0e12 + 0.5 * (points - 1)  # float64: exact


def test_installed_share_files():
    import sys
    share = Path(sys.prefix) / 'share' / 'nidm_msgs'
    assert (Path(sys.prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'nidm_msgs').is_file()
    for path in MSG_DIR.glob('*.msg'):
        assert (share / 'msg' / path.name).read_text() == path.read_text(), \
            f'{path.name} changed since the last build: run bash scripts/setup.sh'
        assert (share / 'msg' / f'{path.stem}.json').is_file()
