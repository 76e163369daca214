"""The `ros2 run` fallback: ament index lookup, errors as ros2cli words them, exec, hand-over."""

import os
from pathlib import Path
import subprocess
import sys

import pytest

from nidm_ros import ros2_run
from nidm_ros.ros2_run import (
    AmentPrefixPathNotSet,
    executable_path,
    executable_paths,
    ExecutableNotFound,
    MultipleExecutables,
    package_prefix,
    PackageNotFound,
)

REPOSITORY = Path(__file__).resolve().parents[2]


def make_package(prefix: Path, package: str, executables: dict[str, bool]) -> Path:
    """
    Register a package in the ament index below prefix and give it files in lib/<package>/.

    :param executables: relative file path -> whether it has the executable bit.
    """
    index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
    index.mkdir(parents=True, exist_ok=True)
    (index / package).write_text('')
    for relative, executable in executables.items():
        path = prefix / 'lib' / package / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text('#!/bin/sh\necho "ran $0 $*"\n')
        path.chmod(0o755 if executable else 0o644)
    return prefix


@pytest.fixture
def prefixes(tmp_path):
    first = make_package(tmp_path / 'first', 'demo', {'talker': True, 'notes.txt': False,
                                                      'tools/listener': True, '.hidden/talker': True})
    second = make_package(tmp_path / 'second', 'demo', {'shadowed': True})
    make_package(second, 'other', {'twice': True, 'sub/twice': True})
    return [first, second]


def run_fallback(args, env_extra=None, cwd=REPOSITORY):
    """Run `python -m nidm_ros.ros2_run args` with the repository's copy of the module."""
    env = {k: v for k, v in os.environ.items() if k not in ('NIDM_ROS2_FALLBACK', '_NIDM_ROS2_HANDED_OVER')}
    env.update({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'PYTHONPATH': str(REPOSITORY)})
    env.update(env_extra or {})
    return subprocess.run([sys.executable, '-m', 'nidm_ros.ros2_run', *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=60)


def test_found_in_first_prefix_that_registers_the_package(prefixes):
    assert package_prefix('demo', prefixes) == prefixes[0]
    assert package_prefix('other', prefixes) == prefixes[1]
    assert executable_path('demo', 'talker', prefixes) == prefixes[0] / 'lib' / 'demo' / 'talker'
    # subfolders are searched, as in ros2run
    assert executable_path('demo', 'listener', prefixes) == prefixes[0] / 'lib' / 'demo' / 'tools' / 'listener'


def test_missing_package(prefixes):
    with pytest.raises(PackageNotFound, match="^Package 'nope' not found$"):
        executable_path('nope', 'talker', prefixes)


def test_missing_executable(prefixes):
    # the shadowed package's files in the second prefix are not seen
    for name in ('shadowed', 'missing'):
        with pytest.raises(ExecutableNotFound, match='^No executable found$'):
            executable_path('demo', name, prefixes)


def test_non_executable_file_is_not_an_executable(prefixes):
    assert (prefixes[0] / 'lib' / 'demo' / 'notes.txt').is_file()
    with pytest.raises(ExecutableNotFound):
        executable_path('demo', 'notes.txt', prefixes)
    names = [p.name for p in executable_paths('demo', prefixes)]
    assert names == ['talker', 'listener']  # hidden folders skipped


def test_multiple_executables(prefixes):
    with pytest.raises(MultipleExecutables, match='Multiple executables found:\n- .*twice\n- .*twice'):
        executable_path('other', 'twice', prefixes)


def test_unset_prefix_path(monkeypatch):
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    with pytest.raises(AmentPrefixPathNotSet, match='AMENT_PREFIX_PATH'):
        package_prefix('demo')


def test_prefix_path_from_environment(prefixes, monkeypatch):
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join(map(str, prefixes)))
    assert executable_path('demo', 'talker') == prefixes[0] / 'lib' / 'demo' / 'talker'


def test_command_line_runs_the_executable_with_its_arguments(prefixes):
    env = {'AMENT_PREFIX_PATH': os.pathsep.join(map(str, prefixes)), 'NIDM_ROS2_FALLBACK': '1'}
    done = run_fallback(['run', 'demo', 'talker', '--ros-args', '-p', 'rate:=2.0'], env)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"ran {prefixes[0] / 'lib' / 'demo' / 'talker'} --ros-args -p rate:=2.0"
    done = run_fallback(['run', '--prefix', 'echo before', 'demo', 'talker', 'x'], env)
    assert done.stdout.strip() == f"before {prefixes[0] / 'lib' / 'demo' / 'talker'} x"


@pytest.mark.parametrize(('args', 'message'), [
    (['run', 'nope', 'talker'], "Package 'nope' not found"),
    (['run', 'demo', 'missing'], 'No executable found'),
    (['run', 'demo', 'notes.txt'], 'No executable found'),
    (['topic', 'list'], "'ros2 topic' needs ros2cli"),
])
def test_command_line_errors(prefixes, args, message):
    env = {'AMENT_PREFIX_PATH': os.pathsep.join(map(str, prefixes)), 'NIDM_ROS2_FALLBACK': '1'}
    done = run_fallback(args, env)
    assert done.returncode == 1
    assert message in done.stderr
    assert 'Traceback' not in done.stderr


def test_hands_over_to_ros2cli_when_importable(tmp_path, prefixes):
    fake = tmp_path / 'fake_ros2cli' / 'ros2cli'
    fake.mkdir(parents=True)
    (fake / '__init__.py').write_text('')
    (fake / 'cli.py').write_text('import sys\ndef main():\n    print("REAL ROS2", sys.argv)\n    return 3\n')
    env = {'AMENT_PREFIX_PATH': str(prefixes[0]),
           'PYTHONPATH': os.pathsep.join([str(REPOSITORY), str(fake.parent)])}
    done = run_fallback(['run', 'demo', 'talker', 'a'], env)
    assert done.returncode == 3, done.stderr
    assert done.stdout.strip() == "REAL ROS2 ['ros2', 'run', 'demo', 'talker', 'a']"
    forced = run_fallback(['run', 'demo', 'talker', 'a'], {**env, 'NIDM_ROS2_FALLBACK': '1'})
    assert forced.stdout.startswith('ran ')


FALLBACK = Path(sys.prefix) / 'share' / 'nidm_ros' / 'fallback' / 'ros2'
"""Where `pip install` puts the ros2 run fallback (scripts/env.sh appends its folder to PATH)."""
NODES = ['evaluator', 'predictor', 'replay', 'simulator']


def installed() -> Path:
    venv = Path(sys.prefix)
    if not (venv / 'lib' / 'nidm_ros').is_dir():
        pytest.fail('nidm_ros is not installed in this environment: run bash scripts/setup.sh')
    return venv


def test_installed_fallback_resolves_the_venv_nodes():
    """After scripts/setup.sh, `ros2 run nidm_ros simulator` resolves <venv>/lib/nidm_ros/simulator."""
    venv = installed()
    assert FALLBACK.is_file(), 'the ros2 fallback is missing: run bash scripts/setup.sh'
    assert executable_path('nidm_ros', 'simulator', [venv]) == venv / 'lib' / 'nidm_ros' / 'simulator'
    env = {k: v for k, v in os.environ.items() if k != '_NIDM_ROS2_HANDED_OVER'}
    env.update(AMENT_PREFIX_PATH=str(venv), NIDM_ROS2_FALLBACK='1', ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    done = subprocess.run([str(FALLBACK), 'run', '--prefix', 'echo', 'nidm_ros', 'simulator', '--ros-args'],
                          env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"{venv / 'lib' / 'nidm_ros' / 'simulator'} --ros-args"
    listed = subprocess.run([str(FALLBACK), 'pkg', 'executables', 'nidm_ros'], env=env, capture_output=True,
                            text=True, timeout=60)
    assert listed.stdout.split() == [word for name in NODES for word in ('nidm_ros', name)]  # only the nodes


def test_pip_installs_nidm_into_bin_and_never_a_ros2():
    """Uninstalling removes what RECORD lists: a ros2 there would delete ros2cli's own."""
    from importlib.metadata import distribution

    venv = installed()
    files = {str(f) for f in distribution('nidm_ros').files}
    scripts = {Path(f).name for f in files if Path(f).parent.name == 'bin'}
    assert scripts == {'nidm'}, scripts
    assert not (venv / 'bin' / 'ros2').exists() or 'nidm_ros' not in (venv / 'bin' / 'ros2').read_text()
    assert sorted(p.name for p in (venv / 'lib' / 'nidm_ros').iterdir()) == NODES


def test_env_sh_puts_the_fallback_after_everything_else_on_path(tmp_path):
    real = tmp_path / 'ros' / 'bin'
    real.mkdir(parents=True)
    (real / 'ros2').write_text('#!/bin/sh\necho real ros2\n')
    (real / 'ros2').chmod(0o755)
    script = f'PATH={real}:/usr/bin:/bin; . {REPOSITORY / "scripts" / "env.sh"}; command -v ros2; echo "$PATH"'
    done = subprocess.run(['bash', '-c', script], capture_output=True, text=True, timeout=60)
    found, path = done.stdout.split()
    assert found == str(real / 'ros2')  # a real ros2 wins
    assert path.split(':')[-1].endswith('share/nidm_ros/fallback')


@pytest.mark.parametrize('name', NODES)
def test_node_executables_run_without_an_activated_environment(name):
    """Their first line is the interpreter that installed them, not `/usr/bin/env python3`."""
    executable = installed() / 'lib' / 'nidm_ros' / name
    first = executable.read_text().splitlines()[0]
    assert first.startswith('#!') and Path(first[2:]).resolve() == Path(sys.executable).resolve(), first
    # no venv on PATH, no VIRTUAL_ENV, no PYTHONPATH
    env = {'PATH': '/usr/bin:/bin', 'HOME': os.environ.get('HOME', '/tmp'),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_DOMAIN_ID': os.environ.get('ROS_DOMAIN_ID', '61')}
    done = subprocess.run([str(executable), '--ros-args', '-p', 'no_such_parameter_type:=[1, a]'], env=env,
                          capture_output=True, text=True, timeout=120)
    # the node starts (imports rclpy and nidm_ros from its own environment) and refuses the argument in one line
    assert done.returncode == 2, done.stdout + done.stderr
    assert f'{name}: cannot start' in done.stderr and 'Traceback' not in done.stderr, done.stderr


def test_a_colcon_build_without_nidm_msgs_stops_with_the_fix(tmp_path):
    """Colcon stops at nidm_ros's package.xml and never sees msg_defs/: say so, and how to build both."""
    prefix = tmp_path / 'install'
    (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages').mkdir(parents=True)
    env = {**os.environ, 'AMENT_PREFIX_PATH': str(prefix)}
    done = subprocess.run([sys.executable, 'setup.py', 'install', '--single-version-externally-managed',
                           '--record', str(tmp_path / 'record.txt'), '--prefix', str(prefix)],
                          cwd=REPOSITORY, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode != 0
    assert 'colcon build --base-paths src' in done.stderr and 'msg_defs' in done.stderr, done.stderr
    assert not (tmp_path / 'record.txt').exists()


def test_module_needs_no_ros():
    assert 'rclpy' not in ros2_run.__dict__
    done = subprocess.run([sys.executable, '-c', 'import sys, nidm_ros.ros2_run; print("rclpy" in sys.modules)'],
                          cwd=REPOSITORY, capture_output=True, text=True, timeout=60)
    assert done.stdout.strip() == 'False'
