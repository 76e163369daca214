"""Full message definitions as rosbag2's LocalMessageDefinitionSource builds them, and type hashes."""

import json

import pytest

from nidm_ros.mcap_io import DefinitionSource, UnknownMessageTypeError
from nidm_ros.mcap_io.definitions import DELIMITER_LINE, split_type_name


def sections(text: str) -> list[str]:
    """Return the type names after each delimiter, in order."""
    return [line[len('MSG: '):] for line in text.split('\n') if line.startswith('MSG: ')]


def test_pose_array_matches_rosbag2_order():
    definition = DefinitionSource().full_text('geometry_msgs/msg/PoseArray')
    assert definition.encoding == 'ros2msg'
    # dependencies depth first, each once, sorted at each level ('Pose' < 'std_msgs/Header')
    assert sections(definition.text) == ['geometry_msgs/Pose', 'geometry_msgs/Point', 'geometry_msgs/Quaternion',
                                         'std_msgs/Header', 'builtin_interfaces/Time']
    assert definition.text.startswith('# An array of poses')
    assert f'\n{DELIMITER_LINE}\nMSG: geometry_msgs/Pose\n' in definition.text
    assert len(DELIMITER_LINE) == 80


def test_nidm_messages_have_every_dependency():
    source = DefinitionSource()
    text = source.full_text('nidm_msgs/msg/PredictionArray').text
    # each dependency once, where it is first needed (Duration by PredictionArray, not again by VehiclePrediction)
    assert sections(text) == ['builtin_interfaces/Duration', 'builtin_interfaces/Time', 'nidm_msgs/VehiclePrediction',
                              'nidm_msgs/ParameterSummary', 'std_msgs/Header']
    share = source.share_directory('nidm_msgs')
    assert text.startswith((share / 'msg' / 'PredictionArray.msg').read_text())
    assert sections(source.full_text('nidm_msgs/TrafficScene').text) == [
        'builtin_interfaces/Duration', 'nidm_msgs/VehicleState', 'std_msgs/Header', 'builtin_interfaces/Time']


def test_type_hash_from_type_description():
    source = DefinitionSource()
    assert source.type_hash('std_msgs/msg/String') == \
        'RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18'
    description = json.loads((source.share_directory('nidm_msgs') / 'msg' / 'TrafficScene.json').read_text())
    assert source.type_hash('nidm_msgs/msg/TrafficScene') == description['type_hashes'][0]['hash_string']
    assert source.type_hash('nidm_msgs/msg/TrafficScene').startswith('RIHS01_')


def test_unknown_types():
    source = DefinitionSource()
    with pytest.raises(UnknownMessageTypeError, match='not found in the ament index'):
        source.full_text('nidm_msgs/msg/NoSuchMessage')
    with pytest.raises(UnknownMessageTypeError, match='not found'):
        source.full_text('no_such_pkg/msg/Thing')
    with pytest.raises(UnknownMessageTypeError, match='not a ROS message type name'):
        source.full_text('not a type')
    assert source.type_hash('no_such_pkg/msg/Thing') == ''


def fake_prefix(root, package, files):
    (root / 'share' / 'ament_index' / 'resource_index' / 'packages').mkdir(parents=True)
    (root / 'share' / 'ament_index' / 'resource_index' / 'packages' / package).write_text('')
    for name, text in files.items():
        path = root / 'share' / package / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


def test_relative_types_missing_dependencies_and_idl_fallback(tmp_path):
    prefix = fake_prefix(tmp_path, 'demo_msgs', {
        'msg/Outer.msg': '# comment Inner is no field\nInner[2] inners\nstring name\nuint8 A=1\n',
        'msg/Inner.msg': 'float64 x\n',
        'msg/Broken.msg': 'Missing m\n',
        'msg/OnlyIdl.idl': '#include "demo_msgs/msg/Inner.idl"\nmodule demo_msgs { };\n',
        'msg/Inner.idl': 'module demo_msgs { module msg { struct Inner { double x; }; }; };\n',
    })
    source = DefinitionSource([prefix])
    outer = source.full_text('demo_msgs/msg/Outer')
    assert outer.text == ('# comment Inner is no field\nInner[2] inners\nstring name\nuint8 A=1\n'
                          f'\n{DELIMITER_LINE}\nMSG: demo_msgs/Inner\nfloat64 x\n')
    with pytest.raises(UnknownMessageTypeError, match="'demo_msgs/Missing'.*needed by 'demo_msgs/msg/Broken'"):
        source.full_text('demo_msgs/msg/Broken')
    idl = source.full_text('demo_msgs/msg/OnlyIdl')
    assert idl.encoding == 'ros2idl'
    assert idl.text.startswith(f'{DELIMITER_LINE}\nIDL: demo_msgs/msg/OnlyIdl\n#include')
    assert f'\n{DELIMITER_LINE}\nIDL: demo_msgs/msg/Inner\nmodule' in idl.text


def test_split_type_name():
    assert split_type_name('nidm_msgs/msg/TrafficScene') == ('nidm_msgs', 'msg', 'TrafficScene')
    assert split_type_name('nidm_msgs/TrafficScene') == ('nidm_msgs', 'msg', 'TrafficScene')
