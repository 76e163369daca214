"""package.xml: every rosdep key exists in rosdistro, every ROS package the code imports is declared."""

import ast
from pathlib import Path

from catkin_pkg.package import parse_package

REPOSITORY = Path(__file__).resolve().parents[2]
ROSDEP_KEYS = {
    # key -> where ros/rosdistro defines it (checked at rosdistro commit 8468e88ccd with rosdep 0.27:
    # `rosdep install --simulate --from-paths src src/nidm_ros/msg_defs --ignore-src` resolves every
    # key on ubuntu:noble and debian:bookworm)
    'python3-numpy': 'rosdep/python.yaml', 'python3-scipy': 'rosdep/python.yaml',
    'python3-numba': 'rosdep/python.yaml', 'python3-matplotlib': 'rosdep/python.yaml',
    'python3-tqdm': 'rosdep/python.yaml', 'python3-yaml': 'rosdep/python.yaml',
    'python3-torch': 'rosdep/python.yaml', 'mcap-ros2-support': 'rosdep/python.yaml (pip; brings mcap)',
    'python3-pytest': 'rosdep/python.yaml', 'python3-rosbags-pip': 'rosdep/python.yaml',
}
GONE = {'python3-pytorch-pip': 'an end-of-life alias of python3-torch',
        'python3-mcap-pip': 'no such key', 'python3-mcap-ros2-support-pip': 'no such key'}
ROS_PACKAGES = {'rclpy', 'rcl_interfaces', 'ament_index_python', 'builtin_interfaces', 'std_msgs', 'geometry_msgs',
                'visualization_msgs', 'diagnostic_msgs', 'rosgraph_msgs', 'launch', 'launch_ros', 'nidm_msgs'}
"""Packages of a ROS distribution (rosdistro's jazzy/distribution.yaml) or of this repository."""


def manifest():
    return parse_package(str(REPOSITORY / 'package.xml'))


def declared(package) -> set[str]:
    return {d.name for group in (package.build_depends, package.exec_depends, package.test_depends)
            for d in group}


def test_every_system_dependency_is_a_rosdep_key():
    names = declared(manifest())
    system = names - ROS_PACKAGES
    assert system <= set(ROSDEP_KEYS), system - set(ROSDEP_KEYS)
    assert not names & set(GONE), {name: GONE[name] for name in names & set(GONE)}


def test_every_ros_package_the_code_imports_is_declared():
    imported = set()
    for path in list((REPOSITORY / 'nidm_ros').rglob('*.py')) + list((REPOSITORY / 'launch').glob('*.py')):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported |= {alias.name.split('.')[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                imported.add(node.module.split('.')[0])
    ros = {name for name in imported if name in ROS_PACKAGES}
    assert ros >= {'rclpy', 'rcl_interfaces', 'nidm_msgs'}
    assert ros <= declared(manifest()), ros - declared(manifest())


def test_nidm_msgs_is_built_before_nidm_ros():
    """Colcon orders packages by build dependencies: nidm_ros's build checks that nidm_msgs is there."""
    package = manifest()
    assert 'nidm_msgs' in {d.name for d in package.build_depends}
    assert parse_package(str(REPOSITORY / 'msg_defs' / 'package.xml')).name == 'nidm_msgs'
