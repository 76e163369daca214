"""
ament_python package nidm_ros: `pip install .` here, or `colcon build` on a full ROS 2 install.

Where things go (the same with pip and colcon):
- lib/nidm_ros/{simulator,predictor,evaluator,replay}: the node executables `ros2 run` finds,
  generated here with the interpreter that runs this build as their first line (as console
  scripts get), so they work without an activated environment (service units, IDEs);
- bin/nidm: the command line (a console script);
- share/nidm_ros/fallback/ros2: the `ros2 run` fallback for machines without ros2cli. It is no
  console script, so it never replaces (nor, on uninstall, removes) a real ros2 in bin/;
  scripts/env.sh puts its folder at the end of PATH, after any real ros2.

colcon stops looking for packages at this folder's package.xml, so it never sees the second
package, nidm_msgs, in msg_defs/. A colcon build without it fails here with the one-line fix.
"""

from glob import glob
import os
import sys

from setuptools import find_packages, setup

package_name = 'nidm_ros'
NODES = ('simulator', 'predictor', 'evaluator', 'replay')
"""The node executables: lib/nidm_ros/<name> runs nidm_ros.nodes.<name>:main."""
GENERATED = os.path.join('build', 'nidm_ros_executables')
"""Where the executables are written before they are installed (relative to this file's folder)."""
HERE = os.path.dirname(os.path.abspath(__file__))
MESSAGES_HINT = ('nidm_ros needs nidm_msgs, the package in its msg_defs/ folder, which colcon does not find inside '
                 'nidm_ros (it stops looking at a package.xml); build both with: '
                 f'colcon build --base-paths src {os.path.join(HERE, "msg_defs")}')

EXECUTABLE = '''#!{python}
"""`ros2 run nidm_ros {name}`: {target}:main, with the interpreter that installed nidm_ros."""
import sys

try:
    from {target} import main
except KeyboardInterrupt:  # Ctrl-C while the imports load (torch takes seconds)
    sys.exit(0)
sys.exit(main())
'''


def write_executables() -> list[str]:
    """Write lib/nidm_ros's node executables and the ros2 fallback; their paths."""
    paths = []
    os.makedirs(GENERATED, exist_ok=True)
    targets = {name: f'nidm_ros.nodes.{name}' for name in NODES}
    targets['ros2'] = 'nidm_ros.ros2_run'
    for name, target in targets.items():
        path = os.path.join(GENERATED, name)
        text = EXECUTABLE.format(python=sys.executable, name=name, target=target)
        if name == 'ros2':
            text = text.replace(f'`ros2 run nidm_ros {name}`: {target}:main', '`ros2` fallback: nidm_ros.ros2_run:main')
        if not os.path.isfile(path) or open(path).read() != text:
            with open(path, 'w') as handle:
                handle.write(text)
        os.chmod(path, 0o755)
        paths.append(path)
    return paths


def colcon_without_messages() -> bool:
    """
    Say whether colcon builds this package with no nidm_msgs built or installed.

    colcon runs `setup.py install --single-version-externally-managed` (or `setup.py develop`) in an environment whose
    AMENT_PREFIX_PATH holds every package built so far; pip never runs those commands.
    """
    arguments = sys.argv[1:]
    if not (('install' in arguments and '--single-version-externally-managed' in arguments) or 'develop' in arguments):
        return False
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    marker = os.path.join('share', 'ament_index', 'resource_index', 'packages', 'nidm_msgs')
    return bool(prefixes) and not any(os.path.isfile(os.path.join(p, marker)) for p in prefixes)


if colcon_without_messages():
    sys.exit(f'error: {MESSAGES_HINT}')

executables = write_executables()

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['tests', 'tests.*', 'bench', 'msg_defs', 'msg_defs.*']),
    package_data={'nidm_ros.sumo': ['network/*.xml', 'network/long_ramp/*'],  # the SUMO world's plain-XML road
                  'nidm_ros.nodes': ['fastdds_large_messages.xml']},  # the predictor's DDS profile (nodes/transport.py)
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
        ('share/' + package_name + '/models', glob('models/*.pt') + glob('models/*.md')),
        # node executables where `ros2 run` looks for them: <prefix>/lib/<package>/<name>
        ('lib/' + package_name, [p for p in executables if os.path.basename(p) != 'ros2']),
        ('share/' + package_name + '/fallback', [p for p in executables if os.path.basename(p) == 'ros2']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='nidm_ros maintainers',
    maintainer_email='maintainers@nidm-ros.org',
    description='Neural Intelligent Driver Model prediction service for highway ramp merging.',
    license='Apache-2.0',
    python_requires='>=3.10',
    entry_points={
        'console_scripts': [
            'nidm = nidm_ros.cli:main',
        ],
    },
)
